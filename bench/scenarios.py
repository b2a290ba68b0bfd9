"""Manual-gain error of every disturbance scenario, and what each effect adds to ``outdoor``.

Two tables, both with the manual gains (table 4) on the paper's task, ``--seeds`` seeded flights each
(the README's disturbance table):

1. per named scenario: RMSE of ||e_eta|| (mean and range over the seeds), its maximum, the share of
   controller steps with a motor at a limit;
2. an ablation of ``outdoor``: the same with one effect switched off at a time (rotor drag stays on,
   the wind acts through it), without the vertical (z) part of the position and velocity estimate
   errors, without attitude and rate noise, the two largest effects on their own, and with the GPS
   origin in true coordinates instead of at arming;
3. where the squared error of ``outdoor`` sits: in spikes, and at dips of the thrust command.

Writes bench/results/scenarios.json.

    .venv/bin/python bench/scenarios.py [--seeds 8]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.model import load_params  # noqa: E402
from quadgen.sim.conditions import disturbances as dist  # noqa: E402
from quadgen.sim.conditions.scenario_config import ScenarioConfig  # noqa: E402
from quadgen.sim.conditions.scenarios import get_scenario, scenario_names  # noqa: E402
from quadgen.sim.engine.runner import FlightLog, fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402
from quadgen.sim.scoring.metrics import rmse  # noqa: E402

#: Effects of ``outdoor`` that can be switched off on their own (drag carries the wind), and the change
#: that switches each off.
ABLATED = {**{f: {f: False} for f in ("gyro", "mean_wind", "turbulence", "gust", "sensor_noise", "gps")},
           "motor_lag": {"motor_tau_s": 0.0}}


def fly_manual(params, scenario: ScenarioConfig, seeds: list[int]) -> FlightLog:
    """One manual-gain flight of the paper's task per seed, batched."""
    return fly(make_flight(params, scenario, "paper", len(seeds), "c"), seeds)


def row(log: FlightLog) -> dict:
    """Manual-gain figures of one scenario over the seeds of ``log``."""
    per_seed = np.atleast_1d(rmse(log.agent_err.T))
    return {"rmse_mean": float(per_seed.mean()), "rmse_min": float(per_seed.min()),
            "rmse_max": float(per_seed.max()), "max_err": float(log.agent_err.max()),
            "saturated_pct": float(100.0 * log.saturated.mean()), "rmse_per_seed": per_seed.tolist()}


#: An attitude-error sample above this counts as a spike (rad).
SPIKE_RAD = 0.3
#: A total thrust command below this fraction of the weight counts as a thrust dip.
LOW_THRUST = 0.5


def error_anatomy(params, log: FlightLog) -> dict:
    """Where the squared error of a manual flight sits: in spikes, and at dips of the thrust command
    (eq (10) divides the horizontal command by the thrust, so a dip inflates the tilt references)."""
    e2 = log.agent_err ** 2
    spike = log.agent_err > SPIKE_RAD
    low = log.thrust.sum(axis=-1) < LOW_THRUST * params.vehicle.m * params.vehicle.g
    return {"spike_rad": SPIKE_RAD, "spike_samples_pct": float(100 * spike.mean()),
            "spike_share_pct": float(100 * e2[spike].sum() / e2.sum()), "low_thrust_fraction_of_weight": LOW_THRUST,
            "low_thrust_samples_pct": float(100 * low.mean()),
            "low_thrust_share_pct": float(100 * e2[low].sum() / e2.sum())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=8, help="seeded flights per scenario (seeds 0..K-1)")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    params = load_params()
    seeds = list(range(args.seeds))

    print(f"manual gains, {args.seeds} seeds:  RMSE ||e_eta|| 1e-3 rad (mean, range) | max rad | saturated")
    named, outdoor_log = {}, None
    for name in scenario_names():
        log = fly_manual(params, get_scenario(name), seeds)
        outdoor_log = log if name == "outdoor" else outdoor_log
        r = named[name] = row(log)
        print(f"  {name:14s} {1e3 * r['rmse_mean']:7.2f}  {1e3 * r['rmse_min']:7.2f} - {1e3 * r['rmse_max']:7.2f}"
              f" | {r['max_err']:.3f} | {r['saturated_pct']:.1f} %")

    outdoor = get_scenario("outdoor")
    variants = {f"outdoor without {f}": outdoor.replace(name=f"outdoor-{f}", **off) for f, off in ABLATED.items()}
    variants["outdoor without vertical estimate errors"] = outdoor.replace(
        name="outdoor-no-z-noise", pos_noise=(*outdoor.pos_noise[:2], 0.0), vel_noise=(*outdoor.vel_noise[:2], 0.0),
        gps_walk=(*outdoor.gps_walk[:2], 0.0))
    variants["outdoor without attitude and rate noise"] = outdoor.replace(
        name="outdoor-no-att-noise", att_noise=(0.0, 0.0, 0.0), rate_noise=(0.0, 0.0, 0.0))
    variants["sensor_noise + motor_lag"] = get_scenario("sensor_noise").replace(name="sensor+lag",
                                                                               motor_tau_s=dist.MOTOR_TAU_S)
    variants["outdoor, GPS origin in true coordinates"] = outdoor.replace(name="outdoor-true-origin",
                                                                         gps_origin_at_arming=False)
    base = named["outdoor"]["rmse_mean"]
    print(f"\nablation of outdoor (RMSE {1e3 * base:.1f}e-3 rad):")
    ablation = {}
    for label, scen in variants.items():
        r = ablation[label] = row(fly_manual(params, scen, seeds))
        r["change_vs_outdoor_pct"] = 100.0 * (r["rmse_mean"] / base - 1.0)
        print(f"  {label:44s} {1e3 * r['rmse_mean']:7.2f}  ({r['change_vs_outdoor_pct']:+6.1f} %)"
              f" | saturated {r['saturated_pct']:.1f} %")
    a = anatomy = error_anatomy(params, outdoor_log)
    print(f"\noutdoor: the {a['spike_samples_pct']:.1f} % of agent samples with ||e_eta|| > {SPIKE_RAD} rad carry "
          f"{a['spike_share_pct']:.1f} % of the squared error; the {a['low_thrust_samples_pct']:.1f} % with a "
          f"total thrust command below {LOW_THRUST} m g carry {a['low_thrust_share_pct']:.1f} %")
    path = write_json("scenarios.json", {"seeds": seeds, "scenarios": named, "outdoor_ablation": ablation,
                                         "outdoor_anatomy": anatomy})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
