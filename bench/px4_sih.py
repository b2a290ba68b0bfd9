"""PX4 SITL + SIH benchmark: ``quadgen px4`` writing into bench/results/ (docs/px4_sih.md).

    .venv/bin/python bench/px4_sih.py --px4 PX4_TREE_OUT [any option of `quadgen px4`]

The benchmark itself is the package's (quadgen/px4/); this script only defaults ``--out`` to
bench/results/px4_sih.json.  Exit status: that of ``quadgen px4`` (0 passed, 1 a run failed, 2 bad input).
"""

from __future__ import annotations

import sys
from pathlib import Path

from quadgen.cli import main as quadgen_main

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "px4_sih.json"


def main(argv: list[str]) -> int:
    has_out = any(a == "--out" or a.startswith("--out=") for a in argv)
    return quadgen_main(["px4", *argv] if has_out else ["px4", *argv, "--out", str(DEFAULT_OUT)])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
