#!/usr/bin/env bash
# Build every service image from ./wheelhouse (make images); prints the build time and size of each.
#
#   deploy/build-images.sh [SERVICE...]     BASE_IMAGE (default bikvil/base:bookworm), IMAGE_TAG (0.1.0)
set -euo pipefail
cd "$(dirname "$0")/.."
BASE_IMAGE="${BASE_IMAGE:-bikvil/base:bookworm}"
IMAGE_TAG="${IMAGE_TAG:-0.1.0}"
SERVICES="${*:-router ingest tracking handpose learner controller recorder}"
[ -d wheelhouse/deps ] && [ -d wheelhouse/req ] || { echo "no wheelhouse: run make wheelhouse first" >&2; exit 2; }
docker image inspect "$BASE_IMAGE" >/dev/null 2>&1 || \
    { echo "base image $BASE_IMAGE missing: make base-image (or BASE_IMAGE=python:3.11-slim with a registry)" >&2; exit 2; }
for s in $SERVICES; do
    t0=$(date +%s)
    docker build -q -f deploy/Dockerfile --build-arg BASE_IMAGE="$BASE_IMAGE" --target "$s" \
        -t "bikvil/$s:$IMAGE_TAG" . >/dev/null
    size=$(docker image inspect -f '{{.Size}}' "bikvil/$s:$IMAGE_TAG")
    echo "image bikvil/$s:$IMAGE_TAG: $(( $(date +%s) - t0 )) s, $(( size / 1000000 )) MB"
done
