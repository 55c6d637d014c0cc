# bikvil: make setup | run | test | bench | schemas | wheelhouse | images
PY ?= python3
VENV ?= .venv
HANDPOSE_VENV ?= .venv-handpose
PIP = $(VENV)/bin/pip
PACKAGES = -e proto -e shared -e services/router -e services/recorder -e services/ingest -e services/tracking \
           -e services/learner -e services/controller -e services/synth -e services/cli

.PHONY: setup run test bench schemas wheelhouse images clean

$(VENV)/.done: proto/pyproject.toml shared/pyproject.toml $(wildcard services/*/pyproject.toml) requirements-dev.txt
	$(PY) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q $(PACKAGES) -r requirements-dev.txt
	touch $@

$(HANDPOSE_VENV)/.done: services/handpose/pyproject.toml proto/pyproject.toml shared/pyproject.toml
	$(PY) -m venv $(HANDPOSE_VENV)
	$(HANDPOSE_VENV)/bin/pip install -q --upgrade pip
	$(HANDPOSE_VENV)/bin/pip install -q "numpy<2" mediapipe==0.10.21 -e proto -e shared -e services/handpose pytest pytest-timeout
	touch $@

setup: $(VENV)/.done $(HANDPOSE_VENV)/.done

run: setup
	$(VENV)/bin/bikvil main-job

test: setup
	$(VENV)/bin/python -m pytest tests -q --timeout=900 -p no:cacheprovider
	$(HANDPOSE_VENV)/bin/python -m pytest tests/handpose -q --timeout=600 -p no:cacheprovider

bench: setup
	$(VENV)/bin/python bench/run.py

schemas: $(VENV)/.done
	$(VENV)/bin/python -m bikvil_proto.schemas

# --- deploy (H8) ---
# make wheelhouse  → ./wheelhouse (pip download/wheel of every image's dependencies + the bikvil wheels)
# make base-image  → bikvil/base:bookworm (debootstrap + docker import; no registry needed)
# make images      → bikvil/<service>:0.1.0 from the wheelhouse (BASE_IMAGE=python:3.11-slim where a registry is)
BASE_IMAGE ?= bikvil/base:bookworm
IMAGE_TAG ?= 0.1.0
.PHONY: base-image

wheelhouse:  # uses .venv and .venv-handpose (make setup) for the pins
	deploy/wheelhouse.sh

base-image:
	deploy/base/make-base-image.sh bikvil/base:bookworm

images: wheelhouse
	BASE_IMAGE=$(BASE_IMAGE) IMAGE_TAG=$(IMAGE_TAG) deploy/build-images.sh
