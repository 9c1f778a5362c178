# Two commands for a fresh machine (README): `make demo` and `make test`. Both set up .venv first.
VENV ?= .venv
STAMP := $(VENV)/.shoepose-installed
CORES ?= all
PROFILE ?= demo

.PHONY: setup demo test test-slow bench lint

$(STAMP): pyproject.toml tools/setup.sh
	VENV=$(VENV) bash tools/setup.sh

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/snakemake --cores $(CORES) --config 'overrides=[profile=$(PROFILE)]'

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/python -m pytest

test-slow: $(STAMP)
	$(VENV)/bin/python -m pytest -m slow

bench: $(STAMP)
	$(VENV)/bin/python -c 'import probreg' 2>/dev/null || $(VENV)/bin/python -m pip install --quiet -e '.[bench]' \
		|| echo "bench: probreg did not build (it needs g++ and about 15 minutes); bench_registration leaves its row out"
	$(VENV)/bin/python benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/snakemake --lint --config 'overrides=[profile=ci]'
