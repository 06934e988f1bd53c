# Two commands set everything up on a fresh machine: `make run` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test lint bench data train clean-venv prereqs prereqs-test
# The set-up steps run in order (system packages, then pip); never two apt-gets at once.
.NOTPARALLEL:

# System packages the wheels need (setup/install_prereqs; installs them as root or with password-less
# sudo, else prints the apt-get command). Run every time: a no-op check when all are installed.
prereqs:
	@PYTHON=$(PYTHON) setup/install_prereqs
# ...and those the tests need too (Chromium, for the replay's browser test).
prereqs-test:
	@PYTHON=$(PYTHON) setup/install_prereqs --test

$(STAMP): pyproject.toml | prereqs
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first and exact: the local CPU wheel, never a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

run: $(STAMP)
	$(PY) -m dexgrasp_system.run_station $(ARGS)

# DEXGRASP_REQUIRE_BROWSER: the browser test fails instead of skipping when Chromium is missing.
test: prereqs-test $(STAMP)
	$(VENV)/bin/ruff check .
	DEXGRASP_REQUIRE_BROWSER=1 $(VENV)/bin/pytest $(PYTEST_ARGS)

# The dataset job: resumable, one Ray task per object; pass e.g. ARGS="--max-objects 20 --num-workers 2".
# Then the relaxed positives that make train's sampler fine-tune learns (data.relax; up-to-date files are skipped).
data: $(STAMP)
	$(PY) -m dexgrasp_system.data.generate --sets train,test,egad_like,ycb_like $(ARGS)
	$(PY) -m dexgrasp_system.data.relax --sets train

# Trains every model on the committed dataset into dexgrasp_system/weights; steps and lr per model come
# from dexgrasp_system/train/recipe.yaml (ARGS="--steps N" overrides them all).
train: $(STAMP)
	$(PY) -m dexgrasp_system.train --model all $(ARGS)

# The benchmark suites, full size (several hours on 2 cores); each writes bench_results/<suite>.json,
# .md and its plot. `bench grasps` at the published size (every test/egad_like/ycb_like object, 10 views x
# 20 grasps, 12 methods) is far longer and runs on its own: python -m dexgrasp_system.bench grasps.
bench: $(STAMP)
	$(PY) -m dexgrasp_system.bench trials $(ARGS)
	$(PY) -m dexgrasp_system.bench datagen $(ARGS)
	$(PY) -m dexgrasp_system.bench planner $(ARGS)
	$(PY) -m dexgrasp_system.bench evaluator $(ARGS)
	$(PY) -m dexgrasp_system.bench fidelity $(ARGS)
	$(PY) -m dexgrasp_system.bench station $(ARGS)
	$(PY) -m dexgrasp_system.bench faults $(ARGS)
	$(PY) -m dexgrasp_system.bench soak $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean-venv:
	rm -rf $(VENV)
