"""One benchmark run: boot PX4 SITL with SIH set to quadgen's vehicle, hand control to the chosen
controller, fly the mission, and turn the mission timeline and the ULog into the run's record."""

from __future__ import annotations

import dataclasses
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
from quadgen.px4.autotune import gains_written
from quadgen.px4.cells import STOCK_CONTROLLERS, agent_base, median_or_none
from quadgen.px4.changes import ParamChange, merged_schedule
from quadgen.px4.mission import Mission, MissionConfig
from quadgen.px4.missions import MISSIONS, MissionPlan
from quadgen.px4.process import Px4Process, boot_pass, pxh_lines
from quadgen.px4.reference import OffboardWindow
from quadgen.px4.vehicle import format_value, run_params
from quadgen.sim.reference.step_study import STEP_RADIUS_M

#: Console lines worth keeping in the record (commander, failsafe, navigator, module, warnings).
_KEEP = re.compile(r"\[(commander|failsafe|navigator|quadgen_rl|land_detector|flight_mode_manager)\]"
                   r"|^(WARN|ERROR|PANIC)")
_NOISE = ("IMU_GYRO_FFT_EN not found",)
#: Parameters PX4 reads only at boot (set in the boot pass only).
BOOT_ONLY = ("IMU_GYRO_RATEMAX", "IMU_INTEG_RATE", "SDLOG_PROFILE")
#: Longest pause of the Offboard stream that still counts as streaming (PX4 SITL's timeout is 0.5 s).
MAX_STREAM_GAP_S = 0.25
#: The benchmark's least mean rate of the Offboard stream (PX4 time).
MIN_STREAM_HZ = 50.0
#: The one failsafe the mission provokes.
EXPECTED_FAILSAFE_CAUSE = "offboard_control_signal_lost"
#: Seconds after a phase starts before its setpoint tracking counts (PX4's own braking into Hold).
PHASE_SETTLE_S = 2.0


@dataclass
class RunSpec:
    """What to fly: ``gains`` names the controller: ``stock`` (PX4's own controllers; ``stock_autotune``
    the same with the gains of PX4's autotune in ``px4_params``), ``agent`` (the actor baked into
    generated/c on the run's parameters), or a quadgen controller with the actor off (``manual``: the
    run's parameters; a name of quadgen.model.params.CONTROLLERS: its own).  ``params``: the quadgen
    parameters of this run (None: the benchmark's)."""

    gains: str
    motor_lag_s: float
    build_dir: Path
    startup: list[str]          # pxh lines that hand control to quadgen_rl (empty for stock)
    post: list[str]             # pxh lines after the flight (status of the module)
    params: Params | None = None
    sih: dict[str, float] = field(default_factory=dict)   # SIH_* overrides: the flown vehicle differs
    changes: tuple[ParamChange, ...] = ()                 # SIH_* set in flight (quadgen.px4.changes)
    px4_params: dict[str, float] = field(default_factory=dict)   # more PX4 parameters (stock_autotune's gains)

    @property
    def name(self) -> str:
        return f"{self.gains}_lag{self.motor_lag_s * 1000:g}ms"

    @property
    def actor_enabled(self) -> bool | None:
        """QG_ACTOR_EN of the run (None: stock, no QG_* parameters)."""
        return None if self.gains in STOCK_CONTROLLERS else self.gains == "agent" or agent_base(self.gains) is not None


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


def fly_run(spec: RunSpec, params: Params, window: OffboardWindow | None, cfg: MissionConfig, workroot: Path,
            say: Callable[[str], None] = print,
            plan: MissionPlan = MISSIONS["circle"]) -> tuple[dict[str, Any], Path | None]:
    """Fly one run of mission ``plan`` in a fresh working dir under ``workroot``; (record, ULog path)."""
    work = Path(tempfile.mkdtemp(prefix=spec.name + "-", dir=workroot))
    params = spec.params if spec.params is not None else params
    actor = spec.actor_enabled
    numbers = run_params(params, spec.motor_lag_s, cfg.takeoff_alt_m, actor_enabled=actor)
    values = {k: format_value(v) for k, v in numbers.items()}
    if spec.changes:          # each ramp starts from the vehicle this run flies
        vehicle = {k: float(v) for k, v in numbers.items() if k.startswith("SIH_")} | dict(spec.sih)
        cfg = dataclasses.replace(cfg, param_schedule=tuple(merged_schedule(spec.changes, vehicle)))
    values.update({k: format_value(v) for k, v in plan.px4_params.items()})
    values.update({k: format_value(v) for k, v in spec.sih.items()})
    values.update({k: format_value(v) for k, v in spec.px4_params.items()})
    rec: dict[str, Any] = {"gains": spec.gains, "motor_lag_s": spec.motor_lag_s, "mission_name": plan.name,
                           "workdir": work.name, "sih_overrides": dict(spec.sih), "speed": cfg.speed,
                           "changes": [c.label for c in spec.changes]}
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
        mission = Mission(px4, window, cfg, say, plan.phases)
        mission_out = mission.fly()
        rec["achieved_speed"] = mission_out.get("achieved_speed")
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
    rec["checks"] = checks(rec, plan)
    rec["passed"] = bool(rec["checks"]) and all(rec["checks"].values())
    return rec, ulog


def phase_figures(log: um.FlightLogFile, phases: dict[str, Any], period_s: float) -> dict[str, Any]:
    """Per flown phase: ||e_eta|| RMSE over the phase, and the position error to PX4's own setpoint
    (trajectory_setpoint, where it sets a position) from PHASE_SETTLE_S after the phase starts, of
    the estimate and of SIH's truth."""
    out: dict[str, Any] = {}
    ref = um.setpoint_reference(log) if log.has("trajectory_setpoint") else None
    origin = phases.get("takeoff", {}).get("t_start")
    for name, ph in phases.items():
        t0, t1 = ph.get("t_start"), ph.get("t_end")
        if t0 is None or t1 is None or not t1 > t0:
            continue
        fig: dict[str, Any] = {"span_s": [t0, t1], "att_err_rmse_rad": _r(um.rmse(um.window_attitude_error(
            log, (t0, t1), period_s)))}
        if ref is not None and t1 > t0 + PHASE_SETTLE_S:
            pos = um.position_errors(log, ref, (t0 + PHASE_SETTLE_S, t1), origin)
            fig.update(position_rmse_m=_r(pos["rms_m"], 4), position_max_m=_r(pos["max_m"], 4),
                       position_rmse_truth_m=_r(pos.get("rms_true_m"), 4))
        out[name] = fig
    return out


def analyse(log: um.FlightLogFile, mission: dict[str, Any], window: OffboardWindow | None,
            period_s: float) -> dict[str, Any]:
    """The run's figures: the whole flight from :func:`um.flight_summary`, every phase's
    (:func:`phase_figures`), the Offboard window's against its analytic reference; ||e_eta|| at the
    agent steps (every ``period_s``), as ``quadgen sitl`` samples it."""
    s = um.flight_summary(log)
    out: dict[str, Any] = {k: s[k] for k in ("airborne_s", "max_tilt_deg", "saturated_share", "failsafes",
                                             "lost_control", "disarmed_in_air", "landed_and_disarmed", "rate_hz")}
    out["flight"] = {k: s[k] for k in ("armed_s", "rate_mean_hz", "disarms", "lost_control_reasons", "nav_states",
                                       "saturation", "estimate_errors")}
    phases = mission.get("phases", {})
    out["takeoff"] = bool(phases.get("takeoff", {}).get("ok"))
    out["phase_figures"] = phase_figures(log, phases, period_s)
    circle = phases.get("offboard", {})
    out["att_err_rmse_rad"] = out["max_position_error_m"] = None
    if "t_start" in circle and window is not None:
        t0 = circle["t_start"]
        t1 = min(circle["t_end"], t0 + window.duration)
        anchor = tuple(circle["anchor_ned"])
        e = um.window_attitude_error(log, (t0, t1), period_s)
        # parts the window did not reach (an aborted Offboard) have no figure
        parts = {name: um.rmse(um.window_attitude_error(log, (t0 + a, min(t1, t0 + b)), period_s))
                 if t0 + a < t1 else None for name, (a, b) in window.parts().items()}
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
        out["offboard"] = {"window_s": round(t1 - t0, 2), "completed": bool(circle.get("ok")),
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


def checks(rec: dict[str, Any], plan: MissionPlan = MISSIONS["circle"]) -> dict[str, bool]:
    """The acceptance of one run of ``plan``: each of its phases flown, the one failsafe it provokes
    (if it has a link loss) and no other, safe landing, no loss of control."""
    ph = rec.get("mission", {}).get("phases", {})
    if rec.get("result") != "flown" or "failsafes" not in rec:
        return {"flown": False}
    fs = rec["failsafes"]
    if plan.fault is not None:   # a fault mission: PX4's failsafe, not the phases, brings it down
        return {"takeoff": bool(rec.get("takeoff")), "fault_injected": "fault" in ph,
                "no_disarm_in_air": not rec.get("disarmed_in_air"), "no_loss_of_control": not rec.get("lost_control"),
                "landed_and_disarmed": bool(rec.get("landed_and_disarmed"))}
    window, loss = ph.get("offboard", {}), ph.get("link_loss", {})
    in_loss = [f for f in fs if loss.get("t_loss") is not None and loss["t_loss"] <= f["t"] <= loss["t_end"]]
    out = {"takeoff": bool(rec.get("takeoff"))}
    if plan.has_offboard:
        out["offboard"] = bool(window.get("ok"))
        # >= 50 Hz on average and never a gap PX4 could take for a lost link
        out["stream_ge_50hz"] = (window.get("stream_hz") or 0) >= MIN_STREAM_HZ \
            and (window.get("stream_max_gap_s") or 1.0) <= MAX_STREAM_GAP_S
    if "hold" in plan.phases:
        out["hold"] = bool(ph.get("hold", {}).get("ok"))
    expected = int("link_loss" in plan.phases)
    if expected:
        out["link_loss_failsafe"] = bool(loss.get("ok")) \
            and any(EXPECTED_FAILSAFE_CAUSE in f["cause"] for f in in_loss)
    out["no_other_failsafe"] = len(fs) == len(in_loss) == expected
    if "autotune" in plan.phases:   # converged in the air, and PX4 wrote every gain on disarm
        out["autotune"] = bool(ph.get("autotune", {}).get("ok"))
        out["autotuned_gains_written"] = gains_written(rec.get("mission", {}))
    ending = "rtl" if "rtl" in plan.phases else "land"
    out[ending] = bool(ph.get(ending, {}).get("ok"))
    if rec.get("changes"):       # every in-flight change sent, and PX4 took the last value of each
        m = rec.get("mission", {})
        out["changes_applied"] = m.get("param_changes_unsent") == 0 and bool(m.get("param_changes_echoed")) \
            and all(m["param_changes_echoed"].values())
    out.update(no_disarm_in_air=not rec.get("disarmed_in_air"), no_loss_of_control=not rec.get("lost_control"),
               landed_and_disarmed=bool(rec.get("landed_and_disarmed")))
    return out


def _r(x: float | None, n: int = 5) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), n)


def module_startup(extras: Path) -> list[str]:
    """quadgen_rl's own start-up lines (the SD-card extras.txt of px4_app)."""
    return pxh_lines(extras.read_text())
