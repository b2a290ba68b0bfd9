"""Target-ISA verification (``make firmware-check``): cross-compile the flight code for the Cortex-M4F,
run its golden vectors under QEMU, compare with the host, count instructions; writes report.json.

The checks and how they are measured: :mod:`quadgen.deploy.firmware`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from quadgen.deploy.firmware.checks import default_checks, run_check
from quadgen.deploy.firmware.emulator import MACHINE
from quadgen.deploy.firmware.report import build_report, write_report
from quadgen.deploy.firmware.toolchain import ToolchainMissing, require_toolchain

__all__ = ["DEFAULT_BUILD_DIR", "firmware_check_main"]

DEFAULT_BUILD_DIR = Path("build") / "firmware"


def firmware_check_main(argv: Sequence[str] | None = None) -> int:
    """CLI: build and run every check, print a summary, write the report; exit 1 if any failed."""
    p = argparse.ArgumentParser(prog="python -m quadgen.deploy.firmware_cli", description=__doc__.split("\n")[0])
    p.add_argument("--report", type=Path, default=DEFAULT_BUILD_DIR / "report.json")
    p.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD_DIR)
    p.add_argument("--checks", default="", help="comma-separated subset of check names (default: all)")
    p.add_argument("--no-count", action="store_true", help="skip the instruction count")
    p.add_argument("--actor-arrays", type=Path, default=None,
                   help=".npz of Actor.export_arrays() (default: a fixed-seed random actor)")
    args = p.parse_args(argv)
    try:
        require_toolchain()
    except ToolchainMissing as e:
        print(f"firmware-check: {e}", file=sys.stderr)
        return 2
    arrays = None
    if args.actor_arrays is not None:
        with np.load(args.actor_arrays) as npz:
            arrays = {k: npz[k] for k in npz.files}
    checks = default_checks(arrays, str(args.actor_arrays) if args.actor_arrays else None)
    if args.checks:
        wanted = set(args.checks.split(","))
        unknown = wanted - {c.name for c in checks}
        if unknown:
            print(f"firmware-check: unknown or unavailable checks {sorted(unknown)}; "
                  f"have {[c.name for c in checks]}", file=sys.stderr)
            return 2
        checks = [c for c in checks if c.name in wanted]
    results = [run_check(c, args.build_dir, count_instructions=not args.no_count) for c in checks]
    report = build_report(results)
    write_report(args.report, report)
    for r in results:
        print(f"{r.name}: {'PASS' if r.passed else 'FAIL'} max_dev={r.max_dev:.3g} "
              f"instr/call={r.instructions_per_call} flash={r.flash_bytes} B ram={r.ram_bytes} B "
              f"stack={r.max_stack_bytes} B ({r.max_stack_function}) {' '.join(r.notes)}")
    print(_summary(results, args.report))
    return 0 if report["pass"] else 1


def _summary(results: Sequence, report: Path) -> str:
    """The last line: how many checks passed on the target (each: the float C's outputs under QEMU against
    the host's, docs/firmware.md), which failed, and where the report is."""
    failed = [r.name for r in results if not r.passed]
    return (f"firmware-check: {len(results) - len(failed)} of {len(results)} checks passed on the Cortex-M4F "
            f"(QEMU {MACHINE}: the target's outputs against the host's, max_dev)"
            + (f"; failed: {', '.join(failed)}" if failed else "")
            + f"; report: {report} (sizes and instruction counts; docs/firmware.md)")


if __name__ == "__main__":
    sys.exit(firmware_check_main())
