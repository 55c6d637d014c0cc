#!/bin/sh
# Container entrypoint: name this instance <service>-<hostname> (unique per container / pod, and known to the
# health check, which computes the same name), then run the service command.
: "${BIKVIL_SERVICE:=bikvil}"
: "${BIKVIL_INSTANCE:=${BIKVIL_SERVICE}-$(hostname)}"
export BIKVIL_SERVICE BIKVIL_INSTANCE
exec "$@"
