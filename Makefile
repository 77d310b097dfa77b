# The two README commands: `make figures` (the main job) and `make test`.
PY := .venv/bin/python

.PHONY: setup figures test unit notebooks lint benchmarks clean

setup:
	@scripts/setup_env.sh

## Run every notebook headless at full, paper size; regenerate figures/ and figures/SUMMARY.md.
figures: setup
	$(PY) -m iiir.report

## Unit and CLI tests and, beside them on the other core, every notebook through nbmake in
## fast mode (its figures go to build/figures-nbmake/, its report to build/nbmake.log).
test: setup
	@mkdir -p build; rm -f build/nbmake.log
	@IIIR_FAST=1 IIIR_FIGURES_DIR=$(CURDIR)/build/figures-nbmake $(PY) -m pytest --nbmake --nbmake-timeout=1200 notebooks \
	    -p no:cacheprovider > build/nbmake.log 2>&1 & nb=$$!; \
	$(PY) -m pytest tests; unit=$$?; \
	wait $$nb; notebooks=$$?; \
	echo "== every notebook through nbmake, fast mode (build/nbmake.log)"; cat build/nbmake.log; \
	test $$unit -eq 0 && test $$notebooks -eq 0

lint: setup
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .

benchmarks: setup
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build .pytest_cache .ruff_cache
