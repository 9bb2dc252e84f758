# Brass on one Docker host: Redis, the gateway, the registry and one worker service per
# bundled service. Images are built here from Debian packages (make base-image first):
#
#   make base-image
#   docker-compose build            # or: docker compose build
#   docker-compose up -d
#   docker-compose up -d --scale pointcloud_filter=3
#   docker-compose exec registry cat /brass/home/token     # the admin token
#   curl -H "Authorization: Bearer $TOKEN" http://127.0.0.1:8470/v1/workers
#
# File format 2.4 so that Debian bookworm's docker-compose 1.29 accepts it (health-checked
# depends_on, cpus, mem_limit); Compose v2 reads it as the Compose Specification (untested:
# v2 cannot be installed on these machines). Worker --service versions must match the
# bundled services' manifests (tests/test_docker_compose.py checks them).
version: "2.4"

x-platform: &platform
  image: brass/platform:latest
  restart: unless-stopped
  depends_on:
    redis:
      condition: service_healthy
  environment: &environment
    BRASS_REDIS_URL: redis://redis:6379/0
    BRASS_HOME: /brass/home
    BRASS_PAYLOAD_DIR: /brass/payloads
  init: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  read_only: true
  tmpfs: ["/tmp:size=512m"]

# A replica of one bundled service: no token, no Brass home (only the dataset store and a
# cache), one CPU and OMP_NUM_THREADS=1, a read-only root.
x-worker: &worker
  <<: *platform
  cpus: 1
  mem_limit: 2g
  pids_limit: 512
  environment:
    <<: *environment
    OMP_NUM_THREADS: "1"
    OPENBLAS_NUM_THREADS: "1"
  volumes:
    - datasets:/brass/home/datasets
    - dataset-cache:/brass/home/cache
    - payloads:/brass/payloads
  healthcheck:
    # The worker's heartbeat is what the gateway routes by: healthy means registered.
    test: ["CMD", "python", "-c", "import os, sys, time, redis; r = redis.Redis.from_url(os.environ['BRASS_REDIS_URL']); sys.exit(0 if r.zcount('brass:workers:' + os.environ['BRASS_SERVICE'], time.time() * 1000 - 5000, '+inf') else 1)"]
    interval: 10s
    timeout: 5s
    retries: 3
    start_period: 20s

services:
  redis:
    image: brass/redis:latest
    build:
      context: docker
      dockerfile: redis.Dockerfile
    restart: unless-stopped
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10

  # The control plane: loads the bundled services' manifests, writes the admin token to
  # /brass/home/token, runs the replica controller and the autoscaler (brass up against the
  # shared Redis, with no replicas of its own: the worker services below are the replicas).
  registry:
    <<: *platform
    build:
      context: .
      dockerfile: docker/platform.Dockerfile
    command: ["brass", "up", "--redis-url", "redis://redis:6379/0", "--host", "0.0.0.0",
              "--port", "8471", "--replicas", "0"]
    volumes:
      - home:/brass/home
      - datasets:/brass/home/datasets
      - payloads:/brass/payloads
    healthcheck:
      test: ["CMD", "python", "-c", "import httpx, sys; sys.exit(httpx.get('http://127.0.0.1:8471/readyz').status_code != 200)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s

  gateway:
    <<: *platform
    command: ["python", "-m", "brass_registry.gateways", "--host", "0.0.0.0", "--port",
              "8470"]
    depends_on:
      redis:
        condition: service_healthy
      registry:
        condition: service_healthy
    ports:
      - "127.0.0.1:8470:8470"
    volumes:
      - home:/brass/home
      - datasets:/brass/home/datasets
      - payloads:/brass/payloads
    healthcheck:
      test: ["CMD", "python", "-c", "import httpx, sys; sys.exit(httpx.get('http://127.0.0.1:8470/readyz').status_code != 200)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 10s

  pointcloud_filter:
    <<: *worker
    environment:
      <<: *environment
      OMP_NUM_THREADS: "1"
      OPENBLAS_NUM_THREADS: "1"
      BRASS_SERVICE: brass/pointcloud_filter@1.0.0
    command: ["python", "-m", "brass.worker", "--service", "brass/pointcloud_filter@1.0.0",
              "--entry", "brass_pointcloud_filter.service:PointCloudFilter",
              "--redis", "redis://redis:6379/0", "--home", "/brass/home",
              "--payload-dir", "/brass/payloads"]

  grasp_outcomes:
    <<: *worker
    environment:
      <<: *environment
      OMP_NUM_THREADS: "1"
      OPENBLAS_NUM_THREADS: "1"
      BRASS_SERVICE: brass/grasp_outcomes@1.0.0
    command: ["python", "-m", "brass.worker", "--service", "brass/grasp_outcomes@1.0.0",
              "--entry", "brass_grasp_outcomes.service:GraspOutcomes",
              "--redis", "redis://redis:6379/0", "--home", "/brass/home",
              "--payload-dir", "/brass/payloads"]

  cloth_disambiguation:
    <<: *worker
    environment:
      <<: *environment
      OMP_NUM_THREADS: "1"
      OPENBLAS_NUM_THREADS: "1"
      BRASS_SERVICE: brass/cloth_disambiguation@1.0.0
    command: ["python", "-m", "brass.worker", "--service", "brass/cloth_disambiguation@1.0.0",
              "--entry", "brass_cloth_disambiguation.service:ClothDisambiguation",
              "--redis", "redis://redis:6379/0", "--home", "/brass/home",
              "--payload-dir", "/brass/payloads"]

  cloth_reconfigure:
    <<: *worker
    environment:
      <<: *environment
      OMP_NUM_THREADS: "1"
      OPENBLAS_NUM_THREADS: "1"
      BRASS_SERVICE: brass/cloth_reconfigure@1.0.0
    command: ["python", "-m", "brass.worker", "--service", "brass/cloth_reconfigure@1.0.0",
              "--entry", "brass_cloth_reconfigure.service:ClothReconfigure",
              "--redis", "redis://redis:6379/0", "--home", "/brass/home",
              "--payload-dir", "/brass/payloads"]

  instance_recognition:
    <<: *worker
    environment:
      <<: *environment
      OMP_NUM_THREADS: "1"
      OPENBLAS_NUM_THREADS: "1"
      BRASS_SERVICE: brass/instance_recognition@1.0.0
    command: ["python", "-m", "brass.worker", "--service", "brass/instance_recognition@1.0.0",
              "--entry", "brass_recognition.service:InstanceRecognition",
              "--redis", "redis://redis:6379/0", "--home", "/brass/home",
              "--payload-dir", "/brass/payloads"]

  scanner_control:
    <<: *worker
    environment:
      <<: *environment
      OMP_NUM_THREADS: "1"
      OPENBLAS_NUM_THREADS: "1"
      BRASS_SERVICE: brass/scanner_control@1.0.0
    command: ["python", "-m", "brass.worker", "--service", "brass/scanner_control@1.0.0",
              "--entry", "brass_scanner_control.service:ScannerControl",
              "--redis", "redis://redis:6379/0", "--home", "/brass/home",
              "--payload-dir", "/brass/payloads"]

volumes:
  redis-data:
  home:
  datasets:
  dataset-cache:
  payloads:
    # Payloads are large request and reply bodies in flight: memory, like /dev/shm.
    driver_opts:
      type: tmpfs
      device: tmpfs
      o: "size=2g,uid=10001,gid=10001"
