#!/bin/sh
# Container entrypoint: name this instance <service>-<hostname> (unique per container / pod, and known to the
# health check, which computes the same name), then run the command — by default the service itself,
# `python -m bikvil_<service>` (BIKVIL_SERVICE is set by the image).
: "${BIKVIL_SERVICE:=bikvil}"
: "${BIKVIL_INSTANCE:=${BIKVIL_SERVICE}-$(hostname)}"
export BIKVIL_SERVICE BIKVIL_INSTANCE
[ "$#" -gt 0 ] || set -- python -m "bikvil_${BIKVIL_SERVICE}"
exec "$@"
