"""PX4's own attitude autotuner as a comparison (docs/px4_sih.md, "Stock PX4 after its autotune").

``mc_autotune_attitude_control`` (PX4 v1.14) identifies each axis's rate loop in flight (roll, pitch,
yaw, one after the other, with a square-wave excitation) and computes the rate PID and the attitude P
that give the rise time ``MC_AT_RISE_TIME``.  The ``autotune`` mission starts it as QGroundControl
does: MAV_CMD_DO_AUTOTUNE_ENABLE, sent again every second while it runs; PX4 answers each with a
COMMAND_ACK whose ``progress`` tells the stage (mavlink_receiver.cpp).  With ``MC_AT_APPLY`` 1 (PX4's
default) the gains are written when the vehicle disarms after the flight; the harness reads them then
(PARAM_REQUEST_READ, full float precision) and writes them as a QGroundControl parameter file, which ``--controller
stock_autotune --autotuned FILE`` flies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from quadgen.deploy.px4_params import qgc_text
from quadgen.io.atomic import write_text

#: The gains the autotuner writes (McAutotuneAttitudeControl::saveGainsToParams), per axis.
AUTOTUNE_GAINS: tuple[str, ...] = tuple(
    f"MC_{axis}{suffix}" for axis in ("ROLL", "PITCH", "YAW")
    for suffix in ("RATE_P", "RATE_I", "RATE_D", "RATE_K", "_P"))
#: Set for the autotune flight: the module started at boot (MC_AT_EN, read by rc.mc_apps), the gains
#: applied on disarm (MC_AT_APPLY 1, PX4's default).
AUTOTUNE_PX4_PARAMS: dict[str, float] = {"MC_AT_EN": 1, "MC_AT_APPLY": 1}
#: PX4 time the autotune phase waits for the tuner (each axis has 20 s before PX4 gives up on it).
AUTOTUNE_TIMEOUT_S = 150.0
#: COMMAND_ACK progress of DO_AUTOTUNE_ENABLE -> the tuner's stage (mavlink_receiver.cpp, v1.14).
STAGES: dict[int, str] = {0: "init", 20: "roll", 40: "pitch", 60: "yaw", 80: "verification", 85: "apply",
                          90: "test", 95: "wait_for_disarm", 100: "complete"}
#: Progress from which the gains are computed and verified (written on disarm, or already applied).
CONVERGED_PROGRESS = 95
class AutotuneError(ValueError):
    """An autotuned parameter file that cannot be flown (one line for the user)."""


def stage(progress: int | None) -> str:
    """The tuner's stage for an ACK progress (``unknown`` for a value PX4 v1.14 does not send)."""
    return "none" if progress is None else STAGES.get(int(progress), f"unknown({progress})")


def tuned_text(values: Mapping[str, float], vehicle: str) -> str:
    """The autotuned gains as a QGroundControl parameter file."""
    return qgc_text({k: values[k] for k in AUTOTUNE_GAINS if k in values},
                    f"PX4 mc_autotune_attitude_control gains, {vehicle}")


def read_autotuned(path: Path) -> dict[str, float]:
    """The gains of an autotuned parameter file (:func:`tuned_text`; a QGroundControl file): only
    :data:`AUTOTUNE_GAINS`, each finite and positive but for the D and I terms (>= 0), all of them."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise AutotuneError(f"--autotuned {path}: cannot read it ({exc})") from None
    out: dict[str, float] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cols = line.split("\t") if "\t" in line else line.split()
        if len(cols) != 5:
            raise AutotuneError(f"--autotuned {path}:{n}: not a QGroundControl parameter line "
                                "(vehicle, component, name, value, type)")
        name = cols[2]
        if name not in AUTOTUNE_GAINS:
            raise AutotuneError(f"--autotuned {path}:{n}: {name} is not an autotuned gain "
                                f"({', '.join(AUTOTUNE_GAINS)})")
        try:
            value = float(cols[3])
        except ValueError:
            raise AutotuneError(f"--autotuned {path}:{n}: {name} = {cols[3]!r} is not a number") from None
        least_ok = value >= 0 if name.endswith(("RATE_D", "RATE_I")) else value > 0
        if not (math.isfinite(value) and least_ok and value < 1e3):
            raise AutotuneError(f"--autotuned {path}:{n}: {name} = {value!r} is not a usable gain")
        out[name] = value
    missing = [k for k in AUTOTUNE_GAINS if k not in out]
    if missing:
        raise AutotuneError(f"--autotuned {path}: missing {', '.join(missing)} (the autotune did not complete?)")
    return out


def gains_written(mission: dict[str, Any]) -> bool:
    """Whether PX4 wrote the autotuned gains on disarm: every gain read back after the flight, and not
    the values it had before the take-off (a mission's ``params_before`` / ``params_after``)."""
    before, after = mission.get("params_before") or {}, mission.get("params_after") or {}
    return set(after) == set(AUTOTUNE_GAINS) and after != before


def autotune_result(runs: list[dict[str, Any]], out: Path, sih: Mapping[str, float]) -> dict[str, Any]:
    """What the autotune mission's runs found: each run's outcome, the stage a failed one stopped in,
    the gains PX4 wrote, and, from the first run that converged and wrote them, the ``.params`` file
    ``out`` (written; None when no run converged, which is then said in ``summary``)."""
    rows = []
    for r in runs:
        ph = (r.get("mission") or {}).get("phases", {}).get("autotune", {})
        m = r.get("mission") or {}
        after, before = m.get("params_after") or {}, m.get("params_before") or {}
        written = gains_written(m)
        rows.append({"outcome": ph.get("outcome", "not flown"), "last_stage": ph.get("last_stage"),
                     "tune_s": round(ph["t_end"] - ph["t_start"], 1) if "t_end" in ph else None,
                     "written": written, "gains": after if written else None, "defaults": before or None})
    good = next((row for row in rows if row["outcome"] == "converged" and row["written"]), None)
    vehicle = ", ".join(f"{k}={v:g}" for k, v in sih.items()) or "the quadgen vehicle"
    if good is not None:
        write_text(out, tuned_text(good["gains"], vehicle))
        summary = (f"autotune converged in {sum(r['outcome'] == 'converged' for r in rows)} of {len(rows)} runs; "
                   f"wrote {out} (fly it with --controller stock_autotune --autotuned {out})")
    else:
        why = "; ".join(f"{r['outcome']} (last stage {r['last_stage']})" for r in rows) or "no run"
        summary = f"autotune did not converge: {why}; no .params written"
    return {"runs": rows, "converged_runs": sum(r["outcome"] == "converged" for r in rows),
            "file": str(out) if good is not None else None, "gains": good["gains"] if good else None,
            "summary": summary}
