# The mapbench binary in a small image, for docker-compose.yml.
#
#   docker compose up --build
#
# Build stage: the workspace, in release (the evaluator's solvers need it).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN rustup target add wasm32-wasip1 && cargo build --release --locked --bin mapbench

# Run stage: the binary, the static files it serves, and curl for the health check.
FROM debian:bookworm-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates curl \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/target/release/mapbench /usr/local/bin/mapbench
COPY static /app/static
WORKDIR /app
ENV MAPBENCH_DATA_DIR=/data MAPBENCH_TRUTH_DIR=/truth MAPBENCH_STATIC_DIR=/app/static
ENTRYPOINT ["mapbench"]
