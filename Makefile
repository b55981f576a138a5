# Two set-up commands on a fresh machine with Python 3.11, make and git:
#   make demo   creates .venv, installs, runs a simulated inspection and writes its report
#   make test   the same environment, the whole test suite
#   make docs   the documentation site (docs/, MkDocs) into site/, --strict
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
EXTRAS := dev,vlm,ros2,mcap,spot,archive,docs,study
# make test runs on both cores of a CI machine; files stay whole on one worker (module fixtures)
# and go out slowest first, in tests/conftest.py's order (xdist's own reorder counts tests)
TEST_JOBS ?= 2
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

.PHONY: demo test lint docs venv clean bench

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "culvert-vision needs Python >= 3.11, found " + sys.version.split()[0]'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS)]"
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/culvert-vision demo --out runs

test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_JOBS) --dist loadfile --no-loadscope-reorder

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks ros
	$(BIN)/ruff format --check src tests benchmarks ros
	$(BIN)/mypy

# --strict: a broken link, a missing page or a docstring mkdocstrings cannot read fails the build
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

bench: $(STAMP)
	for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis site
