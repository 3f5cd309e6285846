# Two commands do everything on a fresh machine: `make demo` and `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PKGS := ctr_description ctr_sim ctr_policy ctr_teleop ctr_hw_bridge ctr_gui

# Keep DDS on loopback: the Fast DDS profile binds every socket to 127.0.0.1 (no multicast, no other
# interface), and nodes refuse to start without it (CTR_REQUIRE_LOOPBACK). On a robot network run
# with CTR_REQUIRE_LOOPBACK=0 ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET FASTRTPS_DEFAULT_PROFILES_FILE= FASTDDS_DEFAULT_PROFILES_FILE=
LOOPBACK_PROFILE := $(abspath ctr_description/ctr_description/dds/fastdds_localhost.xml)
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= SYSTEM_DEFAULT
export FASTRTPS_DEFAULT_PROFILES_FILE ?= $(LOOPBACK_PROFILE)
export FASTDDS_DEFAULT_PROFILES_FILE ?= $(LOOPBACK_PROFILE)
export CTR_REQUIRE_LOOPBACK ?= 1
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export PIP_DISABLE_PIP_VERSION_CHECK := 1

.PHONY: demo demo-hardware test train bench lint clean

$(STAMP): Makefile requirements.txt constraints.txt $(foreach p,$(PKGS),$(p)/setup.py $(p)/package.xml)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -c constraints.txt -r requirements.txt
	$(PY) -m pip install -q -c constraints.txt --no-build-isolation --config-settings editable_mode=compat $(foreach p,$(PKGS),-e ./$(p))
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/ctr-demo

# The rig chain on emulators: GRBL boards + Aurora tracker + a ±20 % plant under bridge, tracker and policy.
demo-hardware: $(STAMP)
	$(VENV)/bin/ctr-sim-hardware

# Two passes: most tests on TEST_WORKERS pytest-xdist workers (each in a DDS domain of its own, a
# module's tests on one worker), then the few whose bars are closed-loop tracking or timing at 100 Hz
# over DDS (marked `serial`) alone, so a test beside them cannot halve their rate. Both passes run;
# the exit status is non-zero if either failed.
TEST_WORKERS ?= 2
test: $(STAMP)
	@rc=0; \
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadscope -m "not serial" || rc=$$?; \
	$(PY) -m pytest -m serial || rc=$$?; \
	exit $$rc

# The rig's constant-curvature policy in two stages: ppo.yaml (rig_3tube_ppo, where every rig policy
# starts), then ppo_precise.yaml from it (rig_3tube_ppo_precise, the shipped default).
train: $(STAMP)
	$(VENV)/bin/ctr-train ctr_policy/ctr_policy/configs/ppo.yaml --install
	$(VENV)/bin/ctr-train ctr_policy/ctr_policy/configs/ppo_precise.yaml --install

bench: $(STAMP)
	for b in bench/*.py; do $(PY) $$b || exit 1; done

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) build install log .pytest_cache
