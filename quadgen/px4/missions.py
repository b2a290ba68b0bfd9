"""The named missions of ``quadgen px4``: which phases PX4 flies, in which order, with which Offboard
window, take-off height and PX4 parameters (docs/px4_sih.md, "Missions").

Every mission starts with PX4's own take-off (``commander takeoff``) and ends on the ground,
disarmed (Land, or RTL, which lands).  The phases (executed by :class:`quadgen.px4.mission.Mission`):

- ``takeoff``: ``commander takeoff`` to the mission's height, then Hold;
- ``autotune``: PX4's attitude autotuner in Hold until it has the gains (quadgen.px4.autotune),
  which PX4 writes when it disarms after the landing and the run reads then;
- ``offboard``: the mission's window streamed as SET_POSITION_TARGET_LOCAL_NED;
- ``hold``: Hold (AUTO_LOITER) for the benchmark's hold time;
- ``link_loss``: Offboard on a fixed setpoint, then the stream stops; PX4's failsafe takes over;
- ``land``: Land until PX4 disarms; ``rtl``: Return, which flies home and lands.

The figures of a mission (quadgen.px4.cells.run_figures) come from its ``score`` part: the step
figures of a step window, the position error over the whole window of a curve, or the tracking of
PX4's own setpoint (``trajectory_setpoint``) in a phase's settled part (Hold after take-off, the
failsafe after a link loss).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from quadgen.model.params import Params
from quadgen.px4.autotune import AUTOTUNE_GAINS, AUTOTUNE_PX4_PARAMS
from quadgen.px4.faults import CONTEXTS, FAULTS
from quadgen.px4.mission import MissionConfig
from quadgen.px4.reference import ChainWindow, FigureEightWindow, OffboardWindow, StepWindow
from quadgen.sim.reference.trajectories import get_trajectory

#: Every phase a mission may have, in the only order they may come.
PHASES = ("takeoff", "autotune", "offboard", "hold", "link_loss", "land", "rtl")
#: The phases that end a mission on the ground.
ENDINGS = ("land", "rtl")


class MissionPlanError(ValueError):
    """A mission plan that cannot be flown (unknown phase, wrong order, no ending)."""


@dataclass(frozen=True)
class MissionPlan:
    """One named mission.  ``window`` names the Offboard window (``circle``: the paper's task,
    ``square``: the 6 m square of steps, ``figure8``, ``step``: one step of ``step_m`` north);
    ``takeoff_alt_m`` None flies at the task's altitude; ``score`` names where the mission's
    position figures come from (``window`` or a phase); ``px4_params`` are set for every run of it."""

    name: str
    description: str
    phases: tuple[str, ...]
    window: str | None = None
    feedforward: str = "full"
    takeoff_alt_m: float | None = None
    step_m: float = 8.0
    step_hold_s: float = 8.0
    score: str = "window"
    px4_params: dict[str, float] = field(default_factory=dict)
    #: A fault injected during the mission (quadgen.px4.faults.FAULTS) and where (CONTEXTS); after it,
    #: the harness commands nothing until PX4's failsafe has landed (or a watch time has passed).
    fault: str | None = None
    fault_context: str | None = None
    hold_s: float | None = None       # this mission's Hold time (None: the benchmark's --hold)
    #: PX4 parameters read before the take-off and after the landing, once PX4 has disarmed.
    read_params: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if (self.fault is None) != (self.fault_context is None) or (
                self.fault is not None and (self.fault not in FAULTS or self.fault_context not in CONTEXTS
                                            or CONTEXTS[self.fault_context][0] not in self.phases)):
            raise MissionPlanError(f"mission {self.name}: a fault needs a known fault and a context whose "
                                   "phase the mission has")
        order = [PHASES.index(p) for p in self.phases if p in PHASES]
        if len(order) != len(self.phases) or order != sorted(order) or len(set(order)) != len(order):
            raise MissionPlanError(f"mission {self.name}: phases {self.phases} must be distinct, in the order {PHASES}")
        if not self.phases or self.phases[0] != "takeoff" or self.phases[-1] not in ENDINGS \
                or sum(p in ENDINGS for p in self.phases) != 1:
            raise MissionPlanError(f"mission {self.name}: must start with takeoff and end with one of {ENDINGS}")
        if ("offboard" in self.phases) != (self.window is not None):
            raise MissionPlanError(f"mission {self.name}: an Offboard phase needs a window, and a window a phase")
        if self.score != "window" and self.score not in self.phases:
            raise MissionPlanError(f"mission {self.name}: scored on {self.score!r}, not one of its phases")

    @property
    def has_offboard(self) -> bool:
        return "offboard" in self.phases

    def offboard_window(self, params: Params, step_hold_s: float = 6.0) -> Any:
        """The Offboard window of this mission (None without one); ``step_hold_s``: the square's
        corners' hold time."""
        if self.window == "circle":
            return OffboardWindow.from_trajectory(get_trajectory("paper", params.trajectory))
        if self.window == "square":
            return StepWindow.square(hold_s=step_hold_s)
        if self.window == "figure8":
            return FigureEightWindow()
        if self.window == "step":
            return StepWindow(((self.step_m, 0.0, 0.0),), hold_s=self.step_hold_s)
        if self.window == "ident":
            return identification_window()
        return None

    def takeoff_alt(self, params: Params) -> float:
        return self.takeoff_alt_m if self.takeoff_alt_m is not None else params.trajectory.altitude_m

    def mission_config(self, params: Params, hold_s: float, speed: float, instance: int,
                       feedforward: str | None = None) -> MissionConfig:
        """The harness's MissionConfig of this mission (``hold_s``: the benchmark's, unless the mission
        has its own; ``feedforward``: the benchmark's choice, else the mission's)."""
        fault = dict(fault=FAULTS[self.fault], fault_phase=CONTEXTS[self.fault_context][0],
                     fault_after_s=CONTEXTS[self.fault_context][1]) if self.fault and self.fault_context else {}
        return MissionConfig(takeoff_alt_m=self.takeoff_alt(params), hold_s=self.hold_s or hold_s, speed=speed,
                             instance=instance, feedforward=feedforward or self.feedforward,
                             read_params=self.read_params, **fault)


_FULL = ("takeoff", "offboard", "hold", "link_loss", "land")
#: SDLOG_PROFILE of the identification flight: default set (1), system identification (8: the
#: IMU, rates and motor commands at full rate), high rate (16).
SDLOG_PROFILE_IDENT = 1 | 8 | 16


def identification_window() -> ChainWindow:
    """The identification flight's Offboard part (docs/px4_sih.md, "The identification flight"):
    position steps of 2 m along x, then y with a yaw step of 0.8 rad, a climb of 1.5 m with a yaw
    step back through zero, back down and home, 4 s each (thrust, roll, pitch and yaw excited one
    after the other), then two laps of a 2 m circle in 6 s each (2.1 m/s, 2.2 m/s^2: sustained tilt
    and thrust changes) with feed-forward."""
    steps = StepWindow(((2.0, 0.0, 0.0), (2.0, 2.0, 0.0), (0.0, 2.0, -1.5), (0.0, 0.0, -1.5), (0.0, 0.0, 0.0)),
                       hold_s=4.0, lead_s=3.0, yaws=(0.0, 0.8, -0.8, 0.0, 0.0))
    circle = FigureEightWindow(amplitude_m=2.0, period_s=6.0, laps=2, ramp_s=2.0, lead_s=1.0, tail_s=2.0,
                               shape="circle")
    return ChainWindow((steps, circle))
#: RTL home at the height it flies (no climb to PX4's default 60 m), land from there at once.
_RTL_PARAMS = {"RTL_RETURN_ALT": 10.0, "RTL_DESCEND_ALT": 10.0, "RTL_LAND_DELAY": 0.0, "RTL_TYPE": 0}

MISSIONS: dict[str, MissionPlan] = {p.name: p for p in (
    MissionPlan("circle", "the paper's hover-circle-hover with velocity and acceleration feed-forward, "
                "then Hold, an Offboard link loss and Land", _FULL, window="circle"),
    MissionPlan("square", "the 6 m square of Offboard position steps (position only), then Hold, an "
                "Offboard link loss and Land", _FULL, window="square", feedforward="none"),
    MissionPlan("figure8", "a 6 x 3 m figure-eight, 8 s a lap, two laps, with feed-forward, then Hold, "
                "an Offboard link loss and Land", _FULL, window="figure8"),
    MissionPlan("takeoff_land", "take-off, Hold, Land: PX4's own setpoints only",
                ("takeoff", "hold", "land"), score="hold"),
    MissionPlan("step_rtl", "take-off to 10 m, an 8 m Offboard position step held 8 s, then RTL (lands)",
                ("takeoff", "offboard", "rtl"), window="step", feedforward="none", takeoff_alt_m=10.0,
                px4_params=_RTL_PARAMS),
    MissionPlan("ident", "the identification flight for `quadgen identify`: 2 m steps in x, y and z with "
                "yaw steps, then a 2 m circle, logged at the control rate (SDLOG_PROFILE 25), Hold, Land",
                ("takeoff", "offboard", "hold", "land"), window="ident",
                px4_params={"SDLOG_PROFILE": SDLOG_PROFILE_IDENT}),
    MissionPlan("autotune", "take-off to 5 m, PX4's mc_autotune_attitude_control in Hold (roll, pitch, yaw), "
                "Land; the gains PX4 writes on disarm are read and written as a .params file for --controller "
                "stock_autotune", ("takeoff", "autotune", "land"), takeoff_alt_m=5.0, score="autotune",
                px4_params=dict(AUTOTUNE_PX4_PARAMS), read_params=AUTOTUNE_GAINS),
    MissionPlan("link_loss", "take-off, Offboard on a fixed setpoint, the stream stops (PX4's failsafe: "
                "Hold), Land", ("takeoff", "link_loss", "land"), score="link_loss"),
)}
#: Hold time of a fault mission in hover: the fault 4 s in, then PX4's failsafe has the rest.
FAULT_HOLD_S = 30.0


def fault_mission(fault: str, context: str) -> MissionPlan:
    """``fault_<fault>_<context>``: take-off to 5 m, then Hold (hover) or the paper's circle in Offboard
    (manoeuvre) with the fault injected in it (quadgen.px4.faults)."""
    f = FAULTS[fault]
    phase, after = CONTEXTS[context]
    where = "in Hold" if phase == "hold" else "while tracking the paper's circle in Offboard"
    phases = ("takeoff", "hold", "land") if phase == "hold" else ("takeoff", "offboard", "land")
    return MissionPlan(f"fault_{fault}_{context}", f"{f.description}; {after:g} s {where}; PX4's failsafe lands",
                       phases, window="circle" if phase == "offboard" else None, takeoff_alt_m=5.0,
                       score="hold" if phase == "hold" else "window", px4_params=dict(f.px4_params), fault=fault,
                       fault_context=context, hold_s=FAULT_HOLD_S if phase == "hold" else None)


MISSIONS.update({m.name: m for m in (fault_mission(f, c) for f in FAULTS for c in CONTEXTS)})


def get_mission(name: str) -> MissionPlan:
    try:
        return MISSIONS[name]
    except KeyError:
        raise MissionPlanError(f"unknown mission {name!r}: one of {', '.join(MISSIONS)}") from None
