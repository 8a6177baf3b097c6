# The mapbench image: one static binary (musl) and the stylesheet, FROM
# scratch, running as uid 10001. For hosts that can pull the Rust image:
#
#   docker compose up --build
#
# Where no registry is reachable (CI), build the binary outside and use
# Dockerfile.runtime, the same runtime stage on a prepared folder
# (scripts/image-context.sh makes it).

# Build stage: the release binary, statically linked.
FROM rust:1.95-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends musl-tools && rm -rf /var/lib/apt/lists/*
RUN rustup target add wasm32-wasip1 x86_64-unknown-linux-musl
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin mapbench --target x86_64-unknown-linux-musl \
    && sh scripts/image-context.sh target/x86_64-unknown-linux-musl/release/mapbench /context

# Run stage: nothing but the binary, the stylesheet, and the two volume
# folders owned by the user that runs it (a named volume starts as a copy).
FROM scratch
COPY --from=build --chown=10001:10001 /context/ /
USER 10001:10001
ENV MAPBENCH_DATA_DIR=/data MAPBENCH_TRUTH_DIR=/truth MAPBENCH_STATIC_DIR=/static
HEALTHCHECK --interval=10s --timeout=5s --retries=3 CMD ["/mapbench", "healthcheck"]
ENTRYPOINT ["/mapbench"]
