# Quick start: `make run` and `make test`; both create .venv with the pinned dependencies if needed.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
DOCS_STAMP := $(VENV)/.installed-docs
# The main job: the PSI-Red design report with a Keck II validation run of one 18 s exposure.
OUT := out
KECK_RUN := $(OUT)/keck2-validation-18s
REPORT := $(OUT)/psi-red-report.html

.PHONY: run test lint docs clean

$(STAMP): requirements.lock pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check pip==26.3
	$(BIN)/python -m pip install --quiet -r requirements.lock
	# PYTHONWARNINGS: setuptools' notice that every editable install prints is not the user's.
	PYTHONWARNINGS=ignore $(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

# Test-only dependencies (Selenium for the report test, pytest-xdist): not part of `make run`.
$(TEST_STAMP): $(STAMP) requirements-test.lock
	$(BIN)/python -m pip install --quiet -r requirements.lock -r requirements-test.lock
	touch $(TEST_STAMP)

# The documentation's tools (Sphinx, numpydoc, MyST): only for `make docs`.
$(DOCS_STAMP): $(STAMP) requirements-docs.lock
	$(BIN)/python -m pip install --quiet -r requirements.lock -r requirements-docs.lock
	touch $(DOCS_STAMP)

# The run is simulated only when out/ holds no complete run of its configuration (--reuse);
# `make run FORCE=1` removes it and simulates afresh. The report is rebuilt every time.
run: $(STAMP)
	mkdir -p $(OUT)
	$(if $(FORCE),rm -rf $(KECK_RUN))
	$(BIN)/psisim run --system keck2 --duration 18 --out $(KECK_RUN) --reuse || { status=$$?; \
	    [ $$status -ne 2 ] || echo "make: make run FORCE=1 removes $(KECK_RUN) and simulates afresh" >&2; \
	    exit $$status; }
	$(BIN)/psidesign report --system psi-red --run $(KECK_RUN) --out $(REPORT)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# Two worker processes, a test file each at a time (its module fixtures made once): 12.7 min
# against 19.1 min in one process on a 2-core AMD EPYC. The 25 slowest tests are listed at the
# end, so a log shows what the suite's time is spent on.
test: lint $(TEST_STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadfile --durations=25

# The user guide, the models, the findings and the API reference; any warning is an error.
docs: $(DOCS_STAMP)
	$(BIN)/sphinx-build -W --keep-going -q -b html docs docs/_build/html
	@echo "docs/_build/html/index.html"

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache .hypothesis docs/_build docs/api
