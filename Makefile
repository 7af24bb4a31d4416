# Two commands on a fresh machine: `make serve` runs the app, `make test` runs every test.
# Both create or reuse .venv and install what they need (torch pinned to the local CPU build).
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: serve test lint check firmware system-deps build-deps

# setup.py and the gymnasium hook it installs are copied at install time: reinstall on change.
$(STAMP): pyproject.toml setup.py sim/gymnasium_plugin.py
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

serve: $(STAMP) build-deps
	@# The firmware in the loop (the simulation's actuators) and the emulators behind "Connect
	@# emulator"; seconds when up to date.
	$(BIN)/python -m firmware.build exo_rig
	$(BIN)/python -m firmware.build exo_emulator
	@# No ARGS: the demo (simulation only, a throw-away database, no sign-in).
	$(BIN)/exoglove serve $(or $(ARGS),--demo)

lint: $(STAMP)
	$(BIN)/ruff check .

# Chromium, cmake and g++ where missing (apt-get as root; otherwise one line says what to run).
system-deps:
	@bash tests/system_deps.sh

# cmake and g++ alone: the firmware's host build, which the simulation runs in the loop.
build-deps:
	@bash tests/system_deps.sh build

# pytest in PYTEST_WORKERS processes, a test file to each at a time (its module fixtures stay
# in one process): most tests wait on the real-time emulator or on Chromium, so two share
# two cores well. PYTEST_WORKERS=0 runs it in this process.
PYTEST_WORKERS ?= 2

test: $(STAMP) system-deps
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -n $(PYTEST_WORKERS) --dist loadfile $(PYTEST_ARGS)
	$(BIN)/python tests/fp_paths.py

check: test
