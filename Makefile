# comgrasp: the two commands a new user runs are `make demo` and `make test`.
# Both create .venv and install the system packages the wheels need when missing.

SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Shared libraries the wheels link against (open3d: libusb, libGL, libgomp; mujoco: libGL)
APT_PACKAGES := libusb-1.0-0 libgl1 libgomp1 libegl1
# What the tests need beyond that: headless Chromium for the report's browser test
TEST_APT_PACKAGES := chromium fonts-dejavu-core
DEMO_OUT ?= demo-out

.PHONY: ros2 ros-msgs lock test-latest demo test test-system-deps lint typecheck pytest fixtures reports bench clean system-deps

# Every package comes from the committed lock (lock/, written by `make lock`): exact versions,
# hashes checked, installed by uv. pyproject.toml keeps the ranges for library installs.
LOCKS := lock/project.txt lock/bootstrap.txt
LATEST_VENV := .venv-latest

$(STAMP): pyproject.toml $(LOCKS)
	@bash scripts/ensure-system-deps.sh $(APT_PACKAGES)
	PYTHON=$(PYTHON) bash scripts/install-env.sh $(VENV) locked
	@touch $(STAMP)

system-deps:
	@bash scripts/ensure-system-deps.sh $(APT_PACKAGES)

demo: $(STAMP)
	bash scripts/demo.sh $(DEMO_OUT)

test: $(STAMP) test-system-deps lint typecheck pytest

test-system-deps:
	@bash scripts/ensure-system-deps.sh $(TEST_APT_PACKAGES)

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests bench
	$(VENV)/bin/ruff format --check src tests bench

typecheck: $(STAMP)
	$(VENV)/bin/mypy

pytest: $(STAMP)
	$(PY) -m pytest -q

fixtures: $(STAMP)
	bash scripts/fixtures.sh

reports: $(STAMP)
	bash scripts/reports.sh

bench: $(STAMP)
	for b in bench/*.py; do $(PY) $$b --quick || exit 1; done

# Upgrade the lock on purpose (then check it: docs/install.md, "Upgrading the lock").
lock: $(STAMP)
	bash scripts/lock.sh

# The scheduled drift check: the newest versions pyproject.toml allows, in their own venv,
# through the same lint, type-check and suite. Not part of `make test`.
test-latest:
	@bash scripts/ensure-system-deps.sh $(APT_PACKAGES)
	PYTHON=$(PYTHON) bash scripts/install-env.sh $(LATEST_VENV) latest
	@touch $(LATEST_VENV)/.installed
	$(LATEST_VENV)/bin/python scripts/lock_drift.py lock/project.txt
	$(MAKE) --no-print-directory VENV=$(LATEST_VENV) test-system-deps lint typecheck pytest

clean:
	rm -rf $(VENV) $(LATEST_VENV) $(DEMO_OUT) .pytest_cache .mypy_cache .ruff_cache

ros-msgs: $(STAMP)
	$(PY) -m comgrasp.msgs.ros_package ros/comgrasp_msgs

# The ROS 2 wheels and generated interfaces live in their own prefix (they clash with the
# notebook stack in .venv); the live tests build it on first use, this builds it ahead.
ros2: $(STAMP)
	$(PY) -m comgrasp.recorder.ros2_env setup build/ros2
