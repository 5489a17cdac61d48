# `docker compose -f docker/compose.yaml up --build`: the service on http://127.0.0.1:8000
# with its SQLite database and BVH files in the named volume `locomotion-data`.
# ---------------------------------------------------------------------------------------------------
# Several machines, on one host (the `scale` profile):
#   docker compose -f docker/compose.yaml --profile scale up --build api-1 api-2 worker-1 worker-2
# PostgreSQL holds the metadata (and, here, the clip and result bytes: LOCOMOTION_STORAGE=database),
# Redis carries the job queue, two API replicas answer on 8001 and 8002 (put a load balancer in
# front), two `locomotion worker`s run the jobs. Nothing but postgres-data needs a backup.
x-scale-env: &scale-env
  LOCOMOTION_DATABASE_URL: postgresql://locomotion:locomotion@postgres:5432/locomotion
  LOCOMOTION_BROKER_URL: redis://redis:6379/0
  LOCOMOTION_STORAGE: database
  LOCOMOTION_DATA_DIR: /data
  LOCOMOTION_WORKERS: "2"

x-scale-depends: &scale-depends
  postgres:
    condition: service_healthy
  redis:
    condition: service_healthy

x-api-health: &api-health
  test: ["CMD", "python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]
  interval: 15s
  timeout: 5s
  start_period: 60s
  retries: 3

services:
  locomotion:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: locomotion:latest
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      LOCOMOTION_DATA_DIR: /data
      # Limits (defaults shown): uncomment to change.
      # LOCOMOTION_MAX_UPLOAD_BYTES: "33554432"
      # LOCOMOTION_MAX_CLIPS_PER_SESSION: "1000"
      # LOCOMOTION_MAX_JOBS_IN_FLIGHT: "8"
      # LOCOMOTION_SESSION_TTL_SECONDS: "604800"
      # LOCOMOTION_WORKERS: "2"
    # A bind mount instead (./data:/data) must be writable by the image's uid 10001 (see the README).
    volumes:
      - locomotion-data:/data
    restart: unless-stopped
    stop_grace_period: 10s

  postgres:
    profiles: ["scale"]
    image: postgres:16
    environment:
      POSTGRES_USER: locomotion
      POSTGRES_PASSWORD: locomotion
      POSTGRES_DB: locomotion
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U locomotion -d locomotion"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  redis:
    profiles: ["scale"]
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  api-1:
    profiles: ["scale"]
    image: locomotion:latest
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment: *scale-env
    ports:
      - "127.0.0.1:8001:8000"
    depends_on: *scale-depends
    healthcheck: *api-health
    restart: unless-stopped

  api-2:
    profiles: ["scale"]
    image: locomotion:latest
    environment: *scale-env
    ports:
      - "127.0.0.1:8002:8000"
    depends_on:
      <<: *scale-depends
      api-1:
        condition: service_healthy  # the first replica ran the migrations
    healthcheck: *api-health
    restart: unless-stopped

  worker-1: &scale-worker
    profiles: ["scale"]
    image: locomotion:latest
    command: ["locomotion", "worker"]
    environment: *scale-env
    depends_on:
      <<: *scale-depends
      api-1:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "locomotion", "worker", "--ping"]  # waits 2 s for the worker's answer
      interval: 30s
      timeout: 15s
      retries: 3
    stop_grace_period: 30s
    restart: unless-stopped

  worker-2: *scale-worker

volumes:
  locomotion-data:
  postgres-data:

