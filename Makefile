PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: test lint demo bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest tests

lint: $(STAMP)
	$(VENV)/bin/ruff check mfpt_jax tests benchmarks
	$(VENV)/bin/ruff format --check mfpt_jax tests benchmarks
	$(VENV)/bin/mypy  # the modules [tool.mypy] in pyproject.toml lists

demo: $(STAMP)
	$(VENV)/bin/mfpt-jax demo

clean:
	rm -rf $(VENV) build *.egg-info
