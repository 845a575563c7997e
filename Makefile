# rigbus: `make test` runs the test suite, `make bench` runs a bench drilling run.
# Both create .venv and install the project into it on first use.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: test bench soak fault security lint benchmarks clean browser

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[plot,desk,web,parquet,monitor,cia402,test]'
	touch $(STAMP)

# Debian's chromium for the dashboard's browser tests (tests/test_telemetry_web.py), installed
# the way CI can (it runs as root); where it cannot be installed those tests skip and say why.
browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) ; } || \
	  echo "chromium not installed (needs root and apt-get): the browser tests will skip"

# A failed test is re-run up to twice (pytest-rerunfailures): the process tests (fault, network,
# benches, browser) run real processes on wall-clock time on a 2-core machine, and one scheduling
# stall is not a rig fault. A test that fails three times fails the run; "N rerun" is reported.
test: $(STAMP) browser
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -m "not soak" -q --reruns 2 --reruns-delay 1

bench: $(STAMP)
	$(PY) -m simrig bench $(ARGS)

soak: $(STAMP)
	$(PY) -m pytest -m soak -q -s

# The full Zenoh fuzz (10,000 payloads; `make test` publishes 2,500): docs/reliability.md.
fault: $(STAMP)
	RIGBUS_ZENOH_FUZZ_EXAMPLES=10000 $(PY) -m pytest -m fault -q -s

security: $(STAMP)
	$(PY) -m pytest -m security -q -s

benchmarks: $(STAMP)
	$(PY) benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
