# elbow workspace. `make run` (the main job) and `make test` do all set-up first.
# Every step is a stamp, so a second `make setup` with nothing changed does nothing.

SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
PYTHON ?= python3.11
VENV := .venv
STAMPS := .stamps
ENV := source env.sh &&
SRC_FILES := $(shell find src -type f -not -path '*/__pycache__/*' -not -name '*.pyc' 2>/dev/null)

.PHONY: setup run test bench study clean
.DEFAULT_GOAL := setup

setup: $(STAMPS)/build

$(STAMPS)/venv:
	@echo "== setup: creating $(VENV) with $(PYTHON)"
	@command -v $(PYTHON) >/dev/null || { echo "setup FAILED at step 'venv': $(PYTHON) not found" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV) || { echo "setup FAILED at step 'venv'" >&2; exit 1; }
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/deps: $(STAMPS)/venv requirements.txt
	@echo "== setup: installing pinned Python dependencies (requirements.txt)"
	_ROS_WHEELS_BOOTSTRAP_COMPLETE=1 $(VENV)/bin/python -m pip install --disable-pip-version-check -q -r requirements.txt \
	  || { echo "setup FAILED at step 'deps': pip could not install requirements.txt" >&2; exit 1; }
	@touch $@

$(STAMPS)/cmake-fix: $(STAMPS)/deps tools/fix_ros_wheel_cmake.py
	@echo "== setup: fixing the ROS wheels' exported CMake paths"
	_ROS_WHEELS_BOOTSTRAP_COMPLETE=1 $(VENV)/bin/python tools/fix_ros_wheel_cmake.py \
	  || { echo "setup FAILED at step 'cmake-fix'" >&2; exit 1; }
	@touch $@

$(STAMPS)/build: $(STAMPS)/cmake-fix $(SRC_FILES)
	@echo "== setup: colcon build"
	@bash tools/colcon_build.sh || { echo "setup FAILED at step 'colcon build' (see log/latest_build)" >&2; exit 1; }
	@touch $@

run: setup
	$(ENV) elbow job $(ARGS)

test: setup
	$(ENV) python -m pytest tests $(ARGS)

bench: setup
	$(ENV) python -m elbow_control.benchmarks $(ARGS)

clean:
	rm -rf build install log $(STAMPS)
