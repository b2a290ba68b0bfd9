# quadgen: PX4 SITL + SIH benchmark (quadgen px4 via bench/px4_sih.py, docs/px4_sih.md).
#
#   make px4-sih PX4_DIR=<px4-tree OUT>   builds px4_app into SITL (OUT/px4/build/sitl_qg), flies the
#                                         mission in SIH with manual gains and the agent at 5 and 50 ms
#                                         motor lag, and stock PX4 for reference; writes
#                                         bench/results/px4_sih.json
#   PX4_SIH_ARGS="--gains none --stock"   other options of bench/px4_sih.py (e.g. --lock FILE, --repeat N)
#   make px4-sih-test PX4_DIR=<OUT>       the tests that need the tree (tests/test_px4_sih.py)
#   make firmware-px4 PX4_DIR=<OUT> BOARD="px4_fmu-v3_default px4_fmu-v6c_default"
#                                         complete NuttX images with the module and the stock image of each
#                                         board, the .params, the size/CPU record
#                                         bench/results/firmware_boards.json (docs/firmware_px4.md)
#   make px4-faults PX4_DIR=<OUT>         the fault matrix in SITL + SIH: bench/results/px4_faults.json

QG_PX4_SAVED_DEFAULT_GOAL := $(.DEFAULT_GOAL)

PY ?= .venv/bin/python
PX4_DIR ?=
PX4_SIH_ARGS ?= --stock
BOARD ?= px4_fmu-v3_default px4_fmu-v6c_default
FIRMWARE_PACKAGES ?= genromfs

.PHONY: px4-sih px4-sih-test firmware-px4 firmware-deps px4-faults

# genromfs (NuttX's ROMFS image): apt-get update once, then install, as root; quiet when present.
firmware-deps: toolchain
	@command -v genromfs >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then sudo=""; else sudo="sudo"; fi; \
	  echo "firmware-deps: installing $(FIRMWARE_PACKAGES)"; \
	  $$sudo apt-get update -qq && $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(FIRMWARE_PACKAGES) >/dev/null; }

firmware-px4: $(STAMP) firmware-deps firmware-check
	@test -n "$(PX4_DIR)" || { echo "make firmware-px4: set PX4_DIR to a px4-tree OUT folder (with NuttX)" >&2; exit 2; }
	$(PY) -m quadgen px4 firmware --px4 "$(PX4_DIR)" --board $(BOARD) --record bench/results/firmware_boards.json

px4-faults: $(STAMP)
	@test -n "$(PX4_DIR)" || { echo "make px4-faults: set PX4_DIR to a px4-tree OUT folder" >&2; exit 2; }
	$(PY) -m quadgen px4 --px4 "$(PX4_DIR)" --matrix quadgen/data/px4_faults.toml --out bench/results/px4_faults.json
px4-sih: $(STAMP)
	@test -n "$(PX4_DIR)" || { echo "make px4-sih: set PX4_DIR to a px4-tree OUT folder (PX4 v1.14 with a SITL build)" >&2; exit 2; }
	$(PY) bench/px4_sih.py --px4 "$(PX4_DIR)" $(PX4_SIH_ARGS)

px4-sih-test: $(STAMP)
	@test -n "$(PX4_DIR)" || { echo "make px4-sih-test: set PX4_DIR to a px4-tree OUT folder" >&2; exit 2; }
	PX4_DIR="$(PX4_DIR)" $(PY) -m pytest tests/test_px4_sih.py -rs

# Do not let this file choose the default goal of the including Makefile.
.DEFAULT_GOAL := $(QG_PX4_SAVED_DEFAULT_GOAL)
