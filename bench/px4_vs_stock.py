"""The PX4 comparison: ``quadgen px4 --matrix`` writing bench/results/px4_vs_stock.json (+ .png and the
runs in bench/results/px4_vs_stock_runs/; docs/px4_sih.md, "The matrix").

    .venv/bin/python bench/px4_vs_stock.py --px4 PX4_TREE_OUT [--matrix FILE] [any option of `quadgen px4`]

The matrix runner is the package's (quadgen/px4/matrix_run.py); this script only defaults ``--matrix``
to the shipped matrix and ``--out`` to bench/results/px4_vs_stock.json.  Interrupted, the same command
resumes.  Exit status: that of ``quadgen px4`` (0 passed, 1 a run failed, 2 bad input).
"""

from __future__ import annotations

import sys
from pathlib import Path

from quadgen.cli import main as quadgen_main

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "px4_vs_stock.json"


def main(argv: list[str]) -> int:
    args = list(argv)
    if not any(a == "--out" or a.startswith("--out=") for a in args):
        args += ["--out", str(DEFAULT_OUT)]
    if not any(a == "--matrix" or a.startswith("--matrix=") for a in args):
        args.append("--matrix")
    return quadgen_main(["px4", *args])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
