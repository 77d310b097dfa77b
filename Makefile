# The two README commands: `make figures` (the main job) and `make test`.
PY := .venv/bin/python

.PHONY: setup figures test unit notebooks lint benchmarks clean

setup:
	@scripts/setup_env.sh

## Run every notebook headless at full, paper size; regenerate figures/ and figures/SUMMARY.md.
figures: setup
	$(PY) -m iiir.report

## Unit and CLI tests, then every notebook through nbmake in fast mode.
test: setup
	$(PY) -m pytest tests
	IIIR_FAST=1 $(PY) -m pytest --nbmake notebooks

lint: setup
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .

benchmarks: setup
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build .pytest_cache .ruff_cache
