#!/usr/bin/env bash
# The Secrets the manifests mount (nothing secret is in the repository):
#   bikvil-certs-<role>   ca.crt, <role>.crt, <role>.key of each service's role (router, ingest, tracking, ...)
#   bikvil-ingest-token   token: the ingest HTTP API's bearer token (random, 256 bits)
#
#   deploy/k8s/secrets.sh CERTS_DIR            # create or update them with kubectl (namespace bikvil)
#   DRY_RUN=1 deploy/k8s/secrets.sh CERTS_DIR  # print the manifests instead
#
# CERTS_DIR is written by `bikvil certs --out CERTS_DIR` (missing certificates are made; keep ca.key offline).
# Rotation: `bikvil certs --out CERTS_DIR --renew`, run this again, then `kubectl -n bikvil rollout restart`.
set -euo pipefail
dir="${1:?usage: secrets.sh CERTS_DIR}"
ns="${NAMESPACE:-bikvil}"
py="${PYTHON:-python3}"
"$py" -m bikvil_shared.pki --out "$dir" >/dev/null
apply() { if [ "${DRY_RUN:-0}" = 1 ]; then cat; echo "---"; else kubectl apply -f -; fi; }
for role in router ingest tracking handpose learner controller recorder; do
    kubectl create secret generic "bikvil-certs-$role" -n "$ns" --dry-run=client -o yaml \
        --from-file=ca.crt="$dir/ca.crt" --from-file="$role.crt=$dir/$role.crt" \
        --from-file="$role.key=$dir/$role.key" | apply
done
token="${BIKVIL_INGEST_TOKEN:-$("$py" -c 'import secrets; print(secrets.token_urlsafe(32))')}"
kubectl create secret generic bikvil-ingest-token -n "$ns" --dry-run=client -o yaml \
    --from-literal=token="$token" | apply
[ -n "${BIKVIL_INGEST_TOKEN:-}" ] || echo "ingest token (keep it; clients send Authorization: Bearer <token>): $token" >&2
