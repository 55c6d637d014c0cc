# bikvil: make setup | run | test | bench | schemas | wheelhouse | images
PY ?= python3
VENV ?= .venv
HANDPOSE_VENV ?= .venv-handpose
PIP = $(VENV)/bin/pip
PACKAGES = -e proto -e shared -e services/router -e services/recorder -e services/ingest -e services/tracking \
           -e services/learner -e services/controller -e services/synth -e services/cli

.PHONY: setup apt run test test-slow test-all test-long bench schemas wheelhouse images clean

$(VENV)/.done: proto/pyproject.toml shared/pyproject.toml $(wildcard services/*/pyproject.toml) requirements-dev.txt | apt
	$(PY) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q $(PACKAGES) -r requirements-dev.txt
	touch $@

$(HANDPOSE_VENV)/.done: services/handpose/pyproject.toml proto/pyproject.toml shared/pyproject.toml | apt
	$(PY) -m venv $(HANDPOSE_VENV)
	$(HANDPOSE_VENV)/bin/pip install -q --upgrade pip
	$(HANDPOSE_VENV)/bin/pip install -q "numpy<2" mediapipe==0.10.21 -e proto -e shared -e services/handpose pytest pytest-timeout
	touch $@

# Debian packages first (deploy/apt-packages.txt): installed when missing as root, else the apt-get line is printed
apt:
	bash deploy/apt-ensure.sh

setup: apt $(VENV)/.done $(HANDPOSE_VENV)/.done

run: setup
	$(VENV)/bin/bikvil main-job

# fast tier (unit, service, one e2e; <= 10 min on 2 cores): everything not marked slow, docker or long, on two
# pytest-xdist workers, one file at a time each (module fixtures stay whole), the `heavy` files first
PYTEST = $(VENV)/bin/python -m pytest -q -p no:cacheprovider
test: setup
	$(PYTEST) tests -m "not slow and not docker and not long" --timeout=900 -n 2 --dist loadfile --no-loadscope-reorder
	$(HANDPOSE_VENV)/bin/python -m pytest tests/handpose -q --timeout=600 -p no:cacheprovider

# slow tier: Docker (tier 2), the fault matrix (trajectories; six tiny bundles through perception), long randomised
# runs, the browser, recordings
test-slow: setup
	$(PYTEST) tests -m "(slow or docker) and not long" --timeout=1800

test-all: test test-slow

# long tier (not in CI: hours on 2 cores): the ten-demo pour-water e2e, the six-demo e2e inside Docker
test-long: setup
	$(PYTEST) tests -m long --timeout=7200

bench: setup
	$(VENV)/bin/python bench/run.py

schemas: $(VENV)/.done
	$(VENV)/bin/python -m bikvil_proto.schemas

# --- deploy (H8) ---
# make wheelhouse  → ./wheelhouse (pip download/wheel of every image's dependencies + the bikvil wheels)
# make base-image  → bikvil/base:bookworm (debootstrap + docker import; no registry needed)
# make images      → bikvil/<service>:0.1.0 from the wheelhouse (BASE_IMAGE=python:3.11-slim where a registry is),
#                    then removes the untagged images the builds leave (BIKVIL_KEEP_BUILD_CACHE=1 keeps the deps
#                    stages as bikvil/cache:<service> for fast code-only rebuilds); steps in order: deploy/README.md
BASE_IMAGE ?= bikvil/base:bookworm
IMAGE_TAG ?= 0.1.0
.PHONY: base-image

wheelhouse:  # uses .venv and .venv-handpose (make setup) for the pins
	deploy/wheelhouse.sh

base-image:
	deploy/base/make-base-image.sh bikvil/base:bookworm

images: wheelhouse
	BASE_IMAGE=$(BASE_IMAGE) IMAGE_TAG=$(IMAGE_TAG) deploy/build-images.sh
