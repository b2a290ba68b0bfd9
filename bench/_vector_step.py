"""One training vector step (16 vehicles x 20 controller steps), timed for bench/flight_time.py.

:func:`cases` builds the two calls a training step makes, ``BatchedFlight.agent_step`` (with gains
from random actions) and ``GainTuningVecEnv.step`` (a random action), on the C backend, through the
API that every version of quadgen since the filing of the speed target has (``make_flight``,
``gains_for_action``, ``agent_step``, ``GainTuningVecEnv``), so the same code times today's tree and an
earlier commit's.  Run as a script it is the worker of one such tree: started with that tree first on
``PYTHONPATH`` (bench/_worktree.py checks the commit out), it reads a case name per line from stdin,
runs one repeat of that case and answers ``[wall s, CPU s]`` as a JSON line, so that the caller can
alternate the repeats of two trees and both see the same load.

    python bench/_vector_step.py STEPS   (a line "ready" with the quadgen it imported, then the protocol)
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable

import numpy as np

import quadgen
from quadgen.model import layout, load_params
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.learning.env import GainTuningVecEnv, make_flight

VEHICLES = 16
CALLS = ("BatchedFlight.agent_step", "GainTuningVecEnv.step")


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """(wall s, process CPU s) of one call."""
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def cases(steps: int, loop: str | None = None) -> dict[str, Callable[[], None]]:
    """``steps`` vector steps of each call in :data:`CALLS` (random actions, seed 0); ``loop``: the
    flights' ``loop`` attribute where the code has one ("python": the loop in Python), None: the default."""
    params = load_params()
    c = load_backend("c", params)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, VEHICLES, layout.N_TUNED))
    env = GainTuningVecEnv(VEHICLES, "nominal", params, c, seed=0)
    flight = make_flight(params, "nominal", "paper", VEHICLES, c)
    if loop is not None:
        env.flight.loop = flight.loop = loop
    env.reset(seed=0)
    flight.reset(list(range(VEHICLES)))
    gains = [flight.gains_for_action(a) for a in actions]

    def agent_steps() -> None:
        for g in gains:
            if flight.done:
                flight.reset(list(range(VEHICLES)))
            flight.agent_step(g)

    def env_steps() -> None:
        for a in actions:
            env.step(a)

    return dict(zip(CALLS, (agent_steps, env_steps), strict=True))


def main() -> int:
    """The worker: ``ready`` and the quadgen imported, then one timed repeat per case name read."""
    run = cases(int(sys.argv[1]))
    for fn in run.values():  # warm-up: library built and loaded, caches filled
        fn()
    print(json.dumps({"ready": True, "quadgen": quadgen.__file__}), flush=True)
    for line in sys.stdin:
        name = line.strip()
        if not name:
            break
        print(json.dumps(timed(run[name])), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
