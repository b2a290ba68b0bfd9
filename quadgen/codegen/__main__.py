"""``python -m quadgen.codegen [--out DIR] [--check] [--params FILE]``: regenerate everything.

Renders the batched NumPy simulator, the host double C, the target float C, the autopilot, the
actor (from the shipped weights data, ``quadgen/data/default_agent.pt.actor.json``: no torch, no
unpickling) and the manifest from the symbolic model into ``generated/``.  ``--check`` writes nothing
and exits 1 when any generated file is missing or differs from what the sources give.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from quadgen.codegen.actor_weights import WeightsError
from quadgen.codegen.paths import generated_dir, generated_is_shipped
from quadgen.codegen.render import render_all
from quadgen.codegen.writer import differences, write
from quadgen.io.atomic import OutputError
from quadgen.io.outputs import check_output_dir
from quadgen.model import load_params
from quadgen.model.params import ParamsError


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``make codegen`` and ``quadgen codegen``; returns the exit status."""
    ap = argparse.ArgumentParser(
        prog="quadgen codegen",
        description="Regenerate generated/ from the symbolic model and the shipped actor weights: the batched NumPy "
                    "simulator, the host double C, the target float C, the autopilot, the actor C and the manifest "
                    "(also `make codegen`). With --check it writes nothing and exits 1 when any generated file is "
                    "missing or differs from what the sources give.")
    ap.add_argument("--out", type=Path, default=None, metavar="DIR",
                    help="output directory, any folder (default: generated/ of the source checkout, or "
                         "$QUADGEN_GENERATED_DIR; an installed package's own copy is only checked, never rewritten)")
    ap.add_argument("--check", action="store_true", help="compare with the files on disk, write nothing")
    ap.add_argument("--params", type=Path, default=None, help="parameter TOML for the default initialisers")
    args = ap.parse_args(argv)
    out = args.out if args.out is not None else generated_dir()
    prog = "quadgen codegen" + (" --check" if args.check else "")
    if not args.check and args.out is None and generated_is_shipped():
        print(f"{prog}: error: this quadgen is an installed package: its generated code ({out}) is what it was "
              "built with and is not rewritten; write a tree with --out DIR (and fly it with "
              "QUADGEN_GENERATED_DIR=DIR), or check the installed one with --check", file=sys.stderr)
        return 2
    if not args.check:
        try:
            check_output_dir(out)  # a file where the folder goes, unwritable, full disk: before any work
        except OutputError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
    start = time.perf_counter()
    try:
        files = render_all(load_params(args.params))
    except WeightsError as exc:  # the shipped actor's weights are stale or unreadable
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1 if args.check else 2
    except ParamsError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    if args.check:
        diff = differences(files, out)
        if diff:
            print(f"{prog}: {len(diff)} file(s) out of date under {out}:", file=sys.stderr)
            for rel in diff:
                print(f"  {rel}", file=sys.stderr)
            print("run `make codegen` and commit the result", file=sys.stderr)
            return 1
        print(f"{prog}: {len(files)} files up to date ({elapsed:.2f} s)")
        return 0
    try:
        changed = write(files, out)
    except OutputError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"{prog}: {len(files)} files under {out}, {len(changed)} changed ({elapsed:.2f} s)")
    for rel in changed:
        print(f"  wrote {rel}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
