# Two entry points: `make demo` and `make test`. Both set the machine up first.
VENV := .venv
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
PYTEST_ARGS ?=

.PHONY: demo test lint setup clean

$(STAMP): pyproject.toml deploy/setup.sh
	bash deploy/setup.sh

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/stepstone run --course stepping-stones --mode lockstep --summary runs/demo-summary.json

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports --no-cache  # the layers: pyproject.toml [tool.importlinter]
	$(VENV)/bin/python -m pytest -q --durations=25 $(PYTEST_ARGS)  # the slowest 25: the suite's budget is 15 min

lint: $(STAMP)
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check . && $(VENV)/bin/lint-imports --no-cache

clean:
	rm -rf $(VENV) runs .pytest_cache
