# mapbench on PostgreSQL: the same three services as docker-compose.yml, with
# the database at DATABASE_URL instead of SQLite in the data volume. The truth
# and the problems are still files (the volumes "data" and "truth"); on many
# machines they are a shared folder instead (README, "One machine, or many").
#
#   DATABASE_URL=postgres://mapbench:SECRET@127.0.0.1:5432/mapbench \
#   MAPBENCH_ADDR=127.0.0.1:8080 docker compose -f docker-compose.postgres.yml up
#
# No PostgreSQL image can be built here without pulling one, so this file uses
# the host's PostgreSQL, on the host's network (network_mode: host: the
# containers reach it at 127.0.0.1, and the server listens on MAPBENCH_ADDR).
# With a registry, add a "postgres" service instead and point DATABASE_URL at
# it. server/tests/integration/compose.rs runs this file against the host's PostgreSQL.

x-mapbench: &mapbench
  image: ${MAPBENCH_IMAGE:-mapbench}
  build: .
  network_mode: host
  environment:
    DATABASE_URL: "${DATABASE_URL:?set DATABASE_URL to postgres://USER:PASSWORD@HOST:PORT/DATABASE}"
  volumes:
    - data:/data
    - truth:/truth

services:
  setup:
    <<: *mapbench
    command: ["suite", "defaults"]
    healthcheck:
      disable: true

  server:
    <<: *mapbench
    command: ["serve", "--no-default-suites", "--workers", "0"]
    environment:
      DATABASE_URL: "${DATABASE_URL:?set DATABASE_URL}"
      MAPBENCH_ADDR: "${MAPBENCH_ADDR:-127.0.0.1:8080}"
      MAPBENCH_TRUSTED_PROXY: "${MAPBENCH_TRUSTED_PROXY:-}"
      MAPBENCH_RATE_LIMIT: "20"
    volumes:
      - data:/data
      - truth:/truth:ro
    depends_on:
      setup:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "/mapbench", "healthcheck"]
      interval: 10s
      timeout: 5s
      retries: 3
    restart: unless-stopped

  worker:
    <<: *mapbench
    command: ["worker"]
    environment:
      DATABASE_URL: "${DATABASE_URL:?set DATABASE_URL}"
      MAPBENCH_WORKERS: "1"
    depends_on:
      setup:
        condition: service_completed_successfully
    healthcheck:
      disable: true
    restart: unless-stopped

volumes:
  data:
  truth:
