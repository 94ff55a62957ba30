# Two entry points for a new user: `make demo` and `make test`.
# Each creates the virtualenv in .venv when it is missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m harness batch --mission missions/paper_7_1.mission.toml \
	    --world missions/paper_7_1.world.toml --trials 1 --seed 1

# two worker processes (pytest-xdist), a test module per worker at a time: most tests wait on
# sockets and simulated time, so two run side by side on two cores
test: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadscope

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) benchmarks/run.py

clean:
	rm -rf $(VENV)
