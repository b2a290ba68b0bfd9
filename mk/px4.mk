# quadgen: PX4 SITL + SIH benchmark (quadgen px4 via bench/px4_sih.py, docs/px4_sih.md).
#
#   make px4-sih PX4_DIR=<px4-tree OUT>   builds px4_app into SITL (OUT/px4/build/sitl_qg), flies the
#                                         mission in SIH with manual gains and the agent at 5 and 50 ms
#                                         motor lag, and stock PX4 for reference; writes
#                                         bench/results/px4_sih.json
#   PX4_SIH_ARGS="--gains none --stock"   other options of bench/px4_sih.py (e.g. --lock FILE, --repeat N)
#   make px4-sih-test PX4_DIR=<OUT>       the tests that need the tree (tests/test_px4_sih.py)

QG_PX4_SAVED_DEFAULT_GOAL := $(.DEFAULT_GOAL)

PY ?= .venv/bin/python
PX4_DIR ?=
PX4_SIH_ARGS ?= --stock

.PHONY: px4-sih px4-sih-test
px4-sih: $(STAMP)
	@test -n "$(PX4_DIR)" || { echo "make px4-sih: set PX4_DIR to a px4-tree OUT folder (PX4 v1.14 with a SITL build)" >&2; exit 2; }
	$(PY) bench/px4_sih.py --px4 "$(PX4_DIR)" $(PX4_SIH_ARGS)

px4-sih-test: $(STAMP)
	@test -n "$(PX4_DIR)" || { echo "make px4-sih-test: set PX4_DIR to a px4-tree OUT folder" >&2; exit 2; }
	PX4_DIR="$(PX4_DIR)" $(PY) -m pytest tests/test_px4_sih.py -rs

# Do not let this file choose the default goal of the including Makefile.
.DEFAULT_GOAL := $(QG_PX4_SAVED_DEFAULT_GOAL)
