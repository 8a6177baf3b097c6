# mapbench on one machine: a web server and two workers on one SQLite
# database, in the volume "data". The ground truth and the optima are in the
# volume "truth": the workers write the optima there and read the truth to
# score; the server only reads it (training truth downloads, maps), so it
# mounts it read-only. server/tests/integration/compose.rs runs this file for real.
#
#   docker compose up --build        # then http://127.0.0.1:8080
#   docker compose exec server /mapbench token create --name NAME
#   docker compose up --scale worker=3 # more workers on the same database
#
# MAPBENCH_IMAGE names the image (default mapbench), MAPBENCH_PUBLISH where
# the server's port is published (default 127.0.0.1:8080: for a reverse proxy
# on this machine; 0.0.0.0:8080 to serve every interface).

x-mapbench: &mapbench
  image: ${MAPBENCH_IMAGE:-mapbench}
  build: .
  # The image runs as uid 10001, with no shell and no libc: the binary alone.
  volumes:
    - data:/data
    - truth:/truth

services:
  # Once, before the others: migrates the database and creates the default
  # suites (generated from a secret seed, written into the truth volume) when
  # the database has none. It exits at once on later starts.
  setup:
    <<: *mapbench
    command: ["suite", "defaults"]
    healthcheck:
      disable: true

  # The web pages and the REST API. It runs no solver (--workers 0): uploads
  # are checked and queued here, and scored by the workers.
  server:
    <<: *mapbench
    command: ["serve", "--no-default-suites", "--workers", "0"]
    environment:
      MAPBENCH_ADDR: "0.0.0.0:8080"
      # Behind a reverse proxy on this machine, name it so that the rate
      # limits and the sign-in throttle count the real clients.
      MAPBENCH_TRUSTED_PROXY: "${MAPBENCH_TRUSTED_PROXY:-}"
      MAPBENCH_RATE_LIMIT: "20"
    ports:
      - "${MAPBENCH_PUBLISH:-127.0.0.1:8080}:8080"
    volumes:
      - data:/data
      - truth:/truth:ro
    depends_on:
      setup:
        condition: service_completed_successfully
    # The binary probes its own /readyz (the image has no curl).
    healthcheck:
      test: ["CMD", "/mapbench", "healthcheck"]
      interval: 10s
      timeout: 5s
      retries: 3
    restart: unless-stopped

  # Scores submissions, prepares datasets (optimum and baselines) and draws
  # challenge instances: the only service that writes the truth volume. Jobs
  # are leased rows in the database, so the workers share the work and a
  # killed or restarted one loses nothing.
  worker:
    <<: *mapbench
    command: ["worker"]
    environment:
      MAPBENCH_WORKERS: "1"
    deploy:
      replicas: 2
    depends_on:
      setup:
        condition: service_completed_successfully
    healthcheck:
      disable: true
    restart: unless-stopped

volumes:
  data:
  truth:
