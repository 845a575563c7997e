# rigbus: `make test` runs the test suite, `make bench` runs a bench drilling run.
# Both create .venv and install the project into it on first use.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: test bench soak fault security lint benchmarks clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[plot,desk,web,parquet,monitor,test]'
	touch $(STAMP)

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -m "not soak" -q

bench: $(STAMP)
	$(PY) -m simrig bench $(ARGS)

soak: $(STAMP)
	$(PY) -m pytest -m soak -q -s

fault: $(STAMP)
	$(PY) -m pytest -m fault -q -s

security: $(STAMP)
	$(PY) -m pytest -m security -q -s

benchmarks: $(STAMP)
	$(PY) benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
