# One-command entry points. `make setup` is idempotent: it re-installs only
# when pyproject.toml changed since the last install.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.hint-installed
export MUJOCO_GL ?= egl
export HF_HUB_OFFLINE ?= 1
DEMO_OUT ?= outputs/demo

.PHONY: setup test lint demo router-demo bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@if [ ! -x "$(PY)" ]; then \
	  PYTHON="$$(scripts/find-python.sh)" || exit 1; \
	  echo "creating $(VENV) with $$PYTHON"; \
	  $$PYTHON -m venv $(VENV); \
	fi
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

lint: setup
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

test: setup lint
	$(VENV)/bin/pytest -q -m "not slow" -n auto --durations=15  # a worker per core; the slowest tests: keep CI well under 20 min

# the whole HINT loop with the reference checkpoints (5 mixed-sorting episodes)
demo: setup
	$(VENV)/bin/hint demo --out $(DEMO_OUT)

# the pattern layer alone on a synthetic dataset (annotate, train a router, evaluate)
router-demo: setup
	$(VENV)/bin/hint router demo --out outputs/router_demo

bench: setup
	$(PY) benchmarks/router_inference.py

clean:
	rm -rf $(VENV) outputs .pytest_cache .ruff_cache
