#!/usr/bin/env bash
# Make the Debian base image bikvil/base:bookworm with debootstrap + docker import (no registry needed).
#
#   deploy/base/make-base-image.sh [TAG]         (as root; needs debootstrap and a running dockerd)
#
# Environment: BIKVIL_DEBIAN_MIRROR (default http://deb.debian.org/debian), BIKVIL_DEBIAN_SUITE (bookworm),
# BIKVIL_BASE_FORCE=1 rebuilds even when the image exists.
# The image carries only Python 3.11 (Debian bookworm's python3, matching the wheelhouse), python3-venv, pip and
# CA certificates: what every service needs. The wheels bring their own native libraries (numpy.libs, torch/lib,
# opencv_python_headless.libs, ...); an image that needs more Debian libraries names them in its APT_LIBS build
# argument (handpose: libgl1 libglib2.0-0 for MediaPipe's OpenCV), installed from the same mirror at build time.
set -euo pipefail

TAG="${1:-bikvil/base:bookworm}"
MIRROR="${BIKVIL_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
SUITE="${BIKVIL_DEBIAN_SUITE:-bookworm}"
PACKAGES="python3,python3-venv,python3-pip,ca-certificates"

if [ "${BIKVIL_BASE_FORCE:-0}" != 1 ] && docker image inspect "$TAG" >/dev/null 2>&1; then
    echo "base image $TAG exists (BIKVIL_BASE_FORCE=1 rebuilds it)"
    exit 0
fi
command -v debootstrap >/dev/null || { echo "debootstrap missing: apt-get install -y debootstrap" >&2; exit 2; }
[ "$(id -u)" = 0 ] || { echo "debootstrap needs root" >&2; exit 2; }

ROOTFS="$(mktemp -d /tmp/bikvil-rootfs.XXXXXX)"
trap 'rm -rf "$ROOTFS"' EXIT
start=$(date +%s)
debootstrap --variant=minbase --include="$PACKAGES" "$SUITE" "$ROOTFS" "$MIRROR"

# slim the tree: apt lists and caches, docs, man pages, locales other than C
rm -rf "$ROOTFS"/var/lib/apt/lists/* "$ROOTFS"/var/cache/apt/*.bin "$ROOTFS"/var/cache/apt/archives/*.deb \
       "$ROOTFS"/usr/share/doc/* "$ROOTFS"/usr/share/man/* "$ROOTFS"/usr/share/info/* \
       "$ROOTFS"/var/log/*.log "$ROOTFS"/tmp/*
find "$ROOTFS"/usr/share/locale -mindepth 1 -maxdepth 1 ! -name 'C*' -exec rm -rf {} + 2>/dev/null || true
echo "deb $MIRROR $SUITE main" > "$ROOTFS"/etc/apt/sources.list
ln -sf /usr/bin/python3 "$ROOTFS"/usr/local/bin/python

tar --numeric-owner -C "$ROOTFS" -c . | docker import \
    -c 'ENV LANG=C.UTF-8 PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    -c 'CMD ["/bin/bash"]' \
    -m "bikvil base: debootstrap $SUITE minbase + python3" - "$TAG"
echo "made $TAG in $(( $(date +%s) - start )) s: $(docker image inspect -f '{{.Size}}' "$TAG" | awk '{printf "%.0f MB", $1/1e6}')"
