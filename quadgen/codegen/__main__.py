"""``python -m quadgen.codegen [--out DIR] [--check] [--params FILE]``: regenerate everything.

Renders the batched NumPy simulator, the host double C, the target float C, the autopilot, the
actor (from the shipped weights data, ``quadgen/data/default_agent.pt.actor.json``: no torch, no
unpickling) and the manifest from the symbolic model into ``generated/``.  ``--check`` writes nothing
and exits 1 when any generated file is missing or differs from what the sources give, when the tree
holds a file codegen does not write (bytecode caches aside), or, first and in one line, when the
weights the actor's C carries are not the compression of the shipped weights whose digest it names
(:mod:`quadgen.codegen.actor_integrity`).  Weights that cannot be rendered (non-finite, or beyond the
plausibility bound of :data:`quadgen.codegen.actor_arrays.PLAUSIBLE_ABS`) are one line too.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from quadgen.codegen.actor_arrays import ActorArraysError
from quadgen.codegen.actor_integrity import check_actor_c
from quadgen.codegen.actor_weights import WeightsError, weights_path
from quadgen.codegen.paths import DEFAULT_AGENT, generated_dir, generated_is_shipped, repo_relative
from quadgen.codegen.render import default_actor, render_all
from quadgen.codegen.writer import differences, extra_files, write
from quadgen.io.atomic import OutputError
from quadgen.io.cli_options import add_params_option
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
    add_params_option(ap, note="its values become the generated code's default initialisers")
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
        actor = default_actor()
        files = render_all(load_params(args.params), actor)
    except (WeightsError, ActorArraysError) as exc:  # the shipped weights: stale, unreadable, implausible
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1 if args.check else 2
    except ParamsError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    extra = extra_files(files, out)
    if args.check:
        weights_name = repo_relative(weights_path(DEFAULT_AGENT)) if actor.checkpoint_sha256 else actor.source
        problem = check_actor_c(out / "c", actor, weights_name)
        if problem:
            print(f"{prog}: {problem}", file=sys.stderr)
            return 1
        diff = differences(files, out)
        if diff or extra:
            if diff:
                print(f"{prog}: {len(diff)} file(s) out of date under {out}:", file=sys.stderr)
                for rel in diff:
                    print(f"  {rel}", file=sys.stderr)
            if extra:
                print(f"{prog}: {len(extra)} file(s) under {out} that codegen does not write:", file=sys.stderr)
                for rel in extra:
                    print(f"  {rel}", file=sys.stderr)
            print("run `make codegen`" + (", remove the files codegen does not write" if extra else "")
                  + " and commit the result", file=sys.stderr)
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
    for rel in extra:
        print(f"{prog}: note: {rel} is not written by codegen (--check fails until it is removed)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
