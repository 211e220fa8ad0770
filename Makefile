# Two commands on a fresh machine: `make run` (the main job) and `make test`.
VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PKGS := src/stepper_interfaces src/stepper_control src/stepper_sim
SETUP := $(foreach p,$(PKGS),$(p)/setup.py $(p)/setup.cfg)

.PHONY: run paper figures loops test test-fast bench docs clean

# the block modules whose docstring examples make test runs
DOCTESTED := src/stepper_control/stepper_control/frames.py \
  src/stepper_control/stepper_control/reference.py \
  src/stepper_control/stepper_control/learning.py \
  src/stepper_control/stepper_control/kalman.py \
  src/stepper_control/stepper_control/controllers.py \
  src/stepper_sim/stepper_sim/model/motor.py \
  src/stepper_sim/stepper_sim/model/mechanics.py \
  src/stepper_sim/stepper_sim/model/thermal.py \
  src/stepper_sim/stepper_sim/model/drive.py \
  src/stepper_sim/stepper_sim/model/sensors.py \
  src/stepper_sim/stepper_sim/model/plant.py

# after an edit of a block (a new digest): its ahead-of-time module, once
AOT := $(PY) -m stepper_sim.graph.engine --missing

$(STAMP): requirements.txt $(SETUP)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install -q --disable-pip-version-check --no-deps $(foreach p,$(PKGS),-e $(p))
	$(PY) -m stepper_sim.graph.engine    # compile the blocks once (numba cache, ahead-of-time module)
	touch $(STAMP)

run: $(STAMP)
	$(AOT)
	$(VENV)/bin/stepper run --config config/adaptive_learning_n15.yaml --duration 36 \
	  --bag bags/adaptive_learning_n15_36s --overwrite --plots out/adaptive_learning_n15_36s

paper: $(STAMP)
	$(AOT)
	$(VENV)/bin/stepper compare --out out/compare

figures: $(STAMP)    # every figure of README and docs/ from the current code, and docs/figures.json
	$(AOT)
	$(PY) scripts/figures.py

loops: $(STAMP)    # every set's linearised loops on both motor files: out/loops/<motor>/<set>/
	for m in config/motor.yaml config/motor_nema17.yaml; do \
	  for s in $(filter-out config/motor%,$(wildcard config/*.yaml)); do \
	    $(VENV)/bin/stepper loops --config $$s --motor $$m \
	      --out out/loops/$$(basename $$m .yaml)/$$(basename $$s .yaml) > /dev/null || exit 1; \
	  done; \
	done
	@echo "loops: out/loops/motor/ and out/loops/motor_nema17/"

test: $(STAMP)
	$(AOT)
	$(VENV)/bin/ruff check src tests scripts examples docs
	$(VENV)/bin/ruff format --check -q src tests scripts examples docs
	$(PY) scripts/check_code.py
	$(PY) -m pytest -q --doctest-modules $(DOCTESTED)
	$(PY) -m pytest -q tests

test-fast: $(STAMP)    # the unit and loop tiers (pytest.ini): a minute, no DDS graph
	$(AOT)
	$(PY) -m pytest -q --doctest-modules $(DOCTESTED)
	$(PY) -m pytest -q -m "unit or loop" tests

bench: $(STAMP)
	$(AOT)
	$(PY) scripts/bench_run.py
	$(VENV)/bin/stepper bench

DOCS_STAMP := $(VENV)/.docs-installed

$(DOCS_STAMP): requirements-docs.txt $(STAMP)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements-docs.txt
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)    # the site, its gallery executed, warnings as errors: docs/_build/html
	$(AOT)
	$(PY) -m sphinx -W --keep-going -q -b html docs docs/_build/html

clean:
	rm -rf $(VENV) build install log docs/_build docs/gallery
