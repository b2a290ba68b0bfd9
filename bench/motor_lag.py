"""Motor lag: what each gain set tolerates (linear model) and what 1-2 m position steps do (simulator).

PX4 SIH models the motors as a first-order lag of SIH_T_TAU = 50 ms and flips a quadgen-controlled
vehicle on 1-2 m position steps; the paper's task with a 50 ms lag flies as well as without.  This
bench finds out why and measures a gain set that is robust to it (quadgen/data/gains_px4.toml).

1. Linear (``quadgen.analysis``), for the manual gains, the static optimum files and the PX4 set, at
   the three trim points: the largest motor time constant with the loop stable, and with every loop
   cut at the plant input (roll, pitch, yaw, collective thrust) keeping 6 dB / 45 degrees; the
   margins of each loop at 0, 5, 25 and 50 ms; the noise gain (RMS motor command per unit white
   noise) of the roll-rate and roll-angle measurements, with the inner loop's filtered derivative and
   without it (k_D = 0), and the RMS command from SIH's gyro noise.
2. Simulator (the generated C backend, seeds 0-3): the position-step trajectory
   bench/trajectories/position_steps.csv (1 and 2 m steps in x, y, z and combined, 5 s apart) with
   no lag, 5 ms and 50 ms lag, and 50 ms with the sensor_noise scenario; and the paper's task at 0
   and 50 ms: RMSE of ||e_eta||, largest tilt, share of controller steps the mixer had to
   desaturate, largest position error in the last second, and whether the attitude failed (a tilt
   beyond 60 degrees, PX4's failure-detector default FD_FAIL_R / FD_FAIL_P).
3. The shipped nominal agent tuning the attitude gains online, on the same flights, with the manual
   parameters and with the PX4 gain set as its parameter file, through its deployed run-time guard
   (docs/guard.md) and raw; and the 32 corners of the agent's
   gain box (eq 22) held fixed, for a = 0.1 ... 0.4, on the step sequence with 50 ms lag: how many
   lose position control (farther than 0.5 m from the reference in the last second).

Writes bench/results/motor_lag.json.

    .venv/bin/python bench/motor_lag.py [--seeds 4]
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.analysis.action_box import N_VERTICES, action_points  # noqa: E402
from quadgen.analysis.certify import gains_for_actions  # noqa: E402
from quadgen.analysis.margins import all_loop_margins
from quadgen.analysis.motor_lag import max_motor_tau  # noqa: E402
from quadgen.analysis.noise_gain import noise_gains, sensor_noise_std  # noqa: E402
from quadgen.analysis.trim import TRIM_NAMES, trim_point  # noqa: E402
from quadgen.deploy.envelope import guard_arrays  # noqa: E402
from quadgen.model import layout, load_params  # noqa: E402
from quadgen.rl import load_actor  # noqa: E402
from quadgen.rl.evaluate import actor_policy  # noqa: E402
from quadgen.rl.shipped import DEFAULT_AGENT  # noqa: E402
from quadgen.sim.conditions.gains_file import load_gains  # noqa: E402
from quadgen.sim.conditions.scenarios import get_scenario  # noqa: E402
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402
from quadgen.sim.reference.trajectories import CsvTrajectory  # noqa: E402
from quadgen.sim.scoring.metrics import rmse  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
STEPS_CSV = HERE / "trajectories" / "position_steps.csv"
GAIN_SETS = {
    "manual": "manual",
    "static_nominal": str(ROOT / "quadgen" / "data" / "static_nominal.toml"),
    "static_outdoor": str(ROOT / "quadgen" / "data" / "static_outdoor.toml"),
    "px4": str(ROOT / "quadgen" / "data" / "gains_px4.toml"),
}
TAUS_TABLE = (0.0, 0.005, 0.025, 0.05)
#: Attitude failure beyond this tilt (deg): PX4's failure detector default (FD_FAIL_R, FD_FAIL_P).
FAIL_TILT_DEG = 60.0
#: Position control lost: farther than this from the reference during the last second (m).
LOST_POS_M = 0.5
#: Gain-law ranges of the box study (the agent's is 0.4).
BOX_A = (0.1, 0.2, 0.3, 0.4)


def linear_figures(params, gains: np.ndarray) -> dict:
    """Tolerated motor time constants, margins and noise gains of one gain set."""
    out: dict = {"tau_limits": {}, "margins_hover": [], "noise_gain_hover": {}}
    for at in TRIM_NAMES:
        out["tau_limits"][at] = {c: max_motor_tau(at, params, gains, c).as_dict() for c in ("stability", "margins")}
    for tau in TAUS_TABLE:
        tp = trim_point("hover", params, gains, motor_tau_s=tau)
        mar = all_loop_margins(tp, params)
        out["margins_hover"].append({"motor_tau_s": tau, **{ch: {"pm_deg": m.phase_margin_deg,
                                                                 "gm_up_db": m.upper_gain_margin_db,
                                                                 "gm_down_db": m.lower_gain_margin_db,
                                                                 "w_gc_rad_s": m.w_gain_crossover_rad_s}
                                                            for ch, m in mar.items()}})
    no_d = gains.copy()
    no_d[layout.GAINS.index("kD_att")] = 0.0
    for tau in (0.0, 0.05):
        row = {}
        for label, k in (("with_derivative", gains), ("without_derivative", no_d)):
            ng = noise_gains(trim_point("hover", params, k, motor_tau_s=tau), params)
            att_rates = sensor_noise_std("sensor_noise")
            att_rates[: layout.STATE.index("phi")] = 0.0
            row[label] = {"per_channel_N_per_unit": ng.per_channel(),
                          "sih_gyro_rms_N": float(np.max(ng.rms(sensor_noise_std("sih_gyro")))),
                          "sensor_noise_attitude_rates_rms_N": float(np.max(ng.rms(att_rates)))}
        out["noise_gain_hover"][f"tau_{tau:g}"] = row
    return out


def flight_figures(params, gains: np.ndarray | None, scenario, trajectory, seeds: list[int], policy=None,
                   guard=None) -> dict:
    """One batched flight per seed with fixed gains, or with the agent (``policy``, through ``guard``
    when given) tuning them."""
    flight = make_flight(params, scenario, trajectory, len(seeds), "c")
    log = fly(flight, seeds, policy=policy, gains=gains, guard=guard)
    tilt = np.degrees(np.max(np.abs(log.x[..., 6:8]), axis=(0, 2)))
    pos_err = np.linalg.norm(log.x[..., 0:3] - log.ref[..., 0:3], axis=2)
    last_s = int(round(1.0 / params.agent.period_s))
    final = np.max(pos_err[-last_s:], axis=0)
    failed = tilt > FAIL_TILT_DEG
    lost = final > LOST_POS_M
    per_seed = np.atleast_1d(rmse(log.agent_err.T))
    return {"rmse_mean": float(per_seed.mean()), "rmse_per_seed": per_seed.tolist(),
            "max_tilt_deg": tilt.tolist(), "saturated_pct": (100.0 * log.saturated.mean(axis=0)).tolist(),
            "final_position_error_m": final.tolist(), "attitude_failure": failed.tolist(),
            "failures": int(np.sum(failed)), "position_lost": lost.tolist(), "lost": int(np.sum(lost))}


def box_vertices(params, scenario, trajectory) -> list[dict]:
    """The 32 vertex gain sets of the agent's box (eq 22) at each a of BOX_A, held fixed, one batched
    flight each: how many lose position control, and which."""
    actions = action_points(2)[:N_VERTICES]
    rows = []
    for a in BOX_A:
        fig = flight_figures(params, gains_for_actions(params, actions, a), scenario, trajectory,
                             list(range(len(actions))))
        lost = [actions[i].tolist() for i in np.nonzero(fig["position_lost"])[0]]
        rows.append({"a": a, "lost": len(lost), "lost_actions": lost, "max_tilt_deg": max(fig["max_tilt_deg"]),
                     "max_saturated_pct": max(fig["saturated_pct"]),
                     "max_final_position_error_m": max(fig["final_position_error_m"])})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4, help="seeded flights per noisy case")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    params = load_params()
    steps = CsvTrajectory.from_file(STEPS_CSV)
    seeds = list(range(args.seeds))
    lag = get_scenario("motor_lag")
    cases = {
        "no_lag": (get_scenario("nominal"), [0]),
        "lag_5ms": (lag.replace(motor_tau_s=0.005), [0]),
        "lag_50ms": (lag.replace(motor_tau_s=0.05), [0]),
        "sensor_noise_lag_50ms": (get_scenario("sensor_noise").replace(motor_tau_s=0.05), seeds),
    }
    out: dict = {"steps_csv": str(STEPS_CSV.relative_to(ROOT)), "seeds": seeds,
                 "attitude_failure_if": f"max tilt > {FAIL_TILT_DEG:g} deg",
                 "position_lost_if": f"farther than {LOST_POS_M:g} m from the reference in the last second",
                 "gain_sets": {}}
    for name, spec in GAIN_SETS.items():
        gains = load_gains(spec, params)
        row: dict = {"gains": dict(zip(layout.GAINS, gains.tolist(), strict=True))}
        row["linear"] = linear_figures(params, gains)
        if name in ("manual", "px4"):
            row["position_steps"] = {c: flight_figures(params, gains, sc, steps, sd) for c, (sc, sd) in cases.items()}
            row["paper_task"] = {c: flight_figures(params, gains, sc, "paper", [0])
                                 for c, (sc, _) in cases.items() if c in ("no_lag", "lag_50ms")}
            p_box = load_params(None if spec == "manual" else spec)
            row["box_vertices_steps_lag_50ms"] = box_vertices(p_box, cases["lag_50ms"][0], steps)
        out["gain_sets"][name] = row
        lim = row["linear"]["tau_limits"]["hover"]
        print(f"{name:15} hover: stable up to {lim['stability']['tau_max_s'] * 1e3:6.1f} ms, 6 dB / 45 deg up to "
              f"{lim['margins']['tau_max_s'] * 1e3:5.1f} ms ({lim['margins']['limited_by']})")
        for case, fig in row.get("position_steps", {}).items():
            print(f"    steps {case:22} max tilt {max(fig['max_tilt_deg']):6.1f} deg, saturated "
                  f"{max(fig['saturated_pct']):5.2f} %, final error {max(fig['final_position_error_m']):.3f} m, "
                  f"attitude failures {fig['failures']}/{len(fig['attitude_failure'])}, "
                  f"position lost {fig['lost']}/{len(fig['position_lost'])}")
        for box in row.get("box_vertices_steps_lag_50ms", []):
            print(f"    box vertices a = {box['a']:.1f}, steps, 50 ms: {box['lost']}/32 lose position "
                  f"(max tilt {box['max_tilt_deg']:.1f} deg, saturated up to {box['max_saturated_pct']:.1f} %)")
        for case, fig in row.get("paper_task", {}).items():
            print(f"    paper {case:22} RMSE {fig['rmse_mean'] * 1e3:6.2f}e-3 rad, saturated "
                  f"{max(fig['saturated_pct']):5.2f} %")
    # The shipped nominal agent, with the manual parameters and with the PX4 gain set as parameters
    # (its action box is the same: the attitude gains are the manual ones).
    policy = actor_policy(load_actor(DEFAULT_AGENT))
    guard = guard_arrays(DEFAULT_AGENT)
    out["agent"] = {"checkpoint": DEFAULT_AGENT.name,
                    "modes": "guarded: through the deployed run-time guard (docs/guard.md); raw: the policy alone"}
    for (name, pfile), mode in itertools.product((("manual", None), ("px4", GAIN_SETS["px4"])), ("guarded", "raw")):
        p_agent = load_params(pfile)
        g = guard if mode == "guarded" else None
        row = {"position_steps": {c: flight_figures(p_agent, None, sc, steps, sd, policy, g)
                                  for c, (sc, sd) in cases.items() if c != "lag_5ms"},
               "paper_task": {c: flight_figures(p_agent, None, sc, "paper", [0], policy, g)
                              for c, (sc, _) in cases.items() if c in ("no_lag", "lag_50ms")}}
        out["agent"].setdefault(name, {})[mode] = row
        name_mode = f"{name}/{mode}"
        for case, fig in row["position_steps"].items():
            print(f"agent {name_mode:14} steps {case:22} max tilt {max(fig['max_tilt_deg']):6.1f} deg, saturated "
                  f"{max(fig['saturated_pct']):5.2f} %, final error {max(fig['final_position_error_m']):.3f} m, "
                  f"attitude failures {fig['failures']}/{len(fig['attitude_failure'])}, "
                  f"position lost {fig['lost']}/{len(fig['position_lost'])}")
        for case, fig in row["paper_task"].items():
            print(f"agent {name_mode:14} paper {case:22} RMSE {fig['rmse_mean'] * 1e3:6.2f}e-3 rad")
    out["seconds"] = time.perf_counter() - t0
    path = write_json("motor_lag.json", out)
    print(f"wrote {path} ({out['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
