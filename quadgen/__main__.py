"""``python -m quadgen``: the ``quadgen`` command (:mod:`quadgen.cli`)."""

import sys

from quadgen.cli import main

if __name__ == "__main__":
    sys.exit(main())
