"""Plausibility envelope of the controller's inputs (docs/controller.md, "Input validity").

One rule for every input of the generated controller and the autopilot's actor: a value is *valid*
when it is finite and its magnitude is at most the bound of its quantity below.  An invalid
measurement is replaced (controller_step) and flagged ``bad_input``; the actor is not run on it.
A NaN reference element is not invalid: it means "not controlled" (PX4 trajectory_setpoint); a
finite reference beyond its bound is invalid and flagged.

Bounds are physical, derived from what the vehicle and its sensors can produce, with margin:

- position 1e5 m: float32 resolves 8 mm there, the last scale at which a 1 cm position loop works;
- velocity 100 m/s: above any multicopter's speed (the model's thrust-to-weight of 2.9 with the
  smallest drag of the scenarios gives no physical bound; GNSS receivers report to 500 m/s);
- Euler angles 1e3 rad: the simulator's integrated (unwrapped) angles stay well below it;
  PX4 reports roll and yaw in [-pi, pi], pitch in [-pi/2, pi/2];
- body rates 40 rad/s: above the +-2000 deg/s (34.9 rad/s) full scale of the MEMS gyros PX4 flies,
  so every real sample passes and a 1e3 rad/s glitch does not;
- reference acceleration 100 m/s^2 (10 g), reference velocity 100 m/s, reference yaw 1e3 rad.
"""

from __future__ import annotations

from typing import Final

from quadgen.model import layout

POSITION_MAX_M: Final[float] = 1.0e5
VELOCITY_MAX_MPS: Final[float] = 100.0
ANGLE_MAX_RAD: Final[float] = 1.0e3
RATE_MAX_RPS: Final[float] = 40.0
ACCELERATION_MAX_MPS2: Final[float] = 100.0

#: Bound of each measured state element (layout.STATE order).
STATE_BOUND: Final[tuple[float, ...]] = (
    (POSITION_MAX_M,) * 3 + (VELOCITY_MAX_MPS,) * 3 + (ANGLE_MAX_RAD,) * 3 + (RATE_MAX_RPS,) * 3
)
#: Bound of each reference element (layout.REF order).
REF_BOUND: Final[tuple[float, ...]] = (
    (POSITION_MAX_M,) * 3 + (ANGLE_MAX_RAD,) + (VELOCITY_MAX_MPS,) * 3 + (ACCELERATION_MAX_MPS2,) * 3
)
#: Bound of the controller's filter states (rate errors, rad/s or m/s): far above any real value.
CTRL_BOUND: Final[float] = 1.0e6

assert len(STATE_BOUND) == layout.N_STATE and len(REF_BOUND) == layout.N_REF
