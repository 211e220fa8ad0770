# Two commands on a fresh machine: `make run` (the main job) and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PKGS := src/stepper_interfaces src/stepper_control src/stepper_sim
SETUP := $(foreach p,$(PKGS),$(p)/setup.py $(p)/setup.cfg)

.PHONY: run paper test test-fast bench clean

# the block modules whose docstring examples make test runs
DOCTESTED := src/stepper_control/stepper_control/frames.py \
  src/stepper_control/stepper_control/reference.py \
  src/stepper_control/stepper_control/learning.py \
  src/stepper_control/stepper_control/kalman.py \
  src/stepper_control/stepper_control/controllers.py \
  src/stepper_sim/stepper_sim/model/plant.py

# after an edit of a block (a new digest): its ahead-of-time module, once
AOT := $(PY) -m stepper_sim.graph.engine --missing

$(STAMP): requirements.txt $(SETUP)
	test -x $(PY) || python3 -m venv $(VENV)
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

test: $(STAMP)
	$(AOT)
	$(VENV)/bin/ruff check src tests scripts
	$(VENV)/bin/ruff format --check -q src tests scripts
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

clean:
	rm -rf $(VENV) build install log
