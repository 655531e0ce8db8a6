# ev3drive: two commands on a fresh machine, `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# One venv, two levels: the demo needs the package alone; the tests add the test extras
# (pytest, hypothesis, ruff, playwright, the Jupyter kernel for the notebooks). Each stamp
# records what was installed, so `make demo` on a fresh clone never pulls the test tools and a
# later `make test` adds them to the same venv.
VENV_STAMP := $(VENV)/.created
DEMO_STAMP := $(VENV)/.installed-demo
DOCS_STAMP := $(VENV)/.installed-docs
TEST_STAMP := $(VENV)/.installed-test
OUT ?= out
# The compiled simulator's machine code and the report's formula images are cached in the venv
# (.venv/var/cache/ev3drive, the package's default): no variable is set here, so a command from
# an activated shell finds what `make demo` compiled. NUMBA_CACHE_DIR / EV3DRIVE_CACHE_DIR, if
# the caller sets them, still move the caches.
export MPLBACKEND := Agg

.PHONY: demo test test-busy bench lint docs docs-figures clean venv

$(VENV_STAMP):
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	touch $@

$(DEMO_STAMP): pyproject.toml | $(VENV_STAMP)
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(TEST_STAMP): pyproject.toml | $(VENV_STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

$(DOCS_STAMP): pyproject.toml | $(VENV_STAMP)
	$(BIN)/python -m pip install --quiet -e ".[docs]"
	touch $@

venv: $(TEST_STAMP)

# Python compiles every module it imports; where the environment says not to keep the result
# (PYTHONDONTWRITEBYTECODE, as on this project's machines) each command compiles the package's
# modules again: the "compiling" row of benchmarks/bench_cli.py measures what that costs a
# start. compileall writes the missing or stale ones (pip does not for an editable install).
BYTECODE = $(BIN)/python -m compileall -q src

demo: $(DEMO_STAMP)
	$(BYTECODE)
	$(BIN)/ev3drive workshop --out $(OUT)

# The suite on every core (pytest-xdist); --dist loadfile keeps a file's tests on one worker,
# so a module's fixture is computed once (the workshop run the files share is computed once
# across the workers: tests/conftest.py); --no-loadscope-reorder keeps the order of the files
# tests/conftest.py sets (the costliest first), which xdist would replace by the number of tests
# per file. `pytest --cpu-report FILE` writes each file's CPU seconds.
test: $(TEST_STAMP)
	$(BYTECODE)
	$(BIN)/ruff check src tests benchmarks notebooks tools docs
	$(BIN)/python -m pytest -n auto --dist loadfile --no-loadscope-reorder

# The suite with two busy processes beside it, as on a loaded CI machine: a test that passes only
# on an idle machine fails here. Run it before stopping; the busy loops end with the target.
test-busy: $(TEST_STAMP)
	@$(BIN)/python tools/busy.py -- $(MAKE) --no-print-directory test

bench: $(TEST_STAMP)
	$(BIN)/python benchmarks/run.py

# The documentation site, offline, into site/: any warning (a broken link, a missing page, a
# docstring mkdocstrings cannot read) fails the build. The CLI reference and the API pages are
# generated from the code (docs/hooks/generate.py).
docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict

# Redraw the user guide's figures (docs/figures/) with the commands the guide shows.
docs-figures: $(DEMO_STAMP)
	$(BIN)/python docs/make_figures.py

lint: $(TEST_STAMP)
	$(BIN)/ruff check src tests benchmarks notebooks tools docs

clean:
	rm -rf $(VENV) $(OUT) .numba_cache .ev3drive_cache build src/*.egg-info .pytest_cache site
