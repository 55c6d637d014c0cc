# bikvil service images: one Dockerfile, the service chosen by the SERVICE build argument, built air-gapped from
# ./wheelhouse (make wheelhouse).
#
#   docker build -f deploy/Dockerfile --build-arg SERVICE=tracking --build-arg BASE_IMAGE=bikvil/base:bookworm \
#       -t bikvil/tracking:0.1.0 .
#
# Every stage here is one the image needs (runtime → deps → final): the legacy builder, which builds every stage
# up to the target, builds nothing of the other services (a file with one target per service made it build all
# seven dependency stages for the first image). The stages' first layers are the same for every service, so the
# build cache shares them.
#
# BASE_IMAGE: any Debian-based image with Python 3.11 (the wheelhouse's Python): python:3.11-slim (default, from a
# registry) or bikvil/base:bookworm (deploy/base/make-base-image.sh, no registry). APT_LIBS: the Debian libraries the
# service's wheels need beyond the base (handpose: libgl1 libglib2.0-0 for MediaPipe's OpenCV; controller: libgomp1
# for Pinocchio), installed with apt
# from the base image's mirror when missing.
# Layers, from the most to the least stable: base + user, the service's pinned third-party wheels (rebuilt only when
# its closure changes; built on the bare base, so a change of the runtime stage reinstalls nothing), the bikvil code
# (a code change rebuilds only this last, small layer).
# The image runs as the unprivileged user bikvil (uid 10001), with /data (its volume) the only place it writes.
ARG BASE_IMAGE=python:3.11-slim

# ---- runtime: base + libraries + user + entrypoint/healthcheck ------------------------------------------------------
FROM ${BASE_IMAGE} AS runtime
ARG APT_LIBS=""
ENV LANG=C.UTF-8 PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    BIKVIL_DATA_DIR=/data BIKVIL_ZENOH_MODE=client BIKVIL_ZENOH_CONNECT=tcp/router:7447
RUN set -e; \
    if [ -n "$APT_LIBS" ] && ! dpkg -s $APT_LIBS >/dev/null 2>&1; then \
        apt-get update && apt-get install -y --no-install-recommends $APT_LIBS \
        && apt-get clean && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin; \
    fi; \
    groupadd --system --gid 10001 bikvil; \
    useradd --system --uid 10001 --gid 10001 --home-dir /data --no-create-home --shell /usr/sbin/nologin bikvil; \
    mkdir -p /data && chown bikvil:bikvil /data && chmod 0750 /data; \
    for d in certs certs-init/ca certs-init/router certs-init/ingest certs-init/tracking certs-init/handpose \
             certs-init/learner certs-init/controller certs-init/recorder certs-init/foxglove; do \
        mkdir -p "/$d" && chown bikvil:bikvil "/$d" && chmod 0750 "/$d"; done
COPY deploy/entrypoint.sh deploy/healthcheck.py deploy/router_mesh.py /opt/bikvil/
# the router's access rules (generated from the topic registry; bikvil_shared.tls looks here first)
COPY deploy/zenoh/access.json5 /opt/bikvil/zenoh/access.json5
WORKDIR /data
ENTRYPOINT ["/opt/bikvil/entrypoint.sh"]

# ---- deps: the service's pinned third-party closure into a venv (only this service's wheels are in its context) ----
# straight on the base, not on runtime: a change of the runtime stage (user, directories, entrypoint) does not
# reinstall any dependency
FROM ${BASE_IMAGE} AS deps
ENV PIP_NO_INDEX=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
RUN python3 -m venv /opt/venv
ARG SERVICE
COPY wheelhouse/img/${SERVICE}/ /wheels/
RUN test -s /wheels/req.txt || { echo "no wheelhouse/img/${SERVICE}: make wheelhouse (SERVICE=${SERVICE})" >&2; exit 2; }; \
    /opt/venv/bin/pip install --no-index --find-links /wheels -r /wheels/req.txt

# ---- the image: runtime + the service's venv + the bikvil code (small last layer) ---------------------------------
FROM runtime
ARG SERVICE
COPY --from=deps /opt/venv /opt/venv
COPY wheelhouse/code/${SERVICE}/ /tmp/wheels/
RUN pip install --no-index --no-deps --no-cache-dir --disable-pip-version-check /tmp/wheels/*.whl \
    && pip check && rm -rf /tmp/wheels \
    && if [ "$SERVICE" = handpose ]; then ! pip show -q opencv-python-headless 2>/dev/null; fi
ENV BIKVIL_SERVICE=${SERVICE}
USER 10001:10001
# router: 7447 (Zenoh), ingest: 8080 (HTTP); published by the compose file / Services, not here
HEALTHCHECK --interval=10s --timeout=8s --start-period=30s --retries=3 CMD ["python", "/opt/bikvil/healthcheck.py"]
# no CMD: the entrypoint runs `python -m bikvil_$BIKVIL_SERVICE` when no command is given
