# The two commands of the README. Each creates or reuses .venv, installs what is missing, then runs.
VENV ?= .venv
OUT ?= results/demo

.PHONY: demo test setup bench
setup:
	@bash tools/bootstrap.sh

demo: setup
	$(VENV)/bin/phenoskel demo --out $(OUT)

test:
	@bash tools/bootstrap.sh --test
	$(VENV)/bin/python -m pytest

bench: setup
	$(VENV)/bin/python benchmarks/bench_render.py
