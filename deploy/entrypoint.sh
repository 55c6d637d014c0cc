#!/bin/sh
# Container entrypoint: name this instance <service>-<hostname> (unique per container / pod, and known to the
# health check, which computes the same name), then run the command — by default the service itself,
# `python -m bikvil_<service>` (BIKVIL_SERVICE is set by the image).
: "${BIKVIL_SERVICE:=bikvil}"
: "${BIKVIL_INSTANCE:=${BIKVIL_SERVICE}-$(hostname)}"
export BIKVIL_SERVICE BIKVIL_INSTANCE
# secure bus (BIKVIL_TLS_DIR): wait up to 60 s for compose's cert-init to give this role its certificate
if [ -n "${BIKVIL_TLS_DIR:-}" ]; then
    n=0
    while [ ! -s "$BIKVIL_TLS_DIR/${BIKVIL_TLS_ROLE:-$BIKVIL_SERVICE}.key" ] && [ "$n" -lt 120 ]; do sleep 0.5; n=$((n + 1)); done
fi
[ "$#" -gt 0 ] || set -- python -m "bikvil_${BIKVIL_SERVICE}"
exec "$@"
