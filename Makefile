# The README's two commands: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo demo-physics test test-slow lint bench clean attack

# pip prints a line per package: a cold install takes about 4 minutes on 2 busy cores.
$(STAMP): pyproject.toml setup.py $(wildcard taskctl/control/*.c taskctl/control/solvers/*.c)
	@echo "== creating $(VENV) (python: $(PYTHON))"
	$(PYTHON) -m venv $(VENV)
	@echo "== upgrading pip"
	$(BIN)/pip install --progress-bar off --upgrade pip
	@echo "== installing taskctl with its dev, physics and ros2 extras (compiles the C extensions)"
	$(BIN)/pip install --progress-bar off -e ".[dev,physics,ros2]"
	touch $(STAMP)
	@echo "== $(VENV) ready"

demo: $(STAMP)
	$(BIN)/python -m taskctl.cli.demo

# The same demo on the MuJoCo physics robot (taskctl robot --sim mujoco).
demo-physics: $(STAMP)
	$(BIN)/python -m taskctl.cli.demo --sim mujoco

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# The default run leaves out the tests marked slow (soak, 200-goal convergence, ...).
test: lint
	$(BIN)/pytest -m "not slow"

# The slow tests alone, with a generous per-test timeout (CI's second step).
test-slow: $(STAMP)
	$(BIN)/pytest -m slow --timeout=1800

bench: $(STAMP)
	$(BIN)/pip install --quiet -e ".[dev,bench]"
	$(BIN)/python -m benchmarks.run

# Faults and attacks against real robot/serve/router processes, measured (docs/security.md).
attack: $(STAMP)
	$(BIN)/python -m benchmarks.attack

clean:
	rm -rf $(VENV) build *.egg-info
