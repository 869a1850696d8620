# Scale-out topology: one API process, N workers, PostgreSQL as the database, Redis as the queue, and
# one shared data volume (videos, artifacts). docs/deploy.md explains it, and how to spread it over
# several hosts. Not runnable on the development machines (no Docker engine); the same topology is
# tested there as processes on loopback (scripts/test-scaleout.sh: Debian's postgresql and
# redis-server, two `lesionmap worker` processes). Every LESIONMAP_ variable here is a field of
# app/core/config.py's Settings.
#
#   LESIONMAP_SECRET_KEY=... LESIONMAP_DB_PASSWORD=... LESIONMAP_WORKERS=4 docker compose up -d
#   LESIONMAP_GPU_WORKERS=1 docker compose --profile gpu up -d     # plus workers on the host's GPU
x-lesionmap-env: &lesionmap-env
  LESIONMAP_ENV: production
  LESIONMAP_SECRET_KEY: ${LESIONMAP_SECRET_KEY:?set LESIONMAP_SECRET_KEY to a long random value}
  LESIONMAP_DATA_DIR: /data
  LESIONMAP_QUEUE_BACKEND: redis
  LESIONMAP_REDIS_URL: redis://redis:6379/0
  # The reverse proxy in front of `api`, if any (docs/deploy.md): only its X-Forwarded-For is believed.
  LESIONMAP_TRUSTED_PROXIES: ${LESIONMAP_TRUSTED_PROXIES:-}
  # The postgres service below; another PostgreSQL server works the same (psycopg 3 driver).
  LESIONMAP_DATABASE_URL: ${LESIONMAP_DATABASE_URL:-postgresql+psycopg://lesionmap:${LESIONMAP_DB_PASSWORD:-}@postgres:5432/lesionmap}
  # Engines: every worker on one queue must name the same ones (any worker may take any job, and the
  # record states one engine per role). Deep engines read a checkpoint under /checkpoints.
  LESIONMAP_DEVICE: ${LESIONMAP_DEVICE:-auto}
  LESIONMAP_DESCRIPTOR_ENGINE: ${LESIONMAP_DESCRIPTOR_ENGINE:-classical}
  LESIONMAP_TRACKER_ENGINE: ${LESIONMAP_TRACKER_ENGINE:-classical}
  LESIONMAP_DEPTH_ENGINE: ${LESIONMAP_DEPTH_ENGINE:-classical}
  LESIONMAP_EMBEDDER_ENGINE: ${LESIONMAP_EMBEDDER_ENGINE:-classical}
  LESIONMAP_NETVLAD_CHECKPOINT: ${LESIONMAP_NETVLAD_CHECKPOINT:-}
  LESIONMAP_SAM2_CHECKPOINT: ${LESIONMAP_SAM2_CHECKPOINT:-}
  LESIONMAP_VGGT_CHECKPOINT: ${LESIONMAP_VGGT_CHECKPOINT:-}
  LESIONMAP_ENDO3R_CHECKPOINT: ${LESIONMAP_ENDO3R_CHECKPOINT:-}
  LESIONMAP_ENDOFM_CHECKPOINT: ${LESIONMAP_ENDOFM_CHECKPOINT:-}

# The lesionmap containers run as the image's unprivileged `lesionmap` account (Dockerfile) with no
# Linux capabilities and no privilege gain (no setuid): port 8000 needs none. A data volume made by
# an older, root-run image is root-owned: hand it over once with
#   docker run --rm -v <project>_data:/data python:3.11-slim chown -R 10001:10001 /data
x-lesionmap-hardening: &lesionmap-hardening
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: lesionmap
      POSTGRES_DB: lesionmap
      POSTGRES_PASSWORD: ${LESIONMAP_DB_PASSWORD:?set LESIONMAP_DB_PASSWORD to a long random value}
    volumes: ["postgres:/var/lib/postgresql/data"]
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "lesionmap", "-d", "lesionmap"]
      interval: 5s
      retries: 20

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
    depends_on:
      postgres: { condition: service_healthy }

  api:
    <<: *lesionmap-hardening
    build: .
    command: ["lesionmap", "serve", "--no-worker", "--host", "0.0.0.0", "--port", "8000"]
    restart: unless-stopped
    environment: *lesionmap-env
    volumes: ["data:/data"]
    ports: ["127.0.0.1:8000:8000"]
    depends_on:
      postgres: { condition: service_healthy }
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
    environment:
      <<: *lesionmap-env
      LESIONMAP_WORKER_THREADS: ${LESIONMAP_WORKER_THREADS:-1}   # jobs at once per replica
    volumes: ["data:/data", "${LESIONMAP_CHECKPOINTS:-./checkpoints}:/checkpoints:ro"]
    depends_on:
      postgres: { condition: service_healthy }
      redis: { condition: service_healthy }
      migrate: { condition: service_completed_successfully }
    deploy:
      replicas: ${LESIONMAP_WORKERS:-2}   # CPU workers; each runs one job (a track's part job, say) at a time

  # Workers on the host's GPUs (`--profile gpu`): the same image built with a CUDA torch (docs/deploy.md)
  # and LESIONMAP_DEVICE=cuda, so that the deep engines configured above run on the GPU. One per GPU.
  worker-gpu:
    <<: *lesionmap-hardening
    profiles: ["gpu"]
    build:
      context: .
      args:  # a CUDA build of torch 2.13: from this index, or (empty) a CUDA wheel put in docker/wheels/
        TORCH_INDEX_URL: ${LESIONMAP_CUDA_TORCH_INDEX:-}
    image: lesionmap-gpu
    command: ["lesionmap", "worker"]
    restart: unless-stopped
    environment:
      <<: *lesionmap-env
      LESIONMAP_DEVICE: cuda
      LESIONMAP_WORKER_THREADS: "1"   # one job at a time on its GPU
    volumes: ["data:/data", "${LESIONMAP_CHECKPOINTS:-./checkpoints}:/checkpoints:ro"]
    depends_on:
      postgres: { condition: service_healthy }
      redis: { condition: service_healthy }
      migrate: { condition: service_completed_successfully }
    deploy:
      replicas: ${LESIONMAP_GPU_WORKERS:-1}
      resources:
        reservations:
          devices: [{ driver: nvidia, count: 1, capabilities: [gpu] }]

volumes:
  data:
  redis:
  postgres:
