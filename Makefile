# The two quick-start commands of the README:
#   make viewer   install the package with the viewer, then open it on the paper's obstacle scenario
#   make test     install everything the suite needs (Python packages and chromium), then run it
# Both create ./.venv on first use and reuse it afterwards.

PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
HOST   ?= 127.0.0.1
PORT   ?= 8080
PYTEST_ARGS ?= -n 2

.PHONY: viewer test install lint docs bench clean

$(VENV)/.viewer-installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[viewer]"
	touch $@

$(VENV)/.test-installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[viewer,sweep,test,docs]"
	touch $(VENV)/.viewer-installed $@

install: $(VENV)/.test-installed

viewer: $(VENV)/.viewer-installed
	$(VENV)/bin/vompc viewer paper_obstacles --host $(HOST) --port $(PORT)

test: $(VENV)/.test-installed
	bash scripts/ensure-chromium.sh
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	$(PY) -m pytest $(PYTEST_ARGS)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet

docs: $(VENV)/.test-installed
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

bench: $(VENV)/.test-installed
	$(PY) -m pip install --quiet -e ".[bench]"
	$(PY) benchmarks/bench_step.py --quick

clean:
	rm -rf $(VENV) site .pytest_cache .ruff_cache
