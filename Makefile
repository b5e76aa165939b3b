# Every habit of the project is a target here; `make help` lists them.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
MPY    := $(VENV)/bin/micropython
STAMP  := $(VENV)/.installed
BOARD  ?=
PORT   ?=
RESUME ?= 0
MPYC   ?= 0
CONFIG ?=

.PHONY: help setup test test-fast test-mpy lint docs format bench demo eval flash install-service clean

help:            ## list the targets
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*##/\t/'

setup: $(STAMP)  ## create .venv with the pinned packages (idempotent)

$(STAMP): requirements.lock
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "needs Python >= 3.11"'
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.lock
	$(PY) -m pip install --disable-pip-version-check -q --no-deps -e .
	touch $(STAMP)

test: setup      ## portable tests on MicroPython, then all tests on CPython
	$(MPY) -X heapsize=64M tests/mpy_run.py
	$(PY) -m pytest -q

test-fast: setup ## the inner loop: MicroPython side, then pytest without the slow scenario runs
	$(MPY) -X heapsize=64M tests/mpy_run.py
	$(PY) -m pytest -q -m "not slow"

test-mpy: setup  ## only the MicroPython side
	$(MPY) -X heapsize=64M tests/mpy_run.py

lint: setup      ## ruff check, format check, settings tables in docs/ match the code
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m tools.settings_doc --check

docs: setup      ## regenerate the settings tables in docs/ from the settings definitions
	$(PY) -m tools.settings_doc

format: setup    ## apply ruff format
	$(PY) -m ruff format .

bench: setup     ## benchmarks; tables printed, JSON in out/bench/
	$(PY) -m tools.bench

demo: setup      ## the whole stack in simulation (realtime, separate processes), metrics table and plot
	$(PY) -m sim demo

eval: setup      ## every shipped scenario in lockstep: out/eval/summary.md
	$(PY) -m sim eval

flash: setup     ## make flash BOARD=chassis|lift_imu PORT=/dev/ttyUSB0 [MPYC=1] [RESUME=1] [CONFIG=f.json]
	$(PY) -m tools.flash --board "$(BOARD)" --port "$(PORT)" $(if $(filter 1,$(RESUME)),--resume) $(if $(filter 1,$(MPYC)),--mpy-cross) $(if $(CONFIG),--config "$(CONFIG)")

SERVICE_CONFIG ?= /etc/holonomic-loc.toml
install-service: setup ## install and start the supervisor as a systemd service (on the Pi, as root)
	test -f $(SERVICE_CONFIG) || cp deploy/supervisor.example.toml $(SERVICE_CONFIG)
	test -f /etc/holonomic-loc.key || $(PY) -m pi.keygen /etc/holonomic-loc.key
	sed -e 's#@ROOT@#$(CURDIR)#g' -e 's#@CONFIG@#$(SERVICE_CONFIG)#g' deploy/holonomic-loc.service > /etc/systemd/system/holonomic-loc.service
	systemctl daemon-reload
	systemctl enable --now holonomic-loc.service

clean:           ## remove .venv and out/
	rm -rf $(VENV) out .pytest_cache .hypothesis
