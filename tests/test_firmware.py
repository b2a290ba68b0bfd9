"""Target-ISA checks: the actor cross-compiled for the Cortex-M4F and run under QEMU (mps2-an386).

Needs the ARM toolchain and QEMU (`make toolchain`); without them every test here fails (never skips).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadgen.codegen import actor_quant as aq
from quadgen.deploy import actor_export as ax
from quadgen.deploy import firmware_cli
from quadgen.deploy.firmware import emulator
from quadgen.deploy.firmware import toolchain as tools

MAX_INSTRUCTIONS = 50_000
MAX_STACK = 2048


@pytest.fixture(scope="module")
def toolchain() -> None:
    missing = tools.missing_tools()
    if missing:
        pytest.fail(f"ARM toolchain/QEMU missing ({', '.join(missing)}): run `make toolchain`")


@pytest.fixture(scope="module")
def firmware(toolchain, tmp_path_factory):
    """`python -m quadgen.deploy.firmware_cli` end to end, once: (report dict, build dir)."""
    build = tmp_path_factory.mktemp("firmware")
    rc = firmware_cli.firmware_check_main(["--build-dir", str(build), "--report", str(build / "report.json"),
                                           "--checks", "actor"])
    report = json.loads((build / "report.json").read_text())
    return rc, report, build


def test_report_keys_and_pass(firmware):
    rc, report, _ = firmware
    for key in ("pass", "max_dev", "flash_bytes", "ram_bytes", "max_stack_bytes", "instr_controller_step",
                "instr_actor"):
        assert key in report, key
    a = report["checks"]["actor"]
    print(f"\nactor on Cortex-M4F (QEMU): {report['instr_actor']} instructions/inference, "
          f"flash {a['flash_bytes']} B, RAM {a['ram_bytes']} B, stack {a['max_stack_bytes']} B "
          f"({a['max_stack_function']}), max dev vs host {a['max_dev']:.3g}, "
          f"vs the compressed reference {a['max_dev_float64']:.3g} ({a['max_dev_over_bound64']:.2f} of its bound)")
    assert rc == 0 and report["pass"] is True, report["checks"]
    assert report["instr_controller_step"] is None  # only the actor check runs here (test_autopilot counts it)


def test_qemu_matches_host_and_float64(firmware):
    """The target computes the host's very bits (exact integer layers, fused multiply-adds on both),
    and stays within the derived bound of the compressed reference (quadgen.codegen.actor_bound)."""
    _, report, _ = firmware
    a = report["checks"]["actor"]
    assert a["status_match"], "fallback status words differ between target and host"
    assert a["max_dev"] == 0.0
    assert a["max_dev_over_bound64"] <= 1.0


def test_no_double_precision_in_target_object(firmware):
    _, report, build = firmware
    assert report["checks"]["actor"]["double_symbols"] == []
    assert tools.double_symbols([build / "actor" / "obj" / "quadgen_actor.o"]) == []


def test_actor_object_is_self_contained(firmware):
    """No undefined symbols (no libm or libc call): the frame in the .su file is the whole stack."""
    _, _, build = firmware
    undefined = tools.run_tool([tools.NM, "-u", str(build / "actor" / "obj" / "quadgen_actor.o")]).split()
    assert undefined == []


def test_double_scan_detects_soft_double(toolchain, tmp_path):
    """Negative control: a double expression pulls in __aeabi_d* helpers and the scan sees them."""
    src = tmp_path / "dbl.c"
    src.write_text("double qg_twice(double x, float y);\ndouble qg_twice(double x, float y) { return x * y; }\n")
    obj = tmp_path / "dbl.o"
    tools.run_tool([tools.CC, *tools.TARGET_CFLAGS[:4], "-O2", "-c", str(src), "-o", str(obj)])
    found = tools.double_symbols([obj])
    assert "__aeabi_dmul" in found and "__aeabi_f2d" in found


def test_instructions_stack_and_size(firmware):
    _, report, _ = firmware
    a = report["checks"]["actor"]
    assert 0 < report["instr_actor"] <= MAX_INSTRUCTIONS
    assert 0 < a["max_stack_bytes"] <= MAX_STACK
    data_bytes = aq.compress(ax.random_actor_arrays(0)).data_bytes()  # int8 weights, float scales and biases
    assert data_bytes <= a["flash_bytes"] <= data_bytes + 6 * 1024  # the code: under 6 KB
    assert a["ram_bytes"] == 0  # everything const (flash) or on the stack


def test_assembly_kernel_equals_portable_c(firmware, tmp_path):
    """The M4F DSP path (sxtb16/smlad) gives exactly the integers, and so the bits, of the portable C."""
    _, report, build = firmware
    src = build / "actor" / "src"
    inputs = ax.random_observations(64, seed=11)
    outs, elves = [], {}
    # -Os is PX4's optimisation: another register allocation of the same assembly.
    for name, flags in (("asm", ()), ("portable", ("-DQUADGEN_ACTOR_PORTABLE_C",)), ("asm_os", ("-Os",))):
        fw = tools.cross_compile([src / "quadgen_actor.c", src / "harness_actor.c"],
                                tmp_path / name, [src], name=name, extra_cflags=flags)
        elves[name] = fw.elf
        outs.append(emulator.run_vectors(fw.elf, inputs, ax.N_ACT, tmp_path / f"run_{name}"))
    for other in outs[1:]:
        assert np.array_equal(outs[0][0].view(np.uint32), other[0].view(np.uint32))
        assert np.array_equal(outs[0][1], other[1])
    # The portable path is the host's: on an M4F (a compiler without GNU asm) it costs more than the
    # assembly, since each weight is then loaded (and, in int4, unpacked) and multiplied on its own.
    n = {name: emulator.instructions_per_call(elves[name], inputs[:2], ax.N_ACT, tmp_path / f"count_{name}", reps=2)
         for name in ("portable", "asm_os")}
    print(f"\nactor on Cortex-M4F: portable C {n['portable']}, assembly with -Os {n['asm_os']} instructions/inference")
    assert n["portable"] > report["instr_actor"]


NOP_ADAPTER = r"""
#include "harness.h"
const qg_harness_desc qg_harness = {"nops", 1u, 1u};
int32_t qg_harness_call(const float *in, float *out)
{
    __asm__ volatile(".rept 1000\n\tnop\n\t.endr" ::: "memory");
    out[0] = in[0];
    return 0;
}
"""


def test_instruction_counter_is_exact(toolchain, tmp_path):
    """A function of 1000 nops plus a handful of instructions for the call is counted as such."""
    (tmp_path / "nops.c").write_text(NOP_ADAPTER)
    fw = tools.cross_compile([tmp_path / "nops.c"], tmp_path / "obj", name="nops")
    n = emulator.instructions_per_call(fw.elf, np.ones((2, 1), np.float32), 1, tmp_path / "run", reps=3)
    assert 1000 <= n <= 1020, n


def test_exit_code_reaches_host(toolchain, firmware, tmp_path):
    """A header the harness rejects ends QEMU with the firmware's exit code (11)."""
    _, _, build = firmware
    emulator.write_inputs(tmp_path / "in.bin", np.zeros((1, 7), np.float32), ax.N_ACT)
    run = emulator.run_elf(build / "actor" / "obj" / "actor.elf", tmp_path, timeout=30)
    assert run.returncode == 11


FAULT_ADAPTER = r"""
#include "harness.h"
const qg_harness_desc qg_harness = {"fault", 1u, 1u};
int32_t qg_harness_call(const float *in, float *out)
{
    out[0] = in[0] + (float)*(volatile uint32_t *)0xF0000000u; /* unmapped: BusFault -> HardFault */
    return 0;
}
"""


def test_fault_ends_the_run(toolchain, tmp_path):
    """A CPU fault exits QEMU with status 20 instead of hanging the test."""
    (tmp_path / "fault.c").write_text(FAULT_ADAPTER)
    fw = tools.cross_compile([tmp_path / "fault.c"], tmp_path / "obj", name="fault")
    with pytest.raises(tools.FirmwareError, match="exited with 20"):
        emulator.run_vectors(fw.elf, np.ones((1, 1), np.float32), 1, tmp_path / "run", timeout=30)
