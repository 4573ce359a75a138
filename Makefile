# Two entry points: `make demo` (the main job) and `make test` (the suite). Both create .venv.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: venv demo test lint mutate bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# compileall: this machine sets PYTHONDONTWRITEBYTECODE=1, so without it every process start
# (three per scenario run) compiles the project's sources again (~0.1 s each).
venv: $(BIN)/python
	$(BIN)/pip install -q -e '.[test]'
	$(BIN)/python -m compileall -q sim_vehicle onboard groundstation qball_common

demo: venv
	$(BIN)/gcs scenario run square

# The CPU-bound tests on every core (pytest-xdist), then the wall-clock (realtime) ones two at a
# time, then the realtime ones that load the machine (marked alone) one at a time:
# tools/run_tests.py. Plain `pytest -q tests` runs the same tests in one session.
test: venv
	$(BIN)/python tools/run_tests.py

# mypy checks what [tool.mypy] files lists in pyproject.toml (the packages, bench, tests).
lint: venv
	$(BIN)/ruff check .
	$(BIN)/mypy

# Mutation testing of the signing, link, failsafe, fence and metrics code (tools/mutate.py):
# exits 1 if a mutant survives that tools/mutants_equivalent.toml does not explain.
mutate: venv
	$(BIN)/python tools/mutate.py

bench: venv
	$(BIN)/python bench/sim_speed.py
	$(BIN)/python bench/mpc_solve.py

clean:
	rm -rf $(VENV) build *.egg-info
