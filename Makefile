PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: test test-all lint demo bench clean docs

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	touch $(STAMP)

# two workers (one per core: the suite is compile-bound), each test file in one
# worker so the files' shared compiled runs are computed once; the tests marked
# slow (a few dozen long compiles and second processes) run with `make test-all`
test: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadfile -m "not slow" tests

test-all: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadfile tests

lint: $(STAMP)
	$(VENV)/bin/ruff check mfpt_jax tests benchmarks
	$(VENV)/bin/ruff format --check mfpt_jax tests benchmarks
	$(VENV)/bin/mypy  # the modules [tool.mypy] in pyproject.toml lists

DOCS_STAMP := $(VENV)/.docs-installed

$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install -q -e ".[docs]"
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)  # the API reference from the docstrings, into ./site
	$(VENV)/bin/mkdocs build --strict

demo: $(STAMP)
	$(VENV)/bin/mfpt-jax demo

clean:
	rm -rf $(VENV) build site *.egg-info
