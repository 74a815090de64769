# syntax=docker/dockerfile:1
# raftsweep: the server, the remote worker and the CLI in one image.
#
#   docker build -t raftsweep .
#   docker compose up --scale worker=4        (see docker-compose.yml)

# ---- build ----
FROM rust:1.95-bookworm AS builder
WORKDIR /src
# The whole workspace: cargo loads every member's manifest, and the server embeds
# migrations/ at compile time. .dockerignore keeps target/, databases and out/ away.
COPY . .
# Cache mounts keep the registry and the target dir between builds (BuildKit); the
# binaries are copied out of the cached target dir, with debug info stripped.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/usr/local/cargo/git \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p raftsweep-server -p raftsweep-worker -p raftsweep-cli \
 && mkdir -p /out \
 && for b in raftsweep-server raftsweep-worker raftsweep; do \
      cp "target/release/$b" /out/ && strip --strip-debug "/out/$b"; \
    done

# ---- run ----
FROM debian:bookworm-slim
# ca-certificates: workers may talk to an https server; curl: the compose healthcheck.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates curl \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --user-group --home-dir /data --no-create-home raftsweep \
 && mkdir -p /data \
 && chown raftsweep:raftsweep /data
COPY --from=builder /out/raftsweep-server /out/raftsweep-worker /out/raftsweep /usr/local/bin/
USER raftsweep
WORKDIR /data
VOLUME ["/data"]
EXPOSE 8080
ENV RUST_LOG=info
# The server alone, without in-process workers: workers are containers of their own
# (docker-compose.yml scales `worker`). Listening beyond loopback it needs a token in
# the database (`raftsweep-server token create|import`), or it refuses to start.
CMD ["raftsweep-server", "--db", "/data/raftsweep.db", "--listen", "0.0.0.0:8080", "--local-workers", "0"]
