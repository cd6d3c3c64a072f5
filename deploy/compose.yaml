# holdfast on several processes: PostgreSQL as the shared store and queue, one `serve` that
# answers HTTP and coordinates jobs, and N stateless workers that claim the jobs' chunks.
#   docker compose -f deploy/compose.yaml up --build --scale worker=4
# Uploads live in the `holdfast-data` volume, which serve and every worker mount at /data
# (on several machines: the same network file system at the same path). The service is
# published on loopback only; put a reverse proxy with TLS in front, and give serve
# --auth-tokens, before exposing it.
name: holdfast

x-store: &store
  # The password is this file's default: set HOLDFAST_DB_PASSWORD in the environment.
  HOLDFAST_STORE: postgres://holdfast:${HOLDFAST_DB_PASSWORD:-holdfast}@postgres:5432/holdfast

services:
  postgres:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: holdfast
      POSTGRES_PASSWORD: ${HOLDFAST_DB_PASSWORD:-holdfast}
      POSTGRES_DB: holdfast
    volumes:
      - holdfast-db:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "holdfast", "-d", "holdfast"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  serve:
    build:
      context: ..
      dockerfile: Dockerfile
    image: holdfast:latest
    environment: *store
    # --job-workers 0: this process only answers HTTP and coordinates; the workers compute.
    # Inside the compose network it must listen on every interface; it is published on
    # loopback only (ports below), hence --insecure-no-auth.
    command: >-
      serve --addr 0.0.0.0:8080 --data-dir /data
      --fixtures-dir /usr/local/share/holdfast/fixtures --log-format json
      --job-workers 0 --insecure-no-auth
    volumes:
      - holdfast-data:/data
    ports:
      - "127.0.0.1:8080:8080"
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "holdfast", "healthcheck", "--addr", "127.0.0.1:8080"]
      interval: 10s
      timeout: 3s
      start_period: 5s
      retries: 3
    restart: unless-stopped

  worker:
    build:
      context: ..
      dockerfile: Dockerfile
    image: holdfast:latest
    environment: *store
    # Each worker uses every core of its container; a killed worker's chunk is claimed
    # again by another 10 s (the lease) after its last heartbeat.
    command: >-
      worker --data-dir /data --fixtures-dir /usr/local/share/holdfast/fixtures
      --log-format json
    volumes:
      - holdfast-data:/data
    depends_on:
      postgres:
        condition: service_healthy
      serve:
        condition: service_healthy
    # SIGTERM puts a worker's chunk back at once (no lease to wait out).
    stop_signal: SIGTERM
    stop_grace_period: 15s
    restart: unless-stopped
    deploy:
      replicas: 2

volumes:
  holdfast-db:
  holdfast-data:
