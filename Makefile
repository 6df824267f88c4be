# Two entry points: `make run` and `make test`. Both create .venv if missing.
# `make lint` (ruff, then mypy --strict) uses the same .venv; CI runs it before the tests.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test lint bench fuzz clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,lint,bags]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/slamstop explore --world bookstore --max-time 300 --out runs/make-run

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)   # ruff (rules in pyproject.toml), then mypy --strict over src/slamstop
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/mypy

fuzz: $(STAMP)   # long property-based campaign over every reader (docs/reliability.md); N examples per test
	SLAMSTOP_HYPOTHESIS=fuzz SLAMSTOP_FUZZ_EXAMPLES=$${N:-100000} $(PY) -m pytest -q tests/io/test_fuzz.py \
		-p no:cacheprovider --hypothesis-show-statistics

bench: $(STAMP)   # every benchmark, each rewriting its section of docs/benchmarks.md (~25 min)
	$(PY) benchmarks/bench_graph.py --write docs/benchmarks.md
	$(PY) benchmarks/bench_sim.py --write docs/benchmarks.md
	$(PY) benchmarks/bench_slam.py --write docs/benchmarks.md
	$(PY) benchmarks/bench_explore.py --repeat 3 --write docs/benchmarks.md
	$(PY) benchmarks/bench_bigworld.py --write docs/benchmarks.md

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
