# mapbench on one machine: a web server and a separate worker on one SQLite
# database, in the volume "data". The ground truth and the optima are in the
# volume "truth": the worker writes the optima there and reads the truth to
# score; the server only reads it (training truth downloads, maps), so it
# mounts it read-only. server/tests/compose.rs runs these commands for real.
#
#   docker compose up --build        # then http://localhost:8080
#   docker compose exec server mapbench token create --name NAME
#   docker compose up --scale worker=3 # more workers on the same database

services:
  # Once, before the others: migrates the database and creates the default
  # suites (generated from a secret seed, written into the truth volume) when
  # the database has none. It exits at once on later starts.
  setup:
    build: .
    image: mapbench
    command: ["suite", "defaults"]
    volumes:
      - data:/data
      - truth:/truth

  # The web pages and the REST API. It runs no solver (--workers 0): uploads
  # are checked and queued here, and scored by the worker.
  server:
    build: .
    image: mapbench
    command: ["serve", "--no-default-suites", "--workers", "0"]
    environment:
      MAPBENCH_ADDR: "0.0.0.0:8080"
      # Behind a reverse proxy every client has the proxy's address: set
      # MAPBENCH_RATE_LIMIT to 0 there and limit in the proxy.
      MAPBENCH_RATE_LIMIT: "20"
    ports:
      - "8080:8080"
    volumes:
      - data:/data
      - truth:/truth:ro
    depends_on:
      setup:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8080/readyz"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped

  # Scores submissions and prepares datasets (optimum and baselines): the
  # only service that writes the truth volume. Jobs are leased rows in the
  # database, so several workers share the work and a killed one loses nothing.
  worker:
    build: .
    image: mapbench
    command: ["worker"]
    environment:
      MAPBENCH_WORKERS: "1"
    volumes:
      - data:/data
      - truth:/truth
    depends_on:
      setup:
        condition: service_completed_successfully
    restart: unless-stopped

volumes:
  data:
  truth:
