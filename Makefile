# Two commands do everything on a fresh machine: `make demo` and `make test`.
# Each creates .venv if missing and installs into it, torch first (docs/design.md "torch install":
# a bare torch requirement can pull a multi-GB CUDA build; 2.13.0 is a local CPU build), then
# the project with uv, which keeps that torch and fetches the rest in parallel (about 10 s
# against pip's 60 s on a fresh machine).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: install demo test lint bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q torch==2.13.0 uv==0.13.15
	$(VENV)/bin/uv pip install -q --python $(PY) -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m pedmujoco.demo
	$(PY) -m training.demo
	@mkdir -p demo; if $(PY) -m data.extract --source dut --per-vehicle 0 --context --out demo/dut_all.csv \
	    > demo/dut_extract.log 2>&1; then $(PY) -m fitting.demo_replay --data demo/dut_all.csv; \
	else echo "no DUT data here (demo/dut_extract.log says why): skipping the real-pair replay"; fi

test: $(STAMP)
	$(PY) -m pytest -q -n 2 tests

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m mypy pedmujoco data training fitting

bench: $(STAMP)
	$(PY) bench/env_speed.py

clean:
	rm -rf $(VENV) build *.egg-info
