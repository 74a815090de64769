# The server with its SQLite database on a named volume, and remote workers that
# reach it over the compose network. Scale the workers:
#
#   docker compose up --build --scale worker=4
#
# A sweep, from the host:  curl -X POST -H 'content-type: application/json' \
#   --data @sweep.json http://localhost:8080/api/v1/sweeps
services:
  server:
    build: .
    image: raftsweep:latest
    command:
      - raftsweep-server
      - --db
      - /data/raftsweep.db
      - --listen
      - 0.0.0.0:8080
      - --local-workers
      - "0"
    volumes:
      - raftsweep-data:/data
    ports:
      - "8080:8080"
    init: true
    healthcheck:
      test: ["CMD", "curl", "-fsS", "-o", "/dev/null", "http://127.0.0.1:8080/readyz"]
      interval: 5s
      timeout: 3s
      retries: 12
      start_period: 10s
    restart: unless-stopped

  worker:
    # Same build and tag as the server: compose builds the image once (the second
    # build is a cache hit) and never tries to pull a local-only tag.
    build: .
    image: raftsweep:latest
    command:
      - raftsweep-worker
      - --server
      - http://server:8080
      - --concurrency
      - "1"
    depends_on:
      server:
        condition: service_healthy
    init: true
    restart: on-failure
    # SIGTERM makes a worker stop its run between time steps and release it (no
    # attempt spent); give it time to do so before the SIGKILL.
    stop_signal: SIGTERM
    stop_grace_period: 30s

volumes:
  raftsweep-data:
