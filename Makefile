# Two commands for a newcomer: `make demo` and `make test`.
# Each builds the environment from scratch the first time (a venv with the
# pinned ROS 2 Jazzy wheel set and this package), then runs.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Isolate our DDS traffic from anything else on the machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp

.PHONY: demo test venv bench lint presets clean

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps -e .
	$(PY) -m swg_actuator.jit_warm
	touch $@

venv: $(STAMP)

demo: $(STAMP)
	$(PY) -m swg_actuator.cli.demo

test: $(STAMP)
	$(PY) -m pytest -q -ra

lint: $(STAMP)
	$(PY) -m flake8 swg_actuator test bench launch setup.py

bench: $(STAMP)
	$(PY) bench/run_all.py

presets: $(STAMP)
	$(PY) -m swg_actuator.cli.presets --write config

clean:
	rm -rf $(VENV) build install log
