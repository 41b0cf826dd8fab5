# elbow workspace. `make run` (the main job) and `make test` do all set-up first.
# Every step is a stamp, so a second `make setup` with nothing changed does nothing.
#
#   make run            the main job: the simulated arm tracks the paper's trapezoids
#   make test           the README's test command: the default tier (deterministic: unit and
#                       in-process node tests, no wall clock in any assertion)
#   make test-unit      the same tier (its name in CI logs)
#   make test-graph     real node processes over DDS: faults, rogues, deployments (behaviour)
#   make test-timing    rates, latencies, detection times against thresholds (a quiet machine)
#   make bench          the 1 kHz benchmark (elbow bench)
#   make study          the paper's Tables 1-3 (BUDGET=300 for a 5-minute run); make table3
#
# ROS_DISTRO=jazzy selects the Jazzy (LTS) stack from requirements-jazzy.txt, in its own
# .venv-jazzy, build-jazzy and install-jazzy; the default is Kilted (requirements.txt).

SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
PYTHON ?= python3.11
ROS_DISTRO ?= kilted
ifeq ($(ROS_DISTRO),kilted)
  SUFFIX :=
  REQUIREMENTS := requirements.txt
else ifeq ($(ROS_DISTRO),jazzy)
  SUFFIX := -jazzy
  REQUIREMENTS := requirements-jazzy.txt
else
  $(error ROS_DISTRO=$(ROS_DISTRO): supported are kilted (default) and jazzy)
endif
export ELBOW_DISTRO_SUFFIX := $(SUFFIX)
VENV := .venv$(SUFFIX)
STAMPS := .stamps$(SUFFIX)
ENV := source env.sh &&
# sources only: no caches (__pycache__, and the dot-directories pytest and hypothesis write)
SRC_FILES := $(shell find src tests -type f -not -path '*/__pycache__/*' -not -path '*/.*' -not -name '*.pyc' 2>/dev/null)
COLCON_TEST := colcon --log-base log$(SUFFIX) test --build-base build$(SUFFIX) \
  --install-base install$(SUFFIX) --executor sequential --event-handlers console_cohesion+ \
  summary+ --return-code-on-test-failure
TEST_RESULT := colcon test-result --test-result-base build$(SUFFIX)

.PHONY: setup run test test-unit test-graph test-timing bench study table3 clean
.DEFAULT_GOAL := setup

setup: $(STAMPS)/build

$(STAMPS)/venv:
	@echo "== setup ($(ROS_DISTRO)): creating $(VENV) with $(PYTHON)"
	@command -v $(PYTHON) >/dev/null || { echo "setup FAILED at step 'venv': $(PYTHON) not found" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV) || { echo "setup FAILED at step 'venv'" >&2; exit 1; }
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/deps: $(STAMPS)/venv $(REQUIREMENTS)
	@echo "== setup ($(ROS_DISTRO)): installing pinned Python dependencies ($(REQUIREMENTS))"
	_ROS_WHEELS_BOOTSTRAP_COMPLETE=1 $(VENV)/bin/python -m pip install --disable-pip-version-check -q -r $(REQUIREMENTS) \
	  || { echo "setup FAILED at step 'deps': pip could not install $(REQUIREMENTS)" >&2; exit 1; }
	@touch $@

$(STAMPS)/cmake-fix: $(STAMPS)/deps tools/fix_ros_wheel_cmake.py
	@echo "== setup ($(ROS_DISTRO)): fixing the ROS wheels' exported CMake paths"
	_ROS_WHEELS_BOOTSTRAP_COMPLETE=1 $(VENV)/bin/python tools/fix_ros_wheel_cmake.py \
	  || { echo "setup FAILED at step 'cmake-fix'" >&2; exit 1; }
	@touch $@

$(STAMPS)/build: $(STAMPS)/cmake-fix $(SRC_FILES)
	@echo "== setup ($(ROS_DISTRO)): colcon build"
	@bash tools/colcon_build.sh || { echo "setup FAILED at step 'colcon build' (see log$(SUFFIX)/latest_build)" >&2; exit 1; }
	@touch $@

run: setup
	$(ENV) elbow job $(ARGS)

test: test-unit

test-unit: setup
	$(ENV) ELBOW_TEST_TIER=default $(COLCON_TEST) $(ARGS) && $(TEST_RESULT)

test-graph: setup
	$(ENV) ELBOW_TEST_TIER=graph $(COLCON_TEST) $(ARGS) && $(TEST_RESULT)

test-timing: setup
	$(ENV) ELBOW_TEST_TIER=timing $(COLCON_TEST) --pytest-args -rP $(ARGS) && $(TEST_RESULT) --verbose

bench: setup
	$(ENV) elbow bench $(ARGS)

# the paper's Tables 1-2 over seeds (BUDGET=300: ~5 min of rounds on a quiet machine), then Table 3
study: setup
	$(ENV) network_study --out runs/study.json $(if $(BUDGET),--budget $(BUDGET)) $(ARGS)
	$(ENV) network_table3 --study runs/study.json

table3: setup
	$(ENV) network_table3 $(if $(wildcard runs/study.json),--study runs/study.json) $(ARGS)

clean:
	rm -rf build$(SUFFIX) install$(SUFFIX) log$(SUFFIX) $(STAMPS)
