# `make demo` and `make test` set up a fresh machine first (renderer, .venv, package).
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup demo test bench device-check clean
setup: $(VENV)/.installed
$(VENV)/.installed: pyproject.toml scripts/setup.sh
	VENV=$(VENV) bash scripts/setup.sh
	touch $@

demo: setup
	$(PY) examples/explore.py

test: setup
	$(PY) -m pytest -q

bench: setup
	$(PY) benchmarks/bench_step.py
	$(PY) benchmarks/bench_ops.py
	$(PY) benchmarks/bench_render.py

# No `setup`: on a GPU machine the installed (CUDA) torch stays; .venv's Python if there is one.
device-check:
	PY=$$([ -x $(PY) ] && echo $(PY) || echo python) bash scripts/device_check.sh

clean:
	rm -rf $(VENV) build *.egg-info
