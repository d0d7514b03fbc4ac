# Two commands on a fresh machine: `make demo` and `make test`.
# Both create or reuse .venv and install what they need.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The demo needs only the runtime dependencies (no pytest, SB3, hypothesis): a faster first install.
STAMP_RT := $(VENV)/.installed-runtime

.PHONY: demo test venv report bench clean

$(STAMP_RT): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -e .
	@touch $(STAMP_RT)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -e '.[dev]'
	@touch $(STAMP) $(STAMP_RT)

venv: $(STAMP)

demo: $(STAMP_RT)
	$(PY) -m scannav demo

test: $(STAMP)
	bash scripts/install_ros.sh $(VENV)
	OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=2 $(PY) -m pytest -q -x -p no:cacheprovider --durations=15

report: $(STAMP_RT)
	$(PY) -m scannav report --allow-missing

bench: $(STAMP)
	$(PY) benchmarks/world_throughput.py --quick

clean:
	rm -rf $(VENV) build src/*.egg-info
