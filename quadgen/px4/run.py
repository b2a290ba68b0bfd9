"""One benchmark run: boot PX4 SITL with SIH set to quadgen's vehicle, hand control to the chosen
controller, fly the mission, and turn the mission timeline and the ULog into the run's record."""

from __future__ import annotations

import re
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.logs import metrics as qm
from quadgen.logs import segments as qs
from quadgen.model.params import Params
from quadgen.px4 import ulog_metrics as um
from quadgen.px4.cells import median_or_none
from quadgen.px4.mission import Mission, MissionConfig
from quadgen.px4.process import Px4Process, boot_pass, pxh_lines
from quadgen.px4.reference import OffboardWindow
from quadgen.px4.vehicle import format_value, run_params
from quadgen.sim.step_study import STEP_RADIUS_M

#: Console lines worth keeping in the record (commander, failsafe, navigator, module, warnings).
_KEEP = re.compile(r"\[(commander|failsafe|navigator|quadgen_rl|land_detector|flight_mode_manager)\]"
                   r"|^(WARN|ERROR|PANIC)")
_NOISE = ("IMU_GYRO_FFT_EN not found",)
#: Parameters PX4 reads only at boot (set in the boot pass only).
BOOT_ONLY = ("IMU_GYRO_RATEMAX", "IMU_INTEG_RATE", "SDLOG_PROFILE")
#: Longest pause of the Offboard stream that still counts as streaming (PX4 SITL's timeout is 0.5 s).
MAX_STREAM_GAP_S = 0.25
#: The one failsafe the mission provokes.
EXPECTED_FAILSAFE_CAUSE = "offboard_control_signal_lost"


@dataclass
class RunSpec:
    """What to fly: ``gains`` names the controller: ``stock`` (PX4's own controllers), ``agent`` (the
    actor baked into generated/c on the run's parameters), or a quadgen controller with the actor off
    (``manual``: the run's parameters; a name of quadgen.model.params.CONTROLLERS: its own).
    ``params``: the quadgen parameters of this run (None: the benchmark's)."""

    gains: str
    motor_lag_s: float
    build_dir: Path
    startup: list[str]          # pxh lines that hand control to quadgen_rl (empty for stock)
    post: list[str]             # pxh lines after the flight (status of the module)
    params: Params | None = None
    sih: dict[str, float] = field(default_factory=dict)   # SIH_* overrides: the flown vehicle differs

    @property
    def name(self) -> str:
        return f"{self.gains}_lag{self.motor_lag_s * 1000:g}ms"

    @property
    def actor_enabled(self) -> bool | None:
        """QG_ACTOR_EN of the run (None: stock, no QG_* parameters)."""
        return None if self.gains == "stock" else self.gains == "agent"


def _unchanged(param_set_output: str) -> bool:
    """True for ``param set`` output "curr: 1.0000 -> new: 1.0000" (nothing changed)."""
    m = re.search(r"curr: (\S+) -> new: (\S+)", param_set_output)
    return bool(m) and m.group(1) == m.group(2)


def console_summary(text: str, limit: int = 80) -> list[str]:
    seen: set[str] = set()
    out: list[str] = []
    for line in (ln.strip() for ln in text.splitlines()):
        if _KEEP.search(line) and not any(n in line for n in _NOISE) and line not in seen:
            seen.add(line)
            out.append(line)
    return out[:limit]


def flight_ulog(workdir: Path, since: float) -> Path | None:
    """The largest ULog written by the PX4 boot that started at wall time ``since`` (not the boot pass)."""
    logs = [p for p in (workdir / "log").rglob("*.ulg") if p.stat().st_mtime >= since]
    return max(logs, key=lambda p: p.stat().st_size) if logs else None


def fly_run(spec: RunSpec, params: Params, window: OffboardWindow, cfg: MissionConfig, workroot: Path,
            say: Callable[[str], None] = print) -> tuple[dict[str, Any], Path | None]:
    """Fly one run in a fresh working dir under ``workroot``; (record, ULog path)."""
    work = Path(tempfile.mkdtemp(prefix=spec.name + "-", dir=workroot))
    params = spec.params if spec.params is not None else params
    actor = spec.actor_enabled
    values = {k: format_value(v) for k, v in run_params(params, spec.motor_lag_s, cfg.takeoff_alt_m,
                                                          actor_enabled=actor).items()}
    values.update({k: format_value(v) for k, v in spec.sih.items()})
    rec: dict[str, Any] = {"gains": spec.gains, "motor_lag_s": spec.motor_lag_s, "workdir": work.name,
                           "sih_overrides": dict(spec.sih)}
    px4 = Px4Process(spec.build_dir, work, cfg.instance, cfg.speed, say)
    mission_out: dict[str, Any] = {}
    t_boot = time.time()
    try:
        rec["boot_params"] = len(boot_pass(px4, values))
        t_boot = time.time()
        px4.start()
        px4.wait_boot()
        # SITL's rcS sets some of them again at every boot (COM_OF_LOSS_T = 0.5 s x speed factor): set
        # the run-time ones once more, and keep what changed.
        again = px4.set_params({k: v for k, v in values.items() if k not in BOOT_ONLY})
        rec["params_reset_by_rcS"] = [r["output"] for r in again if "->" in r["output"]
                                      and not _unchanged(r["output"])]
        rec["startup"] = [px4.pxh(line) for line in spec.startup]
        mission = Mission(px4, window, cfg, say)
        mission_out = mission.fly()
        rec["post"] = [px4.pxh(line, strict=False) for line in spec.post]
        rec["result"] = "flown"
    except Exception as exc:  # noqa: BLE001 - recorded; PX4 is stopped below whatever happened
        rec["result"] = "harness_error"
        rec["error"] = f"{type(exc).__name__}: {exc}"
        say(f"run {spec.name}: {rec['error']}")
    finally:
        rec["px4_stop"] = px4.stop()
    rec["console"] = console_summary(px4.console())
    rec["mission"] = mission_out
    ulog = flight_ulog(work, t_boot)
    rec["ulog"] = ulog.name if ulog else None
    if ulog is not None:
        try:
            rec.update(analyse(um.load(ulog), mission_out, window, params.agent.period_s))
        except um.LogError as exc:
            rec["ulog_error"] = str(exc)
    rec["checks"] = checks(rec)
    rec["passed"] = bool(rec["checks"]) and all(rec["checks"].values())
    return rec, ulog


def analyse(log: um.FlightLogFile, mission: dict[str, Any], window: OffboardWindow,
            period_s: float) -> dict[str, Any]:
    """The run's figures: the whole flight from :func:`um.flight_summary`, the circle over the Offboard
    window; ||e_eta|| at the agent steps (every ``period_s``), as ``quadgen sitl`` samples it."""
    s = um.flight_summary(log)
    out: dict[str, Any] = {k: s[k] for k in ("airborne_s", "max_tilt_deg", "saturated_share", "failsafes",
                                             "lost_control", "disarmed_in_air", "landed_and_disarmed", "rate_hz")}
    out["flight"] = {k: s[k] for k in ("armed_s", "rate_mean_hz", "disarms", "lost_control_reasons", "nav_states",
                                       "saturation", "estimate_errors")}
    phases = mission.get("phases", {})
    out["takeoff"] = bool(phases.get("takeoff", {}).get("ok"))
    circle = phases.get("circle", {})
    out["att_err_rmse_rad"] = out["max_position_error_m"] = None
    if "t_start" in circle:
        t0 = circle["t_start"]
        t1 = min(circle["t_end"], t0 + window.duration)
        anchor = tuple(circle["anchor_ned"])
        e = um.window_attitude_error(log, (t0, t1), period_s)
        parts = {name: um.rmse(um.window_attitude_error(log, (t0 + a, min(t1, t0 + b)), period_s))
                 for name, (a, b) in window.parts().items()}
        pos = um.position_errors(log, lambda t: window.setpoints(t - t0, anchor)[0], (t0, t1),
                                 origin_boot=phases.get("takeoff", {}).get("t_start"))
        try:                     # saturation in the circle alone (the whole flight's includes touchdown)
            sat_circle = qm.motor_saturation(log, [qs.Segment(um.log_s(log, t0), um.log_s(log, t1))])["share_any"]
        except um.LogError:
            sat_circle = None
        out["att_err_rmse_rad"] = _r(um.rmse(e))
        out["max_position_error_m"] = _r(pos["max_m"], 3)
        if hasattr(window, "switch_times"):
            out["steps"] = step_figures(log, window, t0, anchor, phases.get("takeoff", {}).get("t_start"))
        out["circle"] = {"window_s": round(t1 - t0, 2), "completed": bool(circle.get("ok")),
                         "att_err_rmse_rad": _r(um.rmse(e)), "att_err_max_rad": _r(float(e.max()) if e.size else None),
                         "att_err_rmse_parts_rad": {k: _r(v) for k, v in parts.items()}, "agent_steps": int(e.size),
                         "stream_hz": circle.get("stream_hz"), "saturated_share": _r(sat_circle, 4),
                         **{f"position_{k}": _r(v, 3) for k, v in pos.items()}}
    return out


def overshoot(log: um.FlightLogFile, window: Any, t0: float, anchor: tuple[float, ...], ts: float) -> float | None:
    """Largest distance beyond the corner along the step's direction (m, 0 if it never passed it)."""
    before, after = (window.setpoints(np.array([s]), anchor)[0][0] for s in (ts - 0.01, ts + 0.01))
    d = after - before
    if not np.linalg.norm(d) > 0:
        return None
    u = d / np.linalg.norm(d)
    _, p = um.local_positions(log, (t0 + ts, t0 + ts + window.hold_s))
    return float(max(0.0, np.max((p - after) @ u))) if p.size else None


def step_figures(log: um.FlightLogFile, window: Any, t0: float, anchor: tuple[float, ...],
                 origin_boot: float | None) -> dict[str, Any]:
    """Per step of a step window: time to within STEP_RADIUS_M for good, and the position RMSE over
    its settled part (estimate and SIH truth); the medians over the steps."""
    ref = lambda t: window.setpoints(t - t0, anchor)[0]  # noqa: E731
    steps = []
    for ts in window.switch_times():
        t, e = um.position_error_series(log, ref, (t0 + ts, t0 + ts + window.hold_s))
        settled = um.position_errors(log, ref, (t0 + ts + window.settle_s, t0 + ts + window.hold_s), origin_boot)
        steps.append({"time_to_0p3m_s": _r(um.time_within(t, e, t0 + ts, STEP_RADIUS_M), 3),
                      "first_within_0p3m_s": _r(um.time_within(t, e, t0 + ts, STEP_RADIUS_M, first=True), 3),
                      "overshoot_m": _r(overshoot(log, window, t0, anchor, ts), 3),
                      "settled_rmse_m": _r(settled["rms_m"], 4),
                      "settled_rmse_truth_m": _r(settled.get("rms_true_m"), 4)})

    never_is_inf = ("time_to_0p3m_s", "first_within_0p3m_s")   # a step not reached counts as never
    return {"steps": steps, **{f"median_{k}": median_or_none([s[k] for s in steps], k in never_is_inf)
                               for k in steps[0]}} if steps else {"steps": []}


def checks(rec: dict[str, Any]) -> dict[str, bool]:
    """The acceptance of one run: every phase flown, the one expected failsafe, safe landing."""
    ph = rec.get("mission", {}).get("phases", {})
    if rec.get("result") != "flown" or "failsafes" not in rec:
        return {"flown": False}
    fs = rec["failsafes"]
    circle, loss = ph.get("circle", {}), ph.get("link_loss", {})
    in_loss = [f for f in fs if loss.get("t_loss") is not None and loss["t_loss"] <= f["t"] <= loss["t_end"]]
    return {
        "takeoff": bool(rec.get("takeoff")),
        "circle": bool(circle.get("ok")),
        # >= 50 Hz on average and never a gap PX4 could take for a lost link
        "stream_ge_50hz": (circle.get("stream_hz") or 0) >= 50.0
        and (circle.get("stream_max_gap_s") or 1.0) <= MAX_STREAM_GAP_S,
        "hold": bool(ph.get("hold", {}).get("ok")),
        "link_loss_failsafe": bool(loss.get("ok")) and any(EXPECTED_FAILSAFE_CAUSE in f["cause"] for f in in_loss),
        "no_other_failsafe": len(fs) == len(in_loss) == 1,
        "land": bool(ph.get("land", {}).get("ok")),
        "no_disarm_in_air": not rec.get("disarmed_in_air"),
        "no_loss_of_control": not rec.get("lost_control"),
        "landed_and_disarmed": bool(rec.get("landed_and_disarmed")),
    }


def _r(x: float | None, n: int = 5) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), n)


def module_startup(extras: Path) -> list[str]:
    """quadgen_rl's own start-up lines (the SD-card extras.txt of px4_app)."""
    return pxh_lines(extras.read_text())
