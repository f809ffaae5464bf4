# Two entry points: `make demo` (emulator + daemon on a virtual bus, summary and plots)
# and `make test` (the whole suite). Each creates .venv and installs what it needs.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.stickslip-installed

.PHONY: demo test install lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/stickslip demo --out demo-out

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/pip install --quiet -e '.[dev]'
	$(BIN)/mypy firmware sim_wheel tools
	$(BIN)/ruff check --select F,B,E9 firmware sim_wheel tools tests

clean:
	rm -rf $(VENV) demo-out .pytest_cache
