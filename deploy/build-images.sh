#!/usr/bin/env bash
# Build every service image from ./wheelhouse (make images) as docker-compose.yml says (through
# deploy/compose_sdk.py: the same build arguments as `docker compose build`, no Compose needed); prints the build
# time and size of each, then removes the untagged images the builds leave (the deps stages and superseded images).
#
#   deploy/build-images.sh [SERVICE...]     BASE_IMAGE (default bikvil/base:bookworm), BIKVIL_TAG (0.1.0),
#                                           PY (.venv/bin/python, needs the docker package),
#                                           BIKVIL_KEEP_BUILD_CACHE=1: keep each deps stage as bikvil/cache:<service>
#                                           (~ the venv's size each; a code change then rebuilds only the code layer)
set -euo pipefail
cd "$(dirname "$0")/.."
export BASE_IMAGE="${BASE_IMAGE:-bikvil/base:bookworm}"
export BIKVIL_TAG="${BIKVIL_TAG:-${IMAGE_TAG:-0.1.0}}"
PY="${PY:-.venv/bin/python}"
[ -d wheelhouse/img ] && [ -d wheelhouse/code ] || { echo "no wheelhouse: run make wheelhouse first" >&2; exit 2; }
docker info >/dev/null 2>&1 || { echo "no Docker daemon answers: start dockerd (deploy/README.md, step 1)" >&2; exit 2; }
docker image inspect "$BASE_IMAGE" >/dev/null 2>&1 || \
    { echo "base image $BASE_IMAGE missing: make base-image (or BASE_IMAGE=python:3.11-slim with a registry)" >&2; exit 2; }
cache=()
[ "${BIKVIL_KEEP_BUILD_CACHE:-0}" = 1 ] && cache=(--cache-tag bikvil/cache)
t0=$(date +%s)
"$PY" deploy/compose_sdk.py build "${cache[@]}" "$@"
before=$(docker system df --format '{{.Type}} {{.Size}}' | awk '$1=="Images"{print $2}')
docker image prune -f >/dev/null
echo "images built in $(( $(date +%s) - t0 )) s; untagged images removed (images $before -> $(docker system df --format '{{.Type}} {{.Size}}' | awk '$1=="Images"{print $2}'))"
