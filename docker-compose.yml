# Scale-out topology: one API process, N workers, Redis as the queue, one shared data volume.
# Not runnable on the development machines (no Docker engine); the same topology is tested there
# as processes on loopback (tests/commands/test_serve_worker.py with Redis from Debian's package).
# Every LESIONMAP_ variable here is a field of app/config.py's Settings.
x-lesionmap-env: &lesionmap-env
  LESIONMAP_ENV: production
  LESIONMAP_SECRET_KEY: ${LESIONMAP_SECRET_KEY:?set LESIONMAP_SECRET_KEY to a long random value}
  LESIONMAP_DATA_DIR: /data
  LESIONMAP_QUEUE_BACKEND: redis
  LESIONMAP_REDIS_URL: redis://redis:6379/0
  # SQLite on the shared volume is fine while every container runs on one host; for several hosts
  # set a Postgres URL here (and add the postgres service below).
  LESIONMAP_DATABASE_URL: ${LESIONMAP_DATABASE_URL:-}
  LESIONMAP_DEVICE: ${LESIONMAP_DEVICE:-auto}
  LESIONMAP_TRACKER_ENGINE: ${LESIONMAP_TRACKER_ENGINE:-classical}
  LESIONMAP_SAM2_CHECKPOINT: ${LESIONMAP_SAM2_CHECKPOINT:-}

# The lesionmap containers run as the image's unprivileged `lesionmap` account (Dockerfile) with no
# Linux capabilities and no privilege gain (no setuid): port 8000 needs none. A data volume made by
# an older, root-run image is root-owned: hand it over once with
#   docker run --rm -v <project>_data:/data python:3.11-slim chown -R 10001:10001 /data
x-lesionmap-hardening: &lesionmap-hardening
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]

services:
  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]
    volumes: ["redis:/data"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 10

  migrate:
    <<: *lesionmap-hardening
    build: .
    command: ["lesionmap", "migrate"]
    environment: *lesionmap-env
    volumes: ["data:/data"]

  api:
    <<: *lesionmap-hardening
    build: .
    command: ["lesionmap", "serve", "--no-worker", "--host", "0.0.0.0", "--port", "8000"]
    restart: unless-stopped
    environment: *lesionmap-env
    volumes: ["data:/data"]
    ports: ["127.0.0.1:8000:8000"]
    depends_on:
      redis: { condition: service_healthy }
      migrate: { condition: service_completed_successfully }
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health')"]
      interval: 10s

  worker:
    <<: *lesionmap-hardening
    build: .
    command: ["lesionmap", "worker"]
    # A worker that dies is started again; the job it held is re-queued by the other workers' sweep
    # (or its own, at start) once its heartbeat is 30 s old.
    restart: unless-stopped
    environment: *lesionmap-env
    volumes: ["data:/data", "${LESIONMAP_CHECKPOINTS:-./checkpoints}:/checkpoints:ro"]
    depends_on:
      redis: { condition: service_healthy }
      migrate: { condition: service_completed_successfully }
    deploy:
      replicas: ${LESIONMAP_WORKERS:-1}   # one per GPU when deep engines are configured

volumes:
  data:
  redis:
