"""Faults injected into PX4 v1.14 SITL + SIH during a mission (``quadgen px4 --matrix
quadgen/data/px4_faults.toml``; docs/px4_sih.md, "Faults").

PX4 v1.14's ``failure`` command (``SYS_FAILURE_EN``, MAV_CMD_INJECT_FAILURE) is honoured only by the
Gazebo/jMAVSim bridge (``simulator_mavlink``) and, for the battery, by ``battery_simulator``; with SIH
the sensors come from ``sensor_gps_sim``, ``sensor_mag_sim``, ``sensor_baro_sim`` (and the IMU from
``simulator_sih`` itself), none of which reads it.  So each fault here is made the way SIH allows,
with the same effect a failed part has on PX4: the sensor's simulator module is stopped (its topic
stops, PX4's estimator and failure detection see a sensor that went silent); the data link is cut
(the harness's GCS heartbeats and Offboard stream stop, PX4's NAV_DLL_ACT failsafe); the battery
fails low through PX4's own ``failure battery off``, which ``battery_simulator`` honours (PX4's
COM_LOW_BAT_ACT failsafe).  :data:`NOT_INJECTABLE` says what v1.14's SIH cannot
fail, and why.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Fault:
    """One fault: pxh ``commands`` run at the fault time, ``px4_params`` set for the whole run (the
    failsafe actions it provokes), ``cut_link``: the harness stops sending anything (heartbeats,
    setpoints, commands) from the fault time on; ``gcs_heartbeat``: the harness is a GCS (1 Hz
    HEARTBEAT) from the start, so PX4 has a data link to lose."""

    name: str
    description: str
    commands: tuple[str, ...] = ()
    px4_params: dict[str, float] = field(default_factory=dict)
    cut_link: bool = False
    gcs_heartbeat: bool = False


#: Return at the mission's height, land at once (no climb to PX4's default 60 m).
_RTL = {"RTL_RETURN_ALT": 5.0, "RTL_DESCEND_ALT": 5.0, "RTL_LAND_DELAY": 0.0, "RTL_TYPE": 0}

FAULTS: dict[str, Fault] = {f.name: f for f in (
    Fault("gps", "GPS lost: sensor_gps_sim stops (no sensor_gps); EKF2 loses horizontal position "
          "after EKF2_NOAID_TOUT", ("sensor_gps_sim stop",), _RTL),
    Fault("mag", "magnetometer failed: sensor_mag_sim stops (no sensor_mag)", ("sensor_mag_sim stop",), _RTL),
    Fault("baro", "barometer failed: sensor_baro_sim stops (no sensor_baro); EKF2 falls back to GPS height",
          ("sensor_baro_sim stop",), _RTL),
    Fault("datalink", "data link lost: the GCS heartbeats and the Offboard stream stop; NAV_DLL_ACT 2 "
          "(Return) after COM_DL_LOSS_T 5 s", (), {**_RTL, "NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 5},
          cut_link=True, gcs_heartbeat=True),
    Fault("battery", "battery failed low: PX4's `failure battery off` (SYS_FAILURE_EN 1; battery_simulator "
          "reports it empty); COM_LOW_BAT_ACT 3: Return at critical, Land at emergency charge",
          ("failure battery off",), {**_RTL, "SYS_FAILURE_EN": 1, "COM_LOW_BAT_ACT": 3}),
)}

#: Faults PX4 v1.14's SIH cannot inject, and why (from the v1.14.0 sources).
NOT_INJECTABLE: dict[str, str] = {
    "accel": "SIH publishes the IMU itself (simulator_sih); `failure accel off` is read only by simulator_mavlink",
    "gyro": "SIH publishes the IMU itself (simulator_sih); `failure gyro off` is read only by simulator_mavlink",
    "motor": "`failure motor off` only marks the ESC report (FailureDetector); SIH's plant keeps all four "
             "motors (no per-motor parameter either)",
    "rc": "the SIH runs fly without RC (COM_RC_IN_MODE: joystick/none); the data-link loss is the link they have",
}

#: Where in a mission the fault comes: in Hold, or while tracking the paper's circle in Offboard.
CONTEXTS: dict[str, tuple[str, float]] = {"hover": ("hold", 4.0), "manoeuvre": ("offboard", 8.0)}


def fault_of(name: str) -> Fault:
    """The :class:`Fault` called ``name`` (KeyError names the known ones)."""
    try:
        return FAULTS[name]
    except KeyError:
        raise KeyError(f"unknown fault {name!r}: one of {', '.join(FAULTS)}") from None
