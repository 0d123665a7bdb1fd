# seaeye_calib — set-up, tests, demo and benchmarks. Every target creates .venv itself on a fresh
# machine: a Python >= 3.12 is located by tools/find_python.sh (mrcal ships wheels only for >= 3.12).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTEST_WORKERS ?= 2

.PHONY: venv test test-slow demo bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml Makefile tools/find_python.sh
	@set -e; py=$$(tools/find_python.sh); echo "using $$py"; \
	  [ -x $(PY) ] || "$$py" -m venv $(VENV); \
	  $(PY) -m pip install -q --upgrade pip; \
	  $(PY) -m pip install -q -e '.[test]'; \
	  $(PY) -m pip install -q --no-deps 'mrcal>=2.4'; \
	  $(PY) -c 'import mrcal, cv2, jax, optimistix, pyais, geographiclib; print("environment ok: mrcal", mrcal.__version__ if hasattr(mrcal, "__version__") else "", "cv2", cv2.__version__, "jax", jax.__version__)'
	@touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -n $(PYTEST_WORKERS) -q

test-slow: $(STAMP)
	$(PY) -m pytest -n $(PYTEST_WORKERS) -q -m slow

DEMO_OUT ?= demo_out

# Until the whole chain (simulate → … → evaluate) exists, the demo exports the products of the
# example thesis camera; `seaeye demo` takes over once it is there.
demo: $(STAMP)
	@if $(VENV)/bin/seaeye --help | grep -qw demo; then \
	  $(VENV)/bin/seaeye demo $(DEMO_OUT); \
	else \
	  $(VENV)/bin/seaeye export examples/thesis_camera.json -o $(DEMO_OUT)/products && \
	  echo "products of examples/thesis_camera.json are in $(DEMO_OUT)/products (open range_rings.png)"; \
	fi

bench: $(STAMP)
	$(PY) -m benchmarks

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
