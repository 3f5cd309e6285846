# Two commands do everything on a fresh machine: `make demo` and `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PKGS := ctr_description ctr_sim ctr_policy ctr_teleop ctr_hw_bridge ctr_gui

# Keep DDS discovery on loopback (no multicast onto the LAN); override on a real robot network.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export PIP_DISABLE_PIP_VERSION_CHECK := 1

.PHONY: demo test train bench lint clean

$(STAMP): Makefile requirements.txt constraints.txt $(foreach p,$(PKGS),$(p)/setup.py $(p)/package.xml)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -c constraints.txt -r requirements.txt
	$(PY) -m pip install -q -c constraints.txt --no-build-isolation --config-settings editable_mode=compat $(foreach p,$(PKGS),-e ./$(p))
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/ctr-demo

test: $(STAMP)
	$(PY) -m pytest

train: $(STAMP)
	$(VENV)/bin/ctr-train ctr_policy/ctr_policy/configs/ppo.yaml --install

bench: $(STAMP)
	for b in bench/*.py; do $(PY) $$b || exit 1; done

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) build install log .pytest_cache
