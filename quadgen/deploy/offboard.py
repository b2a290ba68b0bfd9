"""The Offboard setpoint convention shared by the PX4 harness (quadgen/px4/mission.py, which streams it
over MAVLink) and ``quadgen sitl`` (quadgen/deploy/sitl_setpoints.py, which feeds the same stream to the
flight-mode unit): which fields of SET_POSITION_TARGET_LOCAL_NED each feed-forward choice sends."""

from __future__ import annotations

#: type_mask of SET_POSITION_TARGET_LOCAL_NED by feed-forward: bits set = ignored (0-2 position,
#: 3-5 velocity, 6-8 acceleration, 10 yaw, 11 yaw rate); yaw rate is never sent.
TYPE_MASKS = {"full": 0b0000_1000_0000_0000, "velocity": 0b0000_1001_1100_0000, "none": 0b0000_1001_1111_1000}
