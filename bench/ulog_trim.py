"""Make a small ULog test fixture from a benchmark flight: only the topics the analysis reads (and
PX4's log messages), the continuous ones thinned out.

    .venv/bin/python bench/ulog_trim.py SRC.ulg DST.ulg [--full-rate T0 T1]

A high-rate flight log of bench/px4_sih.py is about 20 MB.  State topics (vehicle_status,
failsafe_flags, vehicle_land_detected, ...) are kept sample for sample; the continuous ones are
thinned to at most :data:`MAX_HZ` (first sample of each period), except inside ``--full-rate T0 T1``
(PX4 boot seconds), kept unthinned so that a test can still see the controller's rate.  Kept samples
are unchanged.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from quadgen.io.atomic import atomic_open
from quadgen.px4.ulog_metrics import TOPICS, LogError

#: Largest rate (Hz) kept of each continuous topic outside the full-rate window.
MAX_HZ = {"vehicle_attitude": 25.0, "vehicle_attitude_setpoint": 25.0, "actuator_motors": 25.0,
          "vehicle_local_position": 10.0, "vehicle_local_position_groundtruth": 10.0,
          "vehicle_attitude_groundtruth": 25.0, "vehicle_angular_velocity": 25.0,
          "vehicle_angular_velocity_groundtruth": 25.0}


def thin(t_s: np.ndarray, max_hz: float, full_rate: tuple[float, float] | None) -> np.ndarray:
    """Mask keeping the first sample of each 1/max_hz period, and every sample inside ``full_rate``."""
    bins = np.floor(t_s * max_hz)
    keep = np.r_[True, bins[1:] != bins[:-1]]
    if full_rate is not None:
        keep |= (t_s >= full_rate[0]) & (t_s <= full_rate[1])
    return keep


def trim(src: Path, dst: Path, full_rate: tuple[float, float] | None = None) -> int:
    """Write ``dst`` from ``src`` as described above; its size in bytes."""
    from pyulog import ULog

    try:
        u = ULog(str(src), list(TOPICS))
    except Exception as exc:  # noqa: BLE001 - pyulog raises many types on a bad file
        raise LogError(f"{src}: not a readable ULog ({exc})") from None
    for d in u.data_list:
        if d.name in MAX_HZ:
            keep = thin(d.data["timestamp"] / 1e6, MAX_HZ[d.name], full_rate)
            d.data = {k: v[keep] for k, v in d.data.items()}
    with atomic_open(dst, "wb") as f:
        u.write_ulog(f)
    return dst.stat().st_size


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("src", type=Path)
    p.add_argument("dst", type=Path)
    p.add_argument("--full-rate", type=float, nargs=2, metavar=("T0", "T1"), default=None,
                   help="PX4 boot seconds kept at full rate")
    a = p.parse_args(argv)
    try:
        size = trim(a.src, a.dst, tuple(a.full_rate) if a.full_rate else None)
    except (LogError, OSError) as exc:
        print(f"ulog_trim: error: {exc}", file=sys.stderr)
        return 2
    print(f"{a.dst}: {size:,} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
