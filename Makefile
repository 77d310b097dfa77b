# The two README commands: `make figures` (the main job) and `make test`.
PY := .venv/bin/python

.PHONY: setup figures test unit notebooks lint benchmarks clean

setup:
	@scripts/setup_env.sh

## Run every notebook headless at full, paper size; regenerate figures/ and figures/SUMMARY.md.
figures: setup
	$(PY) -m iiir.report

## Unit and CLI tests and, beside them on the other core, every notebook through nbmake in
## fast mode (run on copies in build/nbmake/, which keep their outputs; their figures go to
## build/figures-nbmake/, the report to build/nbmake.log); then the browser test opens those
## executed notebooks in JupyterLab and runs one end to end.
test: setup
	@mkdir -p build; rm -rf build/nbmake build/nbmake.log; mkdir -p build/nbmake
	@cp notebooks/[0-9]*.ipynb build/nbmake/
	@IIIR_FAST=1 IIIR_FIGURES_DIR=$(CURDIR)/build/figures-nbmake $(PY) -m pytest --nbmake --overwrite \
	    --nbmake-timeout=1200 build/nbmake -p no:cacheprovider > build/nbmake.log 2>&1 & nb=$$!; \
	$(PY) -m pytest tests --ignore=tests/test_browser.py; unit=$$?; \
	wait $$nb; notebooks=$$?; \
	echo "== every notebook through nbmake, fast mode (build/nbmake.log)"; cat build/nbmake.log; \
	echo "== the executed notebooks in JupyterLab (tests/test_browser.py)"; \
	$(PY) -m pytest tests/test_browser.py -p no:cacheprovider; browser=$$?; \
	test $$unit -eq 0 && test $$notebooks -eq 0 && test $$browser -eq 0

lint: setup
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .

benchmarks: setup
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build .pytest_cache .ruff_cache
