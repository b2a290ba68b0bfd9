# quadgen: `make run` and `make test` do all set-up on a fresh clone.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: run test venv codegen lint bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)

# The CPU wheel of torch is pinned first so nothing pulls a multi-GB CUDA build. pip prints its own
# progress: on a fresh clone the two installs take minutes (torch, Ray, ...).
$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[test]'
	touch $@

venv: $(STAMP)

# generated/ from the symbolic model and the shipped actor weights (quadgen/data/default_agent.pt.actor.json):
# no torch, no checkpoint unpickled. Ship another agent with `quadgen export CHECKPOINT --ship`.
codegen: $(STAMP)
	$(PY) -m quadgen.codegen

# `make run`: one line per stage saying what it does, then the seconds it took, or why it was skipped (a
# second `make run` skips what is done). $(call qg_stage,N/4 NAME,WHAT,COMMAND,DONE-TEST,WHY-DONE)
define qg_stage
if $(4); then echo "make run: $(1): skipped, $(5)"; else \
  echo "make run: $(1): $(2)"; t0=$$(date +%s); $(3) || exit $$?; \
  echo "make run: $(1): done in $$(( $$(date +%s) - t0 )) s"; fi
endef
QG_SUBMAKE := $(MAKE) --no-print-directory

run:
	@$(call qg_stage,1/4 venv,creating $(VENV) ($(PYTHON) -m venv),$(QG_SUBMAKE) $(PY),[ -x $(PY) ],$(VENV) exists)
	@$(call qg_stage,2/4 install,pip installs torch (CPU) then quadgen[test] into $(VENV) (minutes on a fresh clone),\
	  $(QG_SUBMAKE) $(STAMP),$(QG_SUBMAKE) -q $(STAMP),$(STAMP) is newer than pyproject.toml)
	@$(call qg_stage,3/4 codegen,generated/ is stale: regenerating it (quadgen codegen),$(PY) -m quadgen.codegen,\
	  $(PY) -m quadgen.codegen --check >/dev/null,generated/ is current)
	@$(call qg_stage,4/4 default job,quadgen run: selfcheck then simulate then evaluate,$(PY) -m quadgen.cli run,false,)
	@echo "make run: results in out/simulate (one flight: figures, time series) and out/evaluate (the paper's" \
	  "table, figures 6-7); next: the tour in README.md (. $(VENV)/bin/activate)"

lint: $(STAMP)
	$(VENV)/bin/ruff check quadgen tests bench

test: $(STAMP) toolchain
	$(VENV)/bin/ruff check quadgen tests bench
	$(PY) -m quadgen.codegen --check
	$(MAKE) --no-print-directory firmware-check
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) bench/sim_throughput.py
	$(PY) bench/flight_time.py
	$(PY) bench/scenarios.py
	$(PY) bench/train_speed.py
	$(PY) bench/adaptation_headroom.py
	$(PY) bench/adaptation_headroom.py --policy schedule

clean:
	rm -rf build .pytest_cache .ruff_cache

-include mk/*.mk
