# bikvil stack: docker compose up (v2) or docker-compose up (v1, Debian's). Uses only the subset both understand.
#
#   make wheelhouse base-image                      # once, no registry needed
#   BASE_IMAGE=bikvil/base:bookworm docker-compose up -d --build
#   docker-compose up -d --scale tracking=2         # more tracking workers (they share the work on the bus)
#
# Every service is a Zenoh client of the router; configuration is environment only (BIKVIL_*, see
# shared/bikvil_shared/config.py). Health: the router answers `python -m bikvil_router.health`; a service is
# healthy when its own liveliness token bikvil/alive/<service>/<service>-<hostname> is on the bus.
version: "3.8"

x-bikvil-env: &bikvil-env
  BIKVIL_ZENOH_MODE: client
  BIKVIL_ZENOH_CONNECT: tcp/router:7447
  BIKVIL_DATA_DIR: /data
  BIKVIL_LOG_LEVEL: ${BIKVIL_LOG_LEVEL:-INFO}

x-service-health: &service-health
  test: ["CMD", "python", "/opt/bikvil/healthcheck.py"]
  interval: 10s
  timeout: 8s
  retries: 3
  start_period: 30s

services:
  router:
    image: bikvil/router:${BIKVIL_TAG:-0.1.0}
    build: &build
      context: .
      dockerfile: deploy/Dockerfile
      target: router
      args:
        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
    command: ["python", "-m", "bikvil_router", "--listen", "tcp/0.0.0.0:7447"]
    environment:
      BIKVIL_SERVICE: router
      BIKVIL_LOG_LEVEL: ${BIKVIL_LOG_LEVEL:-INFO}
    ports:
      - "${BIKVIL_ROUTER_PORT:-7447}:7447"
    healthcheck:
      test: ["CMD", "python", "-m", "bikvil_router.health", "tcp/127.0.0.1:7447"]
      interval: 10s
      timeout: 8s
      retries: 3
      start_period: 20s
    restart: unless-stopped

  ingest:
    image: bikvil/ingest:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      target: ingest
    command: ["python", "-m", "bikvil_ingest"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: ingest
      BIKVIL_INGEST_PORT: "8080"
      BIKVIL_INGEST_TOKEN: ${BIKVIL_INGEST_TOKEN:-}
    ports:
      - "${BIKVIL_INGEST_HOST_PORT:-8080}:8080"
    volumes:
      - demos:/data
    depends_on: [router]
    healthcheck: *service-health
    restart: unless-stopped

  tracking:
    image: bikvil/tracking:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      target: tracking
    command: ["python", "-m", "bikvil_tracking"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: tracking
    depends_on: [router]
    healthcheck: *service-health
    restart: unless-stopped

  handpose:
    image: bikvil/handpose:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      target: handpose
    command: ["python", "-m", "bikvil_handpose"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: handpose
    depends_on: [router]
    healthcheck: *service-health
    restart: unless-stopped

  learner:
    image: bikvil/learner:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      target: learner
    command: ["python", "-m", "bikvil_learner"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: learner
    volumes:
      - models:/data
    depends_on: [router]
    healthcheck: *service-health
    restart: unless-stopped

  controller:
    image: bikvil/controller:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      target: controller
    command: ["python", "-m", "bikvil_controller", "--robot", "armar6"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: controller
      MUJOCO_GL: egl
      # the watchdog halts the arms when the operator's heartbeat is older than this (s)
      BIKVIL_HEARTBEAT_TIMEOUT: ${BIKVIL_HEARTBEAT_TIMEOUT:-0.08}
    volumes:
      - runs:/data
    depends_on: [router]
    healthcheck: *service-health
    restart: unless-stopped

  recorder:
    image: bikvil/recorder:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      target: recorder
    command: ["python", "-m", "bikvil_recorder"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: recorder
    volumes:
      - mcap:/data
    depends_on: [router]
    healthcheck: *service-health
    restart: unless-stopped

volumes:
  demos: {}     # ingest: uploaded demo bundles, trajectories (<data>/ingest)
  models: {}    # learner: task models and their pictures
  mcap: {}      # recorder: MCAP recordings (<data>/recordings)
  runs: {}      # controller: reproduction runs and videos
