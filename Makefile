# Set-up on a fresh machine: `make run` and `make test` create .venv and install first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install run quickstart test test-fast lint bench docs clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

RUNS ?= 10
JOBS ?= 2
# One output folder per number of runs: a folder holds the runs of one config, and
# rerunning the same `make run` resumes in it.
OUT ?= results/runs-$(RUNS)

# The main job: the paper's five figures at a reduced number of runs (the full 100: RUNS=100).
run: $(STAMP)
	MPLBACKEND=Agg $(BIN)/lstdmu reproduce all --runs $(RUNS) --jobs $(JOBS) --out $(OUT)
	@echo "Report: $(OUT)/report.md (figures $(OUT)/fig*.png, table $(OUT)/results.csv)."
	@echo "Full reproduction (100 runs per point, into results/runs-100): make run RUNS=100"

quickstart: $(STAMP)
	$(BIN)/python examples/gridworld_quickstart.py

lint: $(STAMP)
	$(BIN)/ruff check .

# On every core (pytest-xdist; one worker on a 1-core machine): a file's tests, or a
# documentation page's steps, share a worker (tests/conftest.py), the longest first.
XDIST := -n auto --dist loadgroup --no-loadscope-reorder

test: $(STAMP) lint
	$(BIN)/python -m pytest $(XDIST)

test-fast: $(STAMP)
	$(BIN)/python -m pytest $(XDIST) -m "not slow"

bench: $(STAMP)
	$(BIN)/python -m benchmarks

# The documentation site (README, docs/, the API reference from the docstrings) into site/;
# --strict: a broken link or a docstring mkdocstrings cannot read fails the build.
DOCS_STAMP := $(VENV)/.docs-installed
$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	$(BIN)/mkdocs build --strict --site-dir site
	@echo "Site: site/index.html (API reference: site/api/index.html)."

clean:
	rm -rf $(VENV) site build *.egg-info src/*.egg-info .pytest_cache .ruff_cache .hypothesis
