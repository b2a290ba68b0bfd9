"""The scripted PX4 mission over MAVLink (pymavlink), on loopback to one SITL instance: the phases
of a named mission (:mod:`quadgen.px4.missions`), in order:

- ``takeoff`` by PX4 itself: the pxh command ``commander takeoff`` (NAV_TAKEOFF, then arm) to
  MIS_TAKEOFF_ALT; PX4 switches to Hold (AUTO_LOITER) when it is there;
- ``autotune``: PX4's attitude autotuner run in Hold (quadgen.px4.autotune);
- ``offboard``: the mission's window (:mod:`quadgen.px4.reference`) streamed as
  SET_POSITION_TARGET_LOCAL_NED (position, velocity and acceleration feed-forward, yaw; NED) at
  ``stream_hz`` (>= 50 Hz), starting 1.5 s before the switch as PX4 requires;
- ``hold``: Hold (AUTO_LOITER) for ``hold_s``;
- ``link_loss``: back to Offboard on a fixed hover setpoint, then the stream stops; PX4's
  failsafe (COM_OF_LOSS_T, COM_OBL_RC_ACT) must take over and fly on;
- ``land``: Land (AUTO_LAND) until PX4 disarms on the ground; ``rtl``: Return (AUTO_RTL), which
  flies home and lands, until PX4 disarms.

Every phase is recorded with PX4's boot time (s, the clock of the ULog) so that the ULog analysis
can take its windows; a phase that fails ends the mission with Land if the vehicle is still armed.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from quadgen.deploy.offboard import TYPE_MASKS
from quadgen.px4.autotune import AUTOTUNE_TIMEOUT_S, CONVERGED_PROGRESS, stage
from quadgen.px4.process import Px4Process, raise_priority
from quadgen.px4.reference import OffboardWindow, Setpoint

# PX4 custom modes (px4_custom_mode.h): main mode, sub mode.
OFFBOARD = ("OFFBOARD", 6, 0)
LOITER = ("LOITER", 4, 3)
LAND = ("LAND", 4, 6)
RTL = ("RTL", 4, 5)
LANDED_STATES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}


#: The phases of the paper's circle mission (quadgen.px4.missions has them all).
CIRCLE_PHASES = ("takeoff", "offboard", "hold", "link_loss", "land")


#: PX4 time after the disarm before the parameters are read (the autotuner writes its gains on disarm).
PARAMS_AFTER_DISARM_S = 2.0

#: After a phase that a fault did not end: seconds more to see whether PX4 reacts before the harness lands.
FAULT_GRACE_S = 12.0


class MissionError(RuntimeError):
    """The harness could not talk to PX4 (no heartbeat, port busy, PX4 died)."""


@dataclass
class MissionConfig:
    """Timings of the mission (s of PX4 time) and limits of its checks."""

    takeoff_alt_m: float = 2.0
    stream_hz: float = 60.0            # Offboard setpoint rate (PX4 needs >= 2 Hz; the benchmark asks >= 50)
    feedforward: str = "full"          # what the circle's setpoints carry: full (velocity + acceleration),
    #                                    velocity, or none (position only, as quadgen's reference today)
    hold_s: float = 6.0
    link_loss_hover_s: float = 3.0     # Offboard on a fixed setpoint before the stream stops
    link_loss_watch_s: float = 12.0    # observed after the stream stops (failsafe delay + action)
    land_timeout_s: float = 60.0
    speed: float = 1.0                 # PX4_SIM_SPEED_FACTOR
    instance: int = 0
    #: SIH parameters set in flight: (s after the take-off reached its height, name, value), in time
    #: order (quadgen.px4.changes.merged_schedule).
    param_schedule: tuple[tuple[float, str, float], ...] = ()
    #: A fault (quadgen.px4.faults.Fault) injected ``fault_after_s`` into the phase ``fault_phase``;
    #: after it the harness commands nothing for up to ``fault_watch_s`` while PX4's failsafe acts.
    fault: Any = None
    fault_phase: str | None = None
    fault_after_s: float = 4.0
    fault_watch_s: float = 90.0
    #: PX4 parameters read over MAVLink (PARAM_REQUEST_READ) before the take-off and after the landing.
    read_params: tuple[str, ...] = ()


@dataclass
class Link:
    """MAVLink state of the vehicle as seen by the ground side."""

    mav: Any
    mavlink: Any
    mavutil: Any
    sysid: int | None = None
    t_boot: float = 0.0               # latest PX4 boot time seen (s)
    t_wall: float = 0.0               # wall clock when it was seen
    pos: tuple[float, float, float] | None = None
    armed: bool = False
    mode: str | None = None
    landed: int | None = None
    home_z: float | None = None      # HOME_POSITION z (local NED): PX4 sets home where it arms
    home_xy: tuple[float, float] | None = None
    acks: dict[int, int] = field(default_factory=dict)
    ack_progress: dict[int, int] = field(default_factory=dict)   # COMMAND_ACK progress (IN_PROGRESS answers)
    statustext: list[dict] = field(default_factory=list)
    modes: list[dict] = field(default_factory=list)
    armings: list[dict] = field(default_factory=list)
    param_values: dict[str, float] = field(default_factory=dict)   # PARAM_VALUE echoes, by name

    @classmethod
    def open(cls, instance: int) -> Link:
        from pymavlink import mavutil

        port = 14540 + instance
        try:
            conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        except OSError as exc:
            raise MissionError(f"cannot listen on udp 127.0.0.1:{port} ({exc}): another MAVLink client?") from None
        return cls(conn, mavutil.mavlink, mavutil)

    def close(self) -> None:
        self.mav.close()

    def now(self, speed: float) -> float:
        """PX4 boot time now (s): the latest stamped message plus the wall time since, at most 0.1 s on."""
        return self.t_boot + min(0.1, (time.monotonic() - self.t_wall) * speed)

    def handle(self, msg: Any) -> None:
        typ = msg.get_type()
        if typ == "BAD_DATA":
            return
        if self.sysid is None and typ == "HEARTBEAT" and msg.get_srcComponent() == 1 \
                and msg.type != self.mavlink.MAV_TYPE_GCS:
            self.sysid = msg.get_srcSystem()
        if msg.get_srcSystem() != self.sysid:
            return
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and tb / 1000.0 >= self.t_boot:
            self.t_boot, self.t_wall = tb / 1000.0, time.monotonic()
        if typ == "LOCAL_POSITION_NED":
            self.pos = (msg.x, msg.y, msg.z)
        elif typ == "HEARTBEAT" and msg.get_srcComponent() == 1:
            armed = bool(msg.base_mode & self.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = self.mavutil.mode_string_v10(msg)
            if armed != self.armed:
                self.armings.append({"t": round(self.t_boot, 2), "armed": armed, "mode": mode})
                self.armed = armed
            if mode != self.mode:
                self.modes.append({"t": round(self.t_boot, 2), "mode": mode, "armed": armed})
                self.mode = mode
        elif typ == "HOME_POSITION":
            self.home_z, self.home_xy = msg.z, (msg.x, msg.y)
        elif typ == "EXTENDED_SYS_STATE":
            self.landed = msg.landed_state
        elif typ == "STATUSTEXT":
            self.statustext.append({"t": round(self.t_boot, 2), "severity": msg.severity, "text": msg.text})
        elif typ == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
            self.ack_progress[msg.command] = getattr(msg, "progress", None)
        elif typ == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
            self.param_values[name.rstrip("\x00")] = msg.param_value

    def pump(self, wait_s: float = 0.002) -> None:
        msg = self.mav.recv_match(blocking=True, timeout=wait_s)
        while msg is not None:
            self.handle(msg)
            msg = self.mav.recv_match(blocking=False)

    def send_setpoint(self, sp: Setpoint, feedforward: str = "full") -> None:
        self.mav.mav.set_position_target_local_ned_send(
            int(self.t_boot * 1000) & 0xFFFFFFFF, self.sysid, 1, self.mavlink.MAV_FRAME_LOCAL_NED,
            TYPE_MASKS[feedforward], *sp.position, *sp.velocity, *sp.acceleration, sp.yaw, 0.0)

    def heartbeat(self) -> None:
        """HEARTBEAT as a ground station (PX4 counts the data link as up while these arrive)."""
        self.mav.mav.heartbeat_send(self.mavlink.MAV_TYPE_GCS, self.mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                    self.mavlink.MAV_STATE_ACTIVE)

    def param_request(self, name: str) -> None:
        """PARAM_REQUEST_READ by name (PX4 answers with PARAM_VALUE, the float at full precision)."""
        self.mav.mav.param_request_read_send(self.sysid, 1, name.encode("ascii"), -1)

    def param_set(self, name: str, value: float) -> None:
        """PARAM_SET of a float parameter (PX4 answers with PARAM_VALUE)."""
        self.mav.mav.param_set_send(self.sysid, 1, name.encode("ascii"), float(value),
                                    self.mavlink.MAV_PARAM_TYPE_REAL32)

    def command(self, cmd: int, params: list[float]) -> None:
        self.acks.pop(cmd, None)
        self.ack_progress.pop(cmd, None)
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.mav.command_long_send(self.sysid, 1, cmd, 0, *p)


class Mission:
    """Fly the scripted mission on a booted PX4; :meth:`fly` returns the timeline of the phases."""

    def __init__(self, px4: Px4Process, window: OffboardWindow | None, cfg: MissionConfig,
                 say: Callable[[str], None] = print, phases: tuple[str, ...] = CIRCLE_PHASES) -> None:
        self.px4, self.window, self.cfg, self.say, self.phases = px4, window, cfg, say, phases
        self.link = Link.open(cfg.instance)
        self.stream: Callable[[float], Setpoint] | None = None
        self.feedforward = "full"        # of the stream now; the circle's is cfg.feedforward
        self.sent: list[float] = []      # PX4 times of the setpoints sent
        self._next_send = 0.0
        self.z_ground: float | None = None
        self._schedule = list(cfg.param_schedule)
        self._t_changes: float | None = None   # PX4 time the schedule counts from (take-off reached)
        self.changes_sent: list[dict[str, Any]] = []
        self.phase: str | None = None           # the phase flying now, and since when (PX4 time)
        self._phase_t0 = 0.0
        self.fault_rec: dict[str, Any] | None = None
        self._link_cut = False                  # a data-link fault: nothing is sent from then on
        self._next_heartbeat = 0.0
        self._fault_thread: threading.Thread | None = None

    # -- low-level waiting --------------------------------------------------------------------------
    def t(self) -> float:
        return self.link.now(self.cfg.speed)

    def pump(self) -> None:
        self.link.pump()
        now = time.monotonic()
        if self._link_cut:
            self.stream = None
        elif getattr(self.cfg.fault, "gcs_heartbeat", False) and self.link.sysid is not None \
                and now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0 / self.cfg.speed        # 1 Hz of PX4 time, as a GCS
            self.link.heartbeat()
        self._maybe_inject()
        if self.stream is not None and now >= self._next_send and self.link.sysid is not None:
            period = 1.0 / (self.cfg.stream_hz * self.cfg.speed)
            # A fixed grid (not "now + period"), so that late sends do not lower the mean rate.
            self._next_send = max(self._next_send + period, now - period)
            t = self.t()
            self.link.send_setpoint(self.stream(t), self.feedforward)
            self.sent.append(t)
        if self._t_changes is not None and self.link.sysid is not None:
            while self._schedule and self.t() - self._t_changes >= self._schedule[0][0]:
                at, name, value = self._schedule.pop(0)
                self.link.param_set(name, value)
                self.changes_sent.append({"t": round(self.t(), 3), "at_s": round(at, 3), "name": name,
                                          "value": round(value, 6)})
        if not self.px4.alive():
            raise MissionError(f"PX4 exited (rc={self.px4.proc.returncode}) during the mission")

    def wait(self, cond: Callable[[], bool], sim_s: float) -> bool:
        """Pump until ``cond()`` or ``sim_s`` of PX4 time (a wall-clock guard against a stalled clock)."""
        t_end = self.t() + sim_s
        wall_end = time.monotonic() + 3.0 * sim_s / self.cfg.speed + 10.0
        while True:
            self.pump()
            if cond():
                return True
            if self.t() >= t_end or time.monotonic() > wall_end:
                return False

    def sleep(self, sim_s: float) -> None:
        self.wait(lambda: False, sim_s)

    # -- faults (quadgen.px4.faults) ----------------------------------------------------------------
    def _maybe_inject(self) -> None:
        """Inject the configured fault once its phase has run ``fault_after_s``."""
        f = self.cfg.fault
        if f is None or self.fault_rec is not None or self.phase != self.cfg.fault_phase \
                or self.t() - self._phase_t0 < self.cfg.fault_after_s:
            return
        self.fault_rec = {"fault": f.name, "phase": self.phase, "t": round(self.t(), 3), "mode_before": self.link.mode,
                          "commands": list(f.commands)}
        self.say(f"fault {f.name} injected in {self.phase} at t = {self.t():.1f} s")
        if f.cut_link:
            self._link_cut = True
            self.stream = None
        if f.commands:     # the pxh client blocks: run it beside the pump, which keeps streaming
            out = self.fault_rec.setdefault("outputs", [])
            self._fault_thread = threading.Thread(
                target=lambda: out.extend(self.px4.pxh(c, strict=False) for c in f.commands), daemon=True)
            self._fault_thread.start()

    def _fault_watch(self, ph: dict) -> None:
        """After a fault: command nothing while PX4's failsafe acts, until it disarms (or the watch
        time passes); record the modes it went through."""
        lk, rec = self.link, self.fault_rec or {}
        ph["fault"] = rec
        before = rec.get("mode_before")
        reacted = lambda: lk.mode != before or not lk.armed  # noqa: E731
        if not self._link_cut and not reacted():
            # the phase ended without a failsafe: hold where it is a while longer (still streaming in
            # Offboard, so the end of the stream is not taken for the fault's failsafe)
            hold = self.hold_point()
            self.stream = (lambda t: hold) if before == "OFFBOARD" else None
            if not self.wait(reacted, FAULT_GRACE_S):
                rec.update(t_end=round(self.t(), 3), disarmed_by_px4=False, modes_after=[],
                           landed_state=LANDED_STATES.get(lk.landed, lk.landed))
                self.say(f"no failsafe {FAULT_GRACE_S:g} s after the phase: Land")
                self.stream = None
                return
        self.stream = None
        landed = self.wait(lambda: not lk.armed, self.cfg.fault_watch_s)
        if self._fault_thread is not None:
            self._fault_thread.join(timeout=10.0)
        t_f = rec.get("t", 0.0)
        rec.update(t_end=round(self.t(), 3), disarmed_by_px4=landed,
                   modes_after=[m["mode"] for m in lk.modes if m["t"] >= t_f - 0.05 and m["armed"]],
                   landed_state=LANDED_STATES.get(lk.landed, lk.landed))
        self.say(f"after the fault PX4 flew {' -> '.join(rec['modes_after']) or 'on'}"
                 f"{', landed and disarmed' if landed else ', still armed: Land'}")
        if not landed:
            self._link_cut = False           # the harness takes the vehicle back down

    def height(self) -> float | None:
        if self.link.pos is None or self.z_ground is None:
            return None
        return self.z_ground - self.link.pos[2]

    def set_mode(self, mode: tuple[str, int, int], timeout_s: float = 6.0) -> bool:
        name, main, sub = mode
        lk = self.link
        for _ in range(3):
            lk.command(lk.mavlink.MAV_CMD_DO_SET_MODE, [lk.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub])
            accepted = lambda: lk.acks.get(lk.mavlink.MAV_CMD_DO_SET_MODE) is not None  # noqa: E731
            self.wait(accepted, 1.5)
            if lk.acks.get(lk.mavlink.MAV_CMD_DO_SET_MODE) == lk.mavlink.MAV_RESULT_ACCEPTED:
                break
        ok = self.wait(lambda: lk.mode == name, timeout_s)
        self.say(f"mode {name}: {'ok' if ok else 'NOT entered (mode ' + str(lk.mode) + ')'}")
        return ok

    def hold_point(self) -> Setpoint:
        p = self.link.pos or (0.0, 0.0, 0.0)
        return Setpoint((p[0], p[1], p[2]), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)

    # -- the mission --------------------------------------------------------------------------------
    def fly(self) -> dict[str, Any]:
        cfg, lk = self.cfg, self.link
        out: dict[str, Any] = {"phases": {}}
        ph = out["phases"]
        out["harness_nice"] = raise_priority()
        try:
            self._connect(out)
            if cfg.read_params:
                out["params_before"] = self.read_params(cfg.read_params)
            t_first, wall_first = self.t(), time.monotonic()
            steps = {"takeoff": self._takeoff, "autotune": self._autotune, "offboard": self._offboard,
                     "hold": self._hold, "link_loss": self._link_loss, "rtl": self._rtl}
            ok = True
            for phase in self.phases:
                if phase == "land" or not ok or self.fault_rec is not None:
                    break
                if phase == "hold" and cfg.hold_s <= 0:
                    continue
                self.phase, self._phase_t0 = phase, self.t()
                ok = steps[phase](ph)
            self.phase = None
            if self.fault_rec is not None:
                self._fault_watch(ph)
            if lk.armed:
                self._land(ph)          # the mission's ending, or the way down after a failed phase
            self.sleep(1.0)
            if cfg.read_params:         # what PX4 wrote on disarm (the autotune's gains)
                self.sleep(PARAMS_AFTER_DISARM_S)
                out["params_after"] = self.read_params(cfg.read_params)
            # PX4 seconds per wall second from take-off on (lockstep: below the speed factor when the
            # machine cannot keep up).
            out["achieved_speed"] = round((self.t() - t_first) / max(1e-6, time.monotonic() - wall_first), 2)
        finally:
            last = {c["name"]: c["value"] for c in self.changes_sent}
            # PX4's echo (PARAM_VALUE) of the last value of each parameter set in flight
            echoed = {k: k in lk.param_values and math.isclose(lk.param_values[k], v, rel_tol=1e-5, abs_tol=1e-7)
                      for k, v in last.items()}
            out.update(param_changes_echoed=echoed)
            out.update(modes=lk.modes, armings=lk.armings, statustext=lk.statustext[:80],
                       home_z=self.z_ground, t_end=round(self.t(), 3), param_changes=self.changes_sent,
                       param_changes_unsent=len(self._schedule))
            lk.close()
        return out

    def read_params(self, names: tuple[str, ...]) -> dict[str, float]:
        """The values of ``names`` as PX4 has them now (a name PX4 does not answer is left out)."""
        lk = self.link
        for name in names:
            lk.param_values.pop(name, None)
        for _ in range(3):
            for name in (n for n in names if n not in lk.param_values):
                lk.param_request(name)
            self.wait(lambda: all(n in lk.param_values for n in names), 2.0)
        return {n: lk.param_values[n] for n in names if n in lk.param_values}

    def _stream_max_gap(self) -> float | None:
        """Longest interval between two setpoints sent since the stream of the window started (PX4 time)."""
        s = self.sent
        return round(max(b - a for a, b in zip(s, s[1:], strict=False)), 3) if len(s) > 1 else None

    def _stream_rate(self) -> float | None:
        """Mean rate of the setpoints sent since the stream of the window started (PX4 time)."""
        s = self.sent
        if len(s) < 3 or s[-1] <= s[0]:
            return None
        return round((len(s) - 1) / (s[-1] - s[0]), 1)

    def _connect(self, out: dict) -> None:
        lk = self.link
        self.say(f"waiting for PX4's heartbeat on udp 127.0.0.1:{14540 + self.cfg.instance}")
        if not self.wait(lambda: lk.sysid is not None, 60.0):
            raise MissionError("no heartbeat from PX4 within 60 s")
        for msg_id, hz in ((32, 50), (30, 50), (245, 10)):   # LOCAL_POSITION_NED, ATTITUDE, EXTENDED_SYS_STATE
            lk.command(lk.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id, 1e6 / hz])
            self.pump()
        ready = self.wait(lambda: "Ready for takeoff" in self.px4.console() and lk.pos is not None, 120.0)
        out["ready_for_takeoff"] = ready
        self.sleep(2.0)

    def _takeoff(self, ph: dict) -> bool:
        lk, alt = self.link, self.cfg.takeoff_alt_m
        rec: dict[str, Any] = {"t_start": round(self.t(), 3)}
        ph["takeoff"] = rec
        rec["command"] = self.px4.pxh("commander takeoff", strict=False)
        rec["armed"] = self.wait(lambda: lk.armed, 10.0)
        if rec["armed"]:
            # Heights from here on are above home (PX4's take-off altitude is, too): the estimate's z
            # on the ground drifts (SIH's barometer) before arming.
            lk.home_z = None
            lk.command(lk.mavlink.MAV_CMD_REQUEST_MESSAGE, [242])          # HOME_POSITION
            got = self.wait(lambda: lk.home_z is not None, 2.0)
            self.z_ground = lk.home_z if got else lk.pos[2]
            rec["home_z"] = round(self.z_ground, 3)
        best = [0.0]

        def up() -> bool:
            h = self.height()
            best[0] = max(best[0], h or 0.0)
            return h is not None and h > alt - 0.3 and lk.mode == "LOITER"
        rec["reached"] = rec["armed"] and self.wait(lambda: up() or not lk.armed, 40.0) and lk.armed
        rec["max_height_m"] = round(best[0], 3)
        rec["t_end"] = round(self.t(), 3)
        rec["ok"] = bool(rec["reached"])
        if rec["ok"]:
            self._t_changes = rec["t_end"]   # the in-flight changes count from here
            self.sleep(3.0)              # settle in Hold before Offboard
        self.say(f"take-off: {'ok' if rec['ok'] else 'FAILED'} (max height {best[0]:.2f} m)")
        return rec["ok"]

    def _autotune(self, ph: dict) -> bool:
        """PX4's attitude autotuner in Hold (quadgen.px4.autotune): DO_AUTOTUNE_ENABLE every second of
        PX4 time, as QGroundControl sends it, until PX4 answers that the gains are computed and
        verified, that it failed, or :data:`AUTOTUNE_TIMEOUT_S` passed; each stage PX4 reported, with
        its time.  No setpoints are sent: PX4's Hold keeps the vehicle in place."""
        lk = self.link
        cmd = lk.mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE
        rec: dict[str, Any] = {"t_start": round(self.t(), 3), "stages": []}
        ph["autotune"] = rec
        outcome = "timeout"
        while self.t() - rec["t_start"] < AUTOTUNE_TIMEOUT_S:
            lk.command(cmd, [1.0, 0.0])            # enable, all axes
            self.wait(lambda: cmd in lk.acks, 1.0)
            result, progress = lk.acks.get(cmd), lk.ack_progress.get(cmd)
            if result is not None and (not rec["stages"] or rec["stages"][-1]["stage"] != stage(progress)):
                rec["stages"].append({"t": round(self.t(), 3), "stage": stage(progress)})
            if result == lk.mavlink.MAV_RESULT_FAILED:
                outcome = "failed"
            elif result == lk.mavlink.MAV_RESULT_UNSUPPORTED:
                outcome = "unsupported"
            elif result == lk.mavlink.MAV_RESULT_ACCEPTED or (progress or 0) >= CONVERGED_PROGRESS:
                outcome = "converged"
            elif not lk.armed or lk.mode != "LOITER":
                outcome = f"left Hold ({lk.mode}, {'armed' if lk.armed else 'disarmed'})"
            if outcome != "timeout":
                break
            self.sleep(1.0)
        # the stage it failed in: the last one reached before the failure
        reached = [s["stage"] for s in rec["stages"] if s["stage"] not in ("init", "none")]
        rec.update(t_end=round(self.t(), 3), outcome=outcome, last_stage=reached[-1] if reached else None,
                   ok=outcome == "converged")
        self.say(f"autotune: {outcome} after {rec['t_end'] - rec['t_start']:.0f} s"
                 + (f" (last stage {rec['last_stage']})" if outcome != "converged" else ""))
        return rec["ok"]

    def _offboard(self, ph: dict) -> bool:
        lk, win = self.link, self.window
        anchor = lk.pos                   # the window starts where the take-off left the vehicle
        rec: dict[str, Any] = {"anchor_ned": [round(v, 4) for v in anchor], "window_s": round(win.duration, 3)}
        ph["offboard"] = rec
        t0 = [math.inf]
        self.stream = lambda t: win.setpoint(max(0.0, t - t0[0]), anchor)
        self.feedforward = self.cfg.feedforward
        self.sent.clear()
        self.sleep(1.5)
        if not self.set_mode(OFFBOARD):
            rec.update(ok=False, why=f"Offboard refused (mode {lk.mode})")
            self.stream = None
            return False
        t0[0] = self.t()
        rec["t_start"] = round(t0[0], 3)
        completed, why = True, ""
        while self.t() - t0[0] < win.duration:
            self.wait(lambda: lk.mode != "OFFBOARD" or not lk.armed, 0.5)
            if not lk.armed:
                completed, why = False, "disarmed"
                break
            if lk.mode != "OFFBOARD":
                completed, why = False, f"left Offboard: {lk.mode}"
                break
        rec.update(t_end=round(self.t(), 3), ok=completed, stream_hz=self._stream_rate(),
                   stream_max_gap_s=self._stream_max_gap(), feedforward=self.feedforward)
        self.feedforward = "full"
        if why:
            rec["why"] = why
        self.say(f"Offboard window: {'completed' if completed else 'ABORTED: ' + why}")
        return completed

    def _hold(self, ph: dict) -> bool:
        lk = self.link
        ok = self.set_mode(LOITER)
        self.stream = None
        rec: dict[str, Any] = {"t_start": round(self.t(), 3), "entered": ok}
        ph["hold"] = rec
        self.sleep(2.0)
        ref = lk.pos
        drift = [0.0]

        def watch() -> bool:
            if lk.pos and ref:
                drift[0] = max(drift[0], math.dist(ref, lk.pos))
            return not lk.armed or lk.mode != "LOITER"
        left = self.wait(watch, max(0.0, self.cfg.hold_s - 2.0))
        rec.update(t_end=round(self.t(), 3), drift_m=round(drift[0], 3), ok=ok and not left and lk.armed)
        return rec["ok"]

    def _link_loss(self, ph: dict) -> bool:
        lk, cfg = self.link, self.cfg
        hold = self.hold_point()
        rec: dict[str, Any] = {"hover_ned": [round(v, 3) for v in hold.position]}
        ph["link_loss"] = rec
        self.stream = lambda t: hold
        self.sleep(1.5)
        rec["offboard_entered"] = self.set_mode(OFFBOARD)
        rec["t_start"] = round(self.t(), 3)
        if not rec["offboard_entered"]:
            self.stream = None
            rec["ok"] = False
            return False
        self.sleep(cfg.link_loss_hover_s)
        self.stream = None
        rec["t_loss"] = round(self.t(), 3)
        self.say("Offboard stream stopped (link loss)")
        h0 = self.height()
        reacted = self.wait(lambda: lk.mode != "OFFBOARD" or not lk.armed, cfg.link_loss_watch_s)
        rec["mode_after"] = lk.mode
        rec["t_reaction"] = round(self.t(), 3) if reacted else None
        lowest = [h0 or 0.0]

        def watch() -> bool:
            h = self.height()
            if h is not None:
                lowest[0] = min(lowest[0], h)
            return not lk.armed
        self.wait(watch, cfg.link_loss_watch_s)
        rec.update(t_end=round(self.t(), 3), mode_end=lk.mode, armed_end=lk.armed,
                   min_height_m=round(lowest[0], 3), height_at_loss_m=None if h0 is None else round(h0, 3))
        rec["ok"] = bool(reacted and lk.armed and lk.mode != "OFFBOARD" and lowest[0] > 0.5)
        self.say(f"link loss: PX4 went to {lk.mode} ({'ok' if rec['ok'] else 'NOT ok'})")
        return rec["ok"]

    def _land(self, ph: dict) -> None:
        """Land until PX4 disarms (also when Land is already the failsafe's mode)."""
        self._to_ground(ph, "land", LAND, self.cfg.land_timeout_s, need_mode=False)

    def _rtl(self, ph: dict) -> bool:
        """Return: PX4 flies home at RTL_RETURN_ALT and lands there; done when it disarms on the ground."""
        return self._to_ground(ph, "rtl", RTL, self.cfg.land_timeout_s + 30.0, need_mode=True)

    def _to_ground(self, ph: dict, key: str, mode: tuple[str, int, int], timeout_s: float, need_mode: bool) -> bool:
        """Switch to ``mode`` and wait until PX4 disarms (not at all when ``need_mode`` and the mode was
        refused); ok when disarmed on the ground by PX4's land detector (the estimate's height above
        home drifts by decimetres)."""
        lk = self.link
        self.stream = None
        rec: dict[str, Any] = {"t_start": round(self.t(), 3)}
        ph[key] = rec
        rec["entered"] = self.set_mode(mode)
        rec["disarmed"] = (rec["entered"] or not need_mode) and self.wait(lambda: not lk.armed, timeout_s)
        h = self.height()
        rec.update(t_end=round(self.t(), 3), height_m=None if h is None else round(h, 3),
                   landed_state=LANDED_STATES.get(lk.landed, lk.landed),
                   home_distance_m=None if lk.pos is None or lk.home_xy is None
                   else round(math.dist(lk.home_xy, lk.pos[:2]), 3))
        rec["ok"] = bool(rec["disarmed"] and (lk.landed == 1 or (h is not None and h < 0.3)))
        self.say(f"{mode[0]}: {'landed and disarmed' if rec['ok'] else 'NOT landed/disarmed'}")
        return rec["ok"]
