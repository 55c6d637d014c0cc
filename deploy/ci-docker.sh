#!/usr/bin/env bash
# CI preparation for the Docker tier (tests/deploy/test_docker_e2e.py): called by .ci/run as root.
#
#   deploy/ci-docker.sh          install docker.io/debootstrap if missing, start dockerd if not running,
#                                wait until it answers, make the wheelhouse and the base image if missing.
#
# Apt packages: docker.io debootstrap (docker-compose only for manual `docker-compose up`).
# Environment: BIKVIL_DOCKER_WAIT_S (60), BIKVIL_DOCKERD_LOG (/tmp/dockerd.log), BIKVIL_CI_NO_WHEELHOUSE=1.
set -euo pipefail
cd "$(dirname "$0")/.."
WAIT_S="${BIKVIL_DOCKER_WAIT_S:-60}"
LOG="${BIKVIL_DOCKERD_LOG:-/tmp/dockerd.log}"
t0=$(date +%s)

need=""
command -v dockerd >/dev/null || need="$need docker.io"
command -v debootstrap >/dev/null || need="$need debootstrap"
if [ -n "$need" ]; then
    echo "ci-docker: apt-get install$need"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $need >/dev/null
fi

if ! docker info >/dev/null 2>&1; then
    echo "ci-docker: starting dockerd (log $LOG)"
    # overlay2 where the kernel/filesystem allows it, vfs otherwise (slow but works everywhere)
    nohup dockerd --storage-driver overlay2 >"$LOG" 2>&1 &
    pid=$!
    for _ in $(seq "$WAIT_S"); do docker info >/dev/null 2>&1 && break; sleep 1; done
    if ! docker info >/dev/null 2>&1; then
        echo "ci-docker: overlay2 failed ($(grep -m1 -i 'error' "$LOG" || true)); retrying with vfs"
        kill "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true   # the dockerd started above
        nohup dockerd --storage-driver vfs >"$LOG" 2>&1 &
        for _ in $(seq "$WAIT_S"); do docker info >/dev/null 2>&1 && break; sleep 1; done
    fi
fi
docker info >/dev/null 2>&1 || { echo "ci-docker: dockerd does not answer, see $LOG" >&2; exit 1; }
echo "ci-docker: dockerd up ($(docker info -f '{{.Driver}}' 2>/dev/null) storage)"
# on a reused machine every rebuild leaves its old images untagged: drop them (a full disk fails the build)
docker image prune -f >/dev/null 2>&1 || true

if [ "${BIKVIL_CI_NO_WHEELHOUSE:-0}" != 1 ] && [ ! -d wheelhouse/code/router ]; then
    deploy/wheelhouse.sh
fi
deploy/base/make-base-image.sh bikvil/base:bookworm
echo "ci-docker: ready in $(( $(date +%s) - t0 )) s"
