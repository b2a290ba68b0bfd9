"""Test helpers: fly the folded CasADi closed loop for a constant reference."""

from __future__ import annotations

import numpy as np

from quadgen.model import layout


def fly_casadi(model: dict, params, x0: np.ndarray, ref, seconds: float) -> np.ndarray:
    """States (12, n) after each of n controller steps, manual gains, no disturbance.

    The plant state, motor state and controller state are fed back (mapaccum on outputs 0-2)."""
    n = int(round(seconds * params.controller.rate_hz))
    hover = params.vehicle.m * params.vehicle.g / 4
    step = model["closed_loop_step"].mapaccum("fly", n, [0, 1, 2], [0, 1, 2])
    out = step(
        x0, np.full(4, hover), np.zeros(layout.N_CTRL), np.tile(layout.full_reference(ref)[:, None], n),
        params.gains.to_vector(), np.zeros(layout.N_DIST), np.zeros(12), 1.0,
    )
    return np.array(out[0])


def run_cli(capsys, argv, exits: bool = True) -> tuple[int, str, str]:
    """``quadgen ARGV`` in this process: (exit status, stdout, stderr).  ``exits``: an argparse
    ``SystemExit`` that escaped the dispatcher counts as its status (1 for a non-integer code);
    without it, one fails the test."""
    from quadgen.cli import main

    try:
        rc = main(argv)
    except SystemExit as exc:
        if not exits:
            raise
        rc = exc.code if isinstance(exc.code, int) else 1
    out = capsys.readouterr()
    return rc, out.out, out.err
