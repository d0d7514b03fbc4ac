# Two commands on a fresh machine: `make demo` and `make test`.
# Both create or reuse .venv and install what they need.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test venv report bench clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) -m scannav demo

test: $(STAMP)
	bash scripts/install_ros.sh $(VENV)
	OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=2 $(PY) -m pytest -q -x -p no:cacheprovider

report: $(STAMP)
	$(PY) -m scannav report

bench: $(STAMP)
	$(PY) benchmarks/world_throughput.py --quick

clean:
	rm -rf $(VENV) build src/*.egg-info
