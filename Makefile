# Two commands on a fresh machine: `make run` (the main job) and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PKGS := src/stepper_interfaces src/stepper_control src/stepper_sim
SETUP := $(foreach p,$(PKGS),$(p)/setup.py $(p)/setup.cfg)

.PHONY: run test bench clean

$(STAMP): requirements.txt $(SETUP)
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install -q --disable-pip-version-check --no-deps $(foreach p,$(PKGS),-e $(p))
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/stepper run --config config/pi_baseline.yaml --duration 36 --bag bags/pi_baseline_36s --overwrite
	$(VENV)/bin/stepper analyze bags/pi_baseline_36s

test: $(STAMP)
	$(PY) -m pytest -q tests

bench: $(STAMP)
	$(PY) scripts/bench_run.py

clean:
	rm -rf $(VENV) build install log
