# Two entry points: `make demo` (emulator + daemon on a virtual bus, summary and plots)
# and `make test` (ruff and mypy, then the whole suite but the long cross-process runs; what
# .ci/run runs). `make hil` runs those long runs (tests marked hil, several minutes). Each
# creates .venv and installs what it needs.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.stickslip-installed

.PHONY: demo test hil install lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/stickslip demo --out demo-out

# the lint and type policy of pyproject.toml ([tool.ruff.lint] select, [tool.mypy]), first:
# it takes seconds, the suite minutes
# -n auto: one pytest worker per core (pytest-xdist); every test is independent of the others
test: lint
	$(BIN)/python -m pytest -q -m "not hil" -n auto

# the long cross-process runs (daemon, emulator and logger as processes for 30-60 s, stairs
# climbs over the bus, the fault matrix's process rows, a short soak)
# -rs: a timing claim skipped on a loaded host prints its one line (the claim, the load)
hil: $(STAMP)
	$(BIN)/python -m pytest -q -rs -m hil

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy firmware sim_wheel tools

clean:
	rm -rf $(VENV) demo-out .pytest_cache
