# bikvil service images, one target per service, built air-gapped from ./wheelhouse (make wheelhouse).
#
#   docker build -f deploy/Dockerfile --target tracking -t bikvil/tracking:0.1.0 \
#       --build-arg BASE_IMAGE=bikvil/base:bookworm .
#
# BASE_IMAGE: any Debian-based image with Python 3.11 (the wheelhouse's Python): python:3.11-slim (default,
# from a registry) or bikvil/base:bookworm (deploy/base/make-base-image.sh, no registry). The bikvil base
# already has the shared libraries; on another base they are installed with apt (the only network use).
# Layers, from the most to the least stable: base + venv, third-party wheels, each service's pinned
# dependencies, then the bikvil code (so a code change rebuilds only the last, small layer of each image).
ARG BASE_IMAGE=python:3.11-slim

# ---- runtime: base + libraries + entrypoint/healthcheck (the venv comes whole from a deps stage) --------------------------------------
FROM ${BASE_IMAGE} AS runtime
ENV LANG=C.UTF-8 PYTHONUNBUFFERED=1 VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    MUJOCO_GL=egl PYOPENGL_PLATFORM=egl \
    BIKVIL_DATA_DIR=/data BIKVIL_ZENOH_MODE=client BIKVIL_ZENOH_CONNECT=tcp/router:7447
RUN set -e; libs="libusb-1.0-0 libgl1 libegl1 libglib2.0-0 libgomp1"; \
    if ! dpkg -s $libs >/dev/null 2>&1; then \
        apt-get update && apt-get install -y --no-install-recommends $libs && rm -rf /var/lib/apt/lists/*; \
    fi; \
    mkdir -p /data
COPY deploy/entrypoint.sh deploy/healthcheck.py deploy/router_mesh.py /opt/bikvil/
WORKDIR /data
ENTRYPOINT ["/opt/bikvil/entrypoint.sh"]

# ---- venv: an empty virtual environment, the start of every dependency stage -----------------------------
FROM runtime AS venv
ENV PIP_NO_INDEX=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
RUN python3 -m venv /opt/venv

# ---- one dependency stage per service: its pinned third-party closure, into the venv --------------------------
FROM venv AS deps-router
COPY wheelhouse/img/router/ /wheels/
RUN pip install --no-index --find-links /wheels -r /wheels/req.txt

FROM venv AS deps-ingest
COPY wheelhouse/img/ingest/ /wheels/
RUN pip install --no-index --find-links /wheels -r /wheels/req.txt

FROM venv AS deps-tracking
COPY wheelhouse/img/tracking/ /wheels/
RUN pip install --no-index --find-links /wheels -r /wheels/req.txt

FROM venv AS deps-handpose
COPY wheelhouse/img/handpose/ /wheels/
RUN pip install --no-index --find-links /wheels -r /wheels/req.txt

FROM venv AS deps-learner
COPY wheelhouse/img/learner/ /wheels/
RUN pip install --no-index --find-links /wheels -r /wheels/req.txt

FROM venv AS deps-controller
COPY wheelhouse/img/controller/ /wheels/
RUN pip install --no-index --find-links /wheels -r /wheels/req.txt

FROM venv AS deps-recorder
COPY wheelhouse/img/recorder/ /wheels/
RUN pip install --no-index --find-links /wheels -r /wheels/req.txt

# ---- final images: runtime + that service's dependencies (cached) + the bikvil code (small last layer) ----------
FROM runtime AS router
COPY --from=deps-router /opt/venv /opt/venv
COPY wheelhouse/bikvil/bikvil_proto-*.whl wheelhouse/bikvil/bikvil_shared-*.whl wheelhouse/bikvil/bikvil_router-*.whl /tmp/wheels/
RUN pip install --no-index --no-deps --no-cache-dir --disable-pip-version-check /tmp/wheels/*.whl && pip check \
    && rm -rf /tmp/wheels
ENV BIKVIL_SERVICE=router BIKVIL_ZENOH_CONNECT=
EXPOSE 7447
HEALTHCHECK --interval=10s --timeout=8s --start-period=20s --retries=3 \
    CMD ["python", "-m", "bikvil_router.health", "tcp/127.0.0.1:7447"]
CMD ["python", "-m", "bikvil_router", "--listen", "tcp/0.0.0.0:7447"]

FROM runtime AS ingest
COPY --from=deps-ingest /opt/venv /opt/venv
COPY wheelhouse/bikvil/bikvil_proto-*.whl wheelhouse/bikvil/bikvil_shared-*.whl wheelhouse/bikvil/bikvil_ingest-*.whl /tmp/wheels/
RUN pip install --no-index --no-deps --no-cache-dir --disable-pip-version-check /tmp/wheels/*.whl && pip check \
    && rm -rf /tmp/wheels
ENV BIKVIL_SERVICE=ingest
EXPOSE 8080
HEALTHCHECK --interval=10s --timeout=8s --start-period=30s --retries=3 CMD ["python", "/opt/bikvil/healthcheck.py"]
CMD ["python", "-m", "bikvil_ingest"]

FROM runtime AS tracking
COPY --from=deps-tracking /opt/venv /opt/venv
COPY wheelhouse/bikvil/bikvil_proto-*.whl wheelhouse/bikvil/bikvil_shared-*.whl wheelhouse/bikvil/bikvil_tracking-*.whl /tmp/wheels/
RUN pip install --no-index --no-deps --no-cache-dir --disable-pip-version-check /tmp/wheels/*.whl && pip check \
    && rm -rf /tmp/wheels
ENV BIKVIL_SERVICE=tracking
HEALTHCHECK --interval=10s --timeout=8s --start-period=30s --retries=3 CMD ["python", "/opt/bikvil/healthcheck.py"]
CMD ["python", "-m", "bikvil_tracking"]

FROM runtime AS handpose
COPY --from=deps-handpose /opt/venv /opt/venv
COPY wheelhouse/bikvil/bikvil_proto-*.whl wheelhouse/bikvil/bikvil_shared-*.whl wheelhouse/bikvil/bikvil_handpose-*.whl /tmp/wheels/
RUN pip install --no-index --no-deps --no-cache-dir --disable-pip-version-check /tmp/wheels/*.whl && pip check && ! pip show -q opencv-python-headless 2>/dev/null \
    && rm -rf /tmp/wheels
ENV BIKVIL_SERVICE=handpose
HEALTHCHECK --interval=10s --timeout=8s --start-period=30s --retries=3 CMD ["python", "/opt/bikvil/healthcheck.py"]
CMD ["python", "-m", "bikvil_handpose"]

FROM runtime AS learner
COPY --from=deps-learner /opt/venv /opt/venv
COPY wheelhouse/bikvil/bikvil_proto-*.whl wheelhouse/bikvil/bikvil_shared-*.whl wheelhouse/bikvil/bikvil_learner-*.whl /tmp/wheels/
RUN pip install --no-index --no-deps --no-cache-dir --disable-pip-version-check /tmp/wheels/*.whl && pip check \
    && rm -rf /tmp/wheels
ENV BIKVIL_SERVICE=learner
HEALTHCHECK --interval=10s --timeout=8s --start-period=30s --retries=3 CMD ["python", "/opt/bikvil/healthcheck.py"]
CMD ["python", "-m", "bikvil_learner"]

FROM runtime AS controller
COPY --from=deps-controller /opt/venv /opt/venv
COPY wheelhouse/bikvil/bikvil_proto-*.whl wheelhouse/bikvil/bikvil_shared-*.whl wheelhouse/bikvil/bikvil_controller-*.whl /tmp/wheels/
RUN pip install --no-index --no-deps --no-cache-dir --disable-pip-version-check /tmp/wheels/*.whl && pip check \
    && rm -rf /tmp/wheels
ENV BIKVIL_SERVICE=controller
HEALTHCHECK --interval=10s --timeout=8s --start-period=30s --retries=3 CMD ["python", "/opt/bikvil/healthcheck.py"]
CMD ["python", "-m", "bikvil_controller", "--robot", "armar6"]

FROM runtime AS recorder
COPY --from=deps-recorder /opt/venv /opt/venv
COPY wheelhouse/bikvil/bikvil_proto-*.whl wheelhouse/bikvil/bikvil_shared-*.whl wheelhouse/bikvil/bikvil_recorder-*.whl /tmp/wheels/
RUN pip install --no-index --no-deps --no-cache-dir --disable-pip-version-check /tmp/wheels/*.whl && pip check \
    && rm -rf /tmp/wheels
ENV BIKVIL_SERVICE=recorder
HEALTHCHECK --interval=10s --timeout=8s --start-period=30s --retries=3 CMD ["python", "/opt/bikvil/healthcheck.py"]
CMD ["python", "-m", "bikvil_recorder"]
