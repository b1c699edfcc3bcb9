# The two commands a newcomer needs: `make demo` (main job on the built-in office)
# and `make test` (the test suite). Each builds its virtual environment from scratch.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo demo-quick test lint venv clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first and pinned: the CPU build lies on disk; an unpinned torch pulls CUDA.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,seg]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/sedar demo --out demo_out

demo-quick: $(STAMP)
	$(VENV)/bin/sedar demo --quick --out demo_out_quick

test: $(STAMP)
	$(VENV)/bin/ruff check sedar_jax segmentation tests bench
	$(PY) -m pytest -q tests

lint: $(STAMP)
	$(VENV)/bin/ruff check sedar_jax segmentation tests bench

clean:
	rm -rf $(VENV) demo_out demo_out_quick .jax_cache
