# The server with its SQLite database on a named volume, and remote workers that
# reach it over the compose network. Tokens come from two secret files you make once:
#
#   mkdir -p secrets && openssl rand -hex 32 > secrets/submit_token \
#     && openssl rand -hex 32 > secrets/worker_token && chmod 600 secrets/*
#   docker compose up --build --scale worker=4
#
# A sweep, from the host:
#   RAFTSWEEP_TOKEN_FILE=secrets/submit_token raftsweep submit sweep.json
services:
  # Stores the two tokens in the database (again on every start: a no-op once there).
  tokens:
    build: .
    image: raftsweep:latest
    entrypoint: ["sh", "-c"]
    command:
      - >-
        raftsweep-server token import --db /data/raftsweep.db --role submit
        --name compose-submit --from-file /run/secrets/submit_token &&
        raftsweep-server token import --db /data/raftsweep.db --role worker
        --name compose-workers --from-file /run/secrets/worker_token
    volumes:
      - raftsweep-data:/data
    secrets: [submit_token, worker_token]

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
    depends_on:
      tokens:
        condition: service_completed_successfully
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
      - --token-file
      - /run/secrets/worker_token
    secrets: [worker_token]
    depends_on:
      server:
        condition: service_healthy
    init: true
    restart: on-failure
    # SIGTERM makes a worker stop its run between time steps and release it (no
    # attempt spent); give it time to do so before the SIGKILL.
    stop_signal: SIGTERM
    stop_grace_period: 30s

secrets:
  submit_token:
    file: ./secrets/submit_token
  worker_token:
    file: ./secrets/worker_token

volumes:
  raftsweep-data:
