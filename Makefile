# TremorLab: `make run` starts the demo, `make test` runs every check CI runs.
# Both set everything up first (a virtual environment in .venv with the project and its tools).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
# the 20 slowest tests are listed after the run: where CI's minutes go (README: CI's figures)
PYTEST_ARGS ?= --durations=20
# pytest runs on this many worker processes (pytest-xdist): the suite waits on servers, ptys and
# subprocesses as much as it computes, and CI has 2 cores. PYTEST_WORKERS=0 runs it in one.
# (3 workers took 454-469 s instead of 563 s, but each of three runs on 2026-12-24 had a timing
# test fail under the load; after those three were fixed, three more runs took 362-413 s and the
# third had one fail (a live session that never reached "stimulating" in 20 s), where 2 workers
# had none in five: 2 it is.)
PYTEST_WORKERS ?= 2

.PHONY: run test lint bench setup clean help

help:
	@echo "make run    set up and start TremorLab (the server with a demo clinician, SQLite in sessions/)"
	@echo "make test   set up and run every check CI runs (lint, types, tests, the dashboard's unit and browser tests)"
	@echo "make lint   ruff and mypy --strict only"
	@echo "make bench  run the benchmarks and update docs/benchmarks.md"

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "TremorLab needs Python 3.11 or newer; $(PYTHON) is " + sys.version.split()[0] + ". Run: make PYTHON=python3.11 ...")'
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

setup: $(STAMP)

RUFF_CHECK  = $(BIN)/ruff check backend tests bench
RUFF_FORMAT = $(BIN)/ruff format --check backend tests bench
MYPY        = $(BIN)/mypy

lint: setup
	$(RUFF_CHECK)
	$(RUFF_FORMAT)
	$(MYPY)

# pytest exits 5 when it collects nothing (an optional group with no test here): not a failure.
# The dashboard (frontend/check.sh): build frontend/dist, Vitest, then after the Python tests the
# Playwright end-to-end tests in Chromium; a missing Node.js, npm or Chromium is said in one
# line and that part skipped.
# Lint (mypy: 35 s of CPU cold) and the dashboard's unit tests run beside pytest, at the lowest
# priority (nice 19): pytest's real-time tests (live sessions at the sensor's rate, servers,
# ptys) wait as much as they compute and leave about a third of the 2 cores idle, which those
# two take without delaying a test that wants the CPU. Their output follows pytest's. (Not
# through $(MAKE) lint: a recipe line naming $(MAKE) runs even under make -n.)
test: setup
	@sh frontend/check.sh build || { echo "the dashboard's build failed"; exit 1; }
	@side=$$(mktemp -d); \
	  ( { nice -n 19 $(RUFF_CHECK) && nice -n 19 $(RUFF_FORMAT) && nice -n 19 $(MYPY); } \
	      > $$side/lint.log 2>&1; echo $$? > $$side/lint.rc ) & \
	  ( nice -n 19 sh frontend/check.sh unit > $$side/unit.log 2>&1; echo $$? > $$side/unit.rc ) & \
	  $(BIN)/python -m pytest -n $(PYTEST_WORKERS) --dist worksteal $(PYTEST_ARGS); py=$$?; \
	  wait; \
	  echo "== lint (ruff, mypy), beside pytest"; cat $$side/lint.log; \
	  echo "== the dashboard's unit tests (Vitest), beside pytest"; cat $$side/unit.log; \
	  lint=$$(cat $$side/lint.rc); unit=$$(cat $$side/unit.rc); rm -rf $$side; \
	  [ $$py -eq 0 ] || [ $$py -eq 5 ] || { echo "pytest failed (above)"; exit 1; }; \
	  [ $$lint -eq 0 ] || { echo "lint failed (ruff or mypy, above)"; exit 1; }; \
	  [ $$unit -eq 0 ] || { echo "the dashboard's unit tests failed (above)"; exit 1; }
	@TREMORLAB_BIN=$(CURDIR)/$(BIN)/tremorlab sh frontend/check.sh e2e

run: setup
	@sh frontend/check.sh build
	$(BIN)/tremorlab serve --demo

# Each bench/<name>.py prints JSON, saves bench/results/<name>.json and updates its section of
# docs/benchmarks.md. `make bench BENCH=report` runs one.
BENCH ?= $(patsubst bench/%.py,%,$(filter-out bench/_%,$(wildcard bench/*.py)))
bench: setup
	@sh frontend/check.sh build
	@for b in $(BENCH); do echo "== bench/$$b.py"; $(BIN)/python bench/$$b.py --write-docs || exit 1; done

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis
