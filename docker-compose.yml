# bikvil stack: `docker compose up -d` (Compose v2) or `docker-compose up -d` (v1, Debian bookworm's package).
# Uses only what both understand (and deploy/compose_sdk.py, which the tier-2 test drives).
#
#   make wheelhouse base-image images               # once: no registry needed (see deploy/README.md)
#   BASE_IMAGE=bikvil/base:bookworm docker compose up -d          # or: docker-compose up -d
#   docker compose up -d --scale tracking=2         # more tracking workers (they share the work on the bus)
#
# Every service is a Zenoh client of the router; configuration is environment only (BIKVIL_*). Health: the router
# answers `python -m bikvil_router.health`; a service is healthy when its own liveliness token
# bikvil/alive/<service>/<service>-<hostname> is on the bus.
#
# Hardened: every container runs as the image's unprivileged user (uid 10001) with a read-only root filesystem
# (only its data volume and a tmpfs /tmp are writable), no capabilities and no-new-privileges, under a memory
# limit. Published ports listen on 127.0.0.1 only; BIKVIL_PUBLISH_ADDR=0.0.0.0 publishes them on every interface.
# Secure by default: cert-init writes the bus's certificates on first start, every Zenoh link is TLS with mutual
# authentication, the router enforces the access rules (deploy/zenoh/access.json5), ingest needs its token
# (BIKVIL_INGEST_TOKEN, else generated into the demos volume and logged once). See deploy/README.md, Security.
#
# Variables (defaults after ":-"): BIKVIL_TAG, BASE_IMAGE, BIKVIL_PUBLISH_ADDR, BIKVIL_ROUTER_PORT,
# BIKVIL_INGEST_HOST_PORT, BIKVIL_FOXGLOVE_HOST_PORT, BIKVIL_INGEST_TOKEN, BIKVIL_LOG_LEVEL, BIKVIL_PLANT, BIKVIL_HEARTBEAT_TIMEOUT,
# BIKVIL_TRACKING_SHARE_BY, BIKVIL_RECORD_MAX_MB, BIKVIL_RECORD_MAX_AGE_S, BIKVIL_RECORD_FLUSH_S,
# BIKVIL_RECORD_KEEP_MB, BIKVIL_RECORD_KEEP_AGE_S.
version: "3.8"

x-bikvil-env: &bikvil-env
  BIKVIL_ZENOH_MODE: client
  # TLS with mutual authentication: the certificate of the service's role (BIKVIL_SERVICE) from its certs volume
  BIKVIL_ZENOH_CONNECT: tls/router:7447
  BIKVIL_TLS_DIR: /certs
  BIKVIL_DATA_DIR: /data
  BIKVIL_LOG_LEVEL: ${BIKVIL_LOG_LEVEL:-INFO}

x-service-health: &service-health
  test: ["CMD", "python", "/opt/bikvil/healthcheck.py"]
  interval: 10s
  timeout: 8s
  retries: 3
  start_period: 30s

# every service: non-root (the image's USER), read-only root, writable tmpfs /tmp, no capabilities
x-hardened: &hardened
  read_only: true
  tmpfs: ["/tmp:size=256m,mode=1777"]
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  restart: unless-stopped

services:
  # writes the bus's CA and role certificates on first start (kept; `--renew` rotates): the CA (with its key) stays
  # in certs-ca, each service's volume certs-<role> gets ca.crt and that role's pair only (the image's mount points
  # /certs-init/* and /certs belong to uid 10001, so the new volumes do too)
  cert-init:
    <<: *hardened
    image: bikvil/router:${BIKVIL_TAG:-0.1.0}
    restart: "no"
    command: ["python", "-m", "bikvil_shared.pki", "--out", "/certs-init/ca", "--split", "/certs-init"]
    environment:
      BIKVIL_LOG_LEVEL: ${BIKVIL_LOG_LEVEL:-INFO}
    healthcheck: {disable: true}
    volumes:
      - certs-ca:/certs-init/ca
      - certs-router:/certs-init/router
      - certs-ingest:/certs-init/ingest
      - certs-tracking:/certs-init/tracking
      - certs-handpose:/certs-init/handpose
      - certs-learner:/certs-init/learner
      - certs-controller:/certs-init/controller
      - certs-recorder:/certs-init/recorder
      - certs-foxglove:/certs-init/foxglove
    mem_limit: 128m

  router:
    <<: *hardened
    image: bikvil/router:${BIKVIL_TAG:-0.1.0}
    build: &build
      context: .
      dockerfile: deploy/Dockerfile
      args:
        SERVICE: router
        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
    command: ["python", "-m", "bikvil_router", "--listen", "tls/0.0.0.0:7447"]
    environment:
      BIKVIL_SERVICE: router
      BIKVIL_LOG_LEVEL: ${BIKVIL_LOG_LEVEL:-INFO}
      # mTLS with the router's certificate; the access rules are the image's /opt/bikvil/zenoh/access.json5
      BIKVIL_TLS_DIR: /certs
    volumes:
      - certs-router:/certs:ro
    depends_on: [cert-init]
    ports:
      - "${BIKVIL_PUBLISH_ADDR:-127.0.0.1}:${BIKVIL_ROUTER_PORT:-7447}:7447"
    mem_limit: 256m
    healthcheck:
      test: ["CMD", "python", "-m", "bikvil_router.health", "tls/127.0.0.1:7447"]
      interval: 10s
      timeout: 8s
      retries: 3
      start_period: 20s

  ingest:
    <<: *hardened
    image: bikvil/ingest:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      args: {SERVICE: ingest, BASE_IMAGE: "${BASE_IMAGE:-python:3.11-slim}"}
    command: ["python", "-m", "bikvil_ingest"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: ingest
      BIKVIL_INGEST_PORT: "8080"
      # bearer token for the HTTP API; empty: ingest generates one into the demos volume and logs it once
      BIKVIL_INGEST_TOKEN: ${BIKVIL_INGEST_TOKEN:-}
    ports:
      - "${BIKVIL_PUBLISH_ADDR:-127.0.0.1}:${BIKVIL_INGEST_HOST_PORT:-8080}:8080"
    volumes:
      - demos:/data
      - certs-ingest:/certs:ro
    mem_limit: 1g
    depends_on: [cert-init, router]
    healthcheck: *service-health

  tracking:
    <<: *hardened
    image: bikvil/tracking:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      args: {SERVICE: tracking, BASE_IMAGE: "${BASE_IMAGE:-python:3.11-slim}"}
    command: ["python", "-m", "bikvil_tracking"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: tracking
      BIKVIL_TRACKING_SHARE_BY: ${BIKVIL_TRACKING_SHARE_BY:-demo}
    volumes:
      - tracking:/data
      - certs-tracking:/certs:ro
    mem_limit: 3g
    depends_on: [cert-init, router]
    healthcheck: *service-health

  handpose:
    <<: *hardened
    image: bikvil/handpose:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      args: {SERVICE: handpose, APT_LIBS: libgl1 libglib2.0-0, BASE_IMAGE: "${BASE_IMAGE:-python:3.11-slim}"}
    command: ["python", "-m", "bikvil_handpose"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: handpose
    volumes:
      - certs-handpose:/certs:ro
    mem_limit: 2g
    depends_on: [cert-init, router]
    healthcheck: *service-health

  learner:
    <<: *hardened
    image: bikvil/learner:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      args: {SERVICE: learner, BASE_IMAGE: "${BASE_IMAGE:-python:3.11-slim}"}
    command: ["python", "-m", "bikvil_learner"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: learner
      MPLCONFIGDIR: /tmp/matplotlib
    volumes:
      - models:/data
      - certs-learner:/certs:ro
    mem_limit: 2g
    depends_on: [cert-init, router]
    healthcheck: *service-health

  controller:
    <<: *hardened
    image: bikvil/controller:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      # Pinocchio's wheels link the system's OpenMP
      args: {SERVICE: controller, APT_LIBS: libgomp1, BASE_IMAGE: "${BASE_IMAGE:-python:3.11-slim}"}
    command: ["python", "-m", "bikvil_controller", "--robot", "armar6"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: controller
      # the arms' plant: kinematic, mujoco (physics) or bridge (a real robot's joint topics)
      BIKVIL_PLANT: ${BIKVIL_PLANT:-kinematic}
      # the watchdog halts the arms when the operator's heartbeat is older than this (s)
      BIKVIL_HEARTBEAT_TIMEOUT: ${BIKVIL_HEARTBEAT_TIMEOUT:-0.08}
    # no data volume: the controller keeps nothing (its runs are on the bus: state, and in the recorder's MCAP)
    volumes:
      - certs-controller:/certs:ro
    mem_limit: 1g
    depends_on: [cert-init, router]
    healthcheck: *service-health

  recorder:
    <<: *hardened
    image: bikvil/recorder:${BIKVIL_TAG:-0.1.0}
    build:
      <<: *build
      args: {SERVICE: recorder, BASE_IMAGE: "${BASE_IMAGE:-python:3.11-slim}"}
    command: ["python", "-m", "bikvil_recorder"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: recorder
      # a new file beyond this size (MiB) or age (s); readers of the file being written lag at most FLUSH_S (s)
      BIKVIL_RECORD_MAX_MB: ${BIKVIL_RECORD_MAX_MB:-512}
      BIKVIL_RECORD_MAX_AGE_S: ${BIKVIL_RECORD_MAX_AGE_S:-3600}
      BIKVIL_RECORD_FLUSH_S: ${BIKVIL_RECORD_FLUSH_S:-2}
      # retention: oldest files deleted first beyond this total (MiB) or age (s, 7 days); 0 = no limit
      BIKVIL_RECORD_KEEP_MB: ${BIKVIL_RECORD_KEEP_MB:-4096}
      BIKVIL_RECORD_KEEP_AGE_S: ${BIKVIL_RECORD_KEEP_AGE_S:-604800}
    volumes:
      - mcap:/data
      - certs-recorder:/certs:ro
    mem_limit: 256m
    depends_on: [cert-init, router]
    healthcheck: *service-health

  # the live Foxglove view (foxglove.websocket.v1 on ws://localhost:8765; layout deploy/foxglove/bikvil.json);
  # it needs no token of its own, so like every port it is published on 127.0.0.1 only by default
  foxglove:
    <<: *hardened
    image: bikvil/ingest:${BIKVIL_TAG:-0.1.0}
    command: ["python", "-m", "bikvil_ingest.console.foxglove_live"]
    environment:
      <<: *bikvil-env
      BIKVIL_SERVICE: foxglove
      BIKVIL_CONSOLE_FOXGLOVE_PORT: "8765"
    ports:
      - "${BIKVIL_PUBLISH_ADDR:-127.0.0.1}:${BIKVIL_FOXGLOVE_HOST_PORT:-8765}:8765"
    volumes:
      - certs-foxglove:/certs:ro
    mem_limit: 512m
    depends_on: [cert-init, router]
    healthcheck: *service-health

volumes:
  certs-ca: {}  # the bus's CA (ca.key signs certificates) and every role's pair: operators copy theirs from here
  certs-router: {}
  certs-ingest: {}
  certs-tracking: {}
  certs-handpose: {}
  certs-learner: {}
  certs-controller: {}
  certs-recorder: {}
  certs-foxglove: {}
  demos: {}     # ingest: uploaded demo bundles, trajectories (<data>/ingest), the generated token
  tracking: {}  # tracking: canonical object references of each task (<data>/tracking), DON checkpoints
  models: {}    # learner: task models and their pictures (<data>/learner)
  mcap: {}      # recorder: MCAP recordings (<data>/recordings)
