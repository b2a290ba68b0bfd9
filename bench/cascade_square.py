"""The 6 m square of position steps in quadgen's simulator: the paper's controller and the deployable
one (quadgen/data/controllers/cascade.toml) at 5, 50, 80 and 120 ms of motor lag, on the nominal
vehicle and with mass x1.3 / x0.7 and inertia x2 / x0.5 (the controllers told the nominal vehicle).

Per flight: the time to within 0.3 m of each corner for good (None: not before the next switch), the
largest overshoot along a step, the largest tilt, whether the attitude failed (tilt beyond 60 deg).
Writes bench/results/cascade_square.json; docs/controller.md quotes it.

    .venv/bin/python bench/cascade_square.py
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.model.params import load_controller  # noqa: E402
from quadgen.sim.conditions.plant_params import scaled_plant  # noqa: E402
from quadgen.sim.conditions.scenarios import get_scenario  # noqa: E402
from quadgen.sim.engine.backend import load_backend  # noqa: E402
from quadgen.sim.engine.flight import mismatch_backend
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402
from quadgen.sim.reference.step_study import SquareSteps, tilt_deg  # noqa: E402

LAGS_S = (0.005, 0.05, 0.08, 0.12)
PLANTS = {"nominal": (1.0, 1.0), "mass x1.3": (1.3, 1.0), "mass x0.7": (0.7, 1.0),
          "inertia x2": (1.0, 2.0), "inertia x0.5": (1.0, 0.5)}
#: PX4's failure detector default (FD_FAIL_R / FD_FAIL_P).
FAIL_TILT_DEG = 60.0


def flight(controller: str, tau: float, mass: float, inertia: float, square: SquareSteps) -> dict:
    params = load_controller(controller)
    plant = scaled_plant(params, mass, inertia) if (mass, inertia) != (1.0, 1.0) else None
    scen = dataclasses.replace(get_scenario("nominal"), name=f"lag{tau:g}", motor_tau_s=tau)
    if plant is not None:
        scen = plant.scenario(scen)
    backend = mismatch_backend(load_backend("c", params), plant)
    log = fly(make_flight(params, scen, square.trajectory(), 1, backend), [0], gains=params.gains.to_vector())
    x, r = log.x[:, 0], log.ref[:, 0]
    steps = square.figures(log.t, x, r)
    times = [s["time_to_0p3m_s"] for s in steps]
    tilt = float(np.nanmax(tilt_deg(x))) if np.all(np.isfinite(x)) else None
    return {"controller": controller, "motor_tau_s": tau, "mass_x": mass, "inertia_x": inertia,
            "time_to_0p3m_s": times, "max_time_to_0p3m_s": None if None in times else max(times),
            "max_overshoot_m": max(s["overshoot_m"] for s in steps), "max_tilt_deg": tilt,
            "attitude_failed": tilt is None or tilt > FAIL_TILT_DEG}


def main() -> int:
    square = SquareSteps()
    rows = [flight(c, tau, m, i, square) for c in ("paper", "cascade") for tau in LAGS_S
            for m, i in PLANTS.values()]
    print(f"{'controller':9s} {'lag s':>6s} {'mass':>5s} {'inert':>5s} {'t0.3 max s':>10s} {'overshoot m':>11s} "
          f"{'tilt':>6s} failed")
    for r in rows:
        t = "never" if r["max_time_to_0p3m_s"] is None else f"{r['max_time_to_0p3m_s']:.2f}"
        tilt = "nan" if r["max_tilt_deg"] is None else f"{r['max_tilt_deg']:.1f}"
        print(f"{r['controller']:9s} {r['motor_tau_s']:6g} {r['mass_x']:5g} {r['inertia_x']:5g} {t:>10s} "
              f"{r['max_overshoot_m']:11.3f} {tilt:>6s} {r['attitude_failed']}")
    path = write_json("cascade_square.json", {"square": dataclasses.asdict(square), "flights": rows})
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
