# Two commands do everything on a fresh machine: `make smoke` and `make test`.
# Every target sets itself up first (a .venv with the project and its dependencies, and libLLVM).

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
MANIFEST ?= manifests/smoke.yaml
WORKERS ?=
OUT ?=
# EXECUTOR=ray runs the tasks on Ray (a local instance, or the cluster at ADDRESS).
EXECUTOR ?=
ADDRESS ?=
RUNARGS := --manifest $(MANIFEST) $(if $(WORKERS),--workers $(WORKERS)) $(if $(OUT),--out $(OUT)) \
           $(if $(EXECUTOR),--executor $(EXECUTOR)) $(if $(ADDRESS),--address $(ADDRESS))

.PHONY: setup llvm browser smoke run scenes groundtruth train-r train-q eval eval-scene import-scene base-scenes test \
        test-fast lint bench-tracer bench-groundtruth bench-guided bench-executor gpu-check validate clean eval-learned eval-applications \
        ship-checkpoint render report-html

setup: $(STAMP) llvm

llvm:
	@bash tools/ensure-llvm.sh

# Headless Chromium for the viewer's browser test (selenium comes with the dev extra).
browser:
	@bash tools/ensure-chromium.sh

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 10))' || \
	    { echo "error: Python 3.10 or newer is needed (PYTHON=$(PYTHON))" >&2; exit 1; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || \
	    { echo "error: '$(PYTHON) -m venv' failed; on Debian/Ubuntu: apt-get install python3-venv" >&2; exit 1; }
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $@

# The main job on the smoke manifest: every stage that exists, in order.
smoke: setup
	$(PY) -m pipeline run $(RUNARGS)

# Same as smoke, on any manifest: make run MANIFEST=manifests/paper.yaml WORKERS=2
run: setup
	$(PY) -m pipeline run $(RUNARGS)

# One stage on a manifest: make scenes MANIFEST=manifests/paper.yaml
scenes: setup
	$(PY) -m pipeline scenegen $(RUNARGS)

groundtruth: setup
	$(PY) -m pipeline groundtruth $(RUNARGS)

# The R-networks on the groundtruth's train split, compared on its test split (Fig. 7).
train-r: setup
	$(PY) -m pipeline train_r $(RUNARGS)

# The Q-network on a trained R-network: pre-training, Algorithm 1, ranking and Fig. 10.
train-q: setup
	$(PY) -m pipeline train_q $(RUNARGS)

# The eval stage on a manifest's test scenes (timed: one scene at a time, every core).
eval: setup
	$(PY) -m pipeline eval $(RUNARGS)

# One scene, every method: make eval-scene SCENE=../shared/scenes/veach-lamp/scene.xml DIR=out
BUDGETS ?= 10,30,60
eval-scene: setup
	@test -n "$(SCENE)" -a -n "$(DIR)" || { echo "usage: make eval-scene SCENE=... DIR=... [BUDGETS=10,30,60]" >&2; exit 2; }
	$(PY) -m pipeline eval-scene --scene "$(SCENE)" --out "$(DIR)" --budgets $(BUDGETS)

# The viewer of eval report folders or of an eval stage folder, rewritten: make report-html DIR=runs/smoke/eval
report-html: setup
	@test -n "$(DIR)" || { echo "usage: make report-html DIR=..." >&2; exit 2; }
	$(PY) -m pipeline report-html "$(DIR)"

# The learned method's equal-time tables, NEE on and off (scenegen, then eval; about 70 minutes
# on 2 cores): runs/learned and runs/learned-nee-off.
eval-learned: setup
	for m in learned learned-nee-off; do \
	  $(PY) -m pipeline scenegen --manifest manifests/$$m.yaml && \
	  $(PY) -m pipeline eval --manifest manifests/$$m.yaml || exit $$?; done

eval-applications: setup
	for m in applications applications-indirect; do \
	  $(PY) -m pipeline scenegen --manifest manifests/$$m.yaml && \
	  $(PY) -m pipeline eval --manifest manifests/$$m.yaml || exit $$?; done
	$(PY) -m pipeline eval --manifest manifests/applications-glossy.yaml

# The shipped checkpoint from a run that went through train_r and train_q.
RUN ?= runs/cpu
ship-checkpoint: setup
	$(PY) -m pipeline ship-checkpoint --run $(RUN) --out pipeline/models/cpu

# A scene whose XML names <integrator type="learned_guiding">: make render SCENE=... IMAGE=out.exr
SPP ?= 64
render: setup
	@test -n "$(SCENE)" -a -n "$(IMAGE)" || { echo "usage: make render SCENE=... IMAGE=out.exr [SPP=64]" >&2; exit 2; }
	$(PY) -m pipeline render --scene "$(SCENE)" --out "$(IMAGE)" --spp $(SPP)

# make import-scene FILE=path/to/scene.xml DIR=out/folder
import-scene: setup
	@test -n "$(FILE)" -a -n "$(DIR)" || { echo "usage: make import-scene FILE=... DIR=..." >&2; exit 2; }
	$(PY) -m pipeline import-scene "$(FILE)" --out "$(DIR)"

base-scenes: setup
	$(PY) -m pipeline base-scenes

validate: setup
	$(PY) -m pipeline validate --manifest $(MANIFEST)

test: setup browser
	$(PY) -m ruff check pipeline tests tools
	$(PY) -m pytest -q tests

# Unit tests only: skips the statistical and end-to-end tests marked slow.
test-fast: setup
	$(PY) -m pytest -q -m "not slow" tests

lint: setup
	$(PY) -m ruff check pipeline tests tools

bench-tracer: setup
	$(PY) -m pipeline bench tracer --scene cornell-box --json

bench-groundtruth: setup
	$(PY) -m pipeline bench groundtruth --scene cornell-box --json

# The Ray executor's overhead over the local one on the smoke groundtruth (same workers, threads).
bench-executor: setup
	$(PY) -m pipeline bench executor --json

# The GPU path end to end on the smoke manifest against the CPU path (needs an NVIDIA GPU).
gpu-check: setup
	bash tools/gpu_check.sh

bench-guided: setup
	$(PY) -m pipeline bench guided --scene cornell-box --json

clean:
	rm -rf runs .pytest_cache .ruff_cache
