"""bench/flight_time.py's comparison with an earlier commit: the vector-step worker of a tree times that
tree's code and answers the protocol; a bad --baseline is one line and exit 2 before any long work."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from tests.bench_loader import bench_module

ROOT = Path(__file__).resolve().parents[1]
flight_time = bench_module("flight_time")


def test_worker_times_its_trees_vector_step() -> None:
    worker = flight_time.Worker(ROOT, 3)
    try:
        for call in flight_time.CALLS:
            wall, cpu = worker.time(call)
            assert 0 < wall < 10 and 0 <= cpu < 10
    finally:
        worker.close()
    assert worker.proc.returncode == 0


def test_bad_baseline_is_one_line_and_exit_2() -> None:
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, str(ROOT / "bench" / "flight_time.py"), "--baseline", "no-such-rev-x"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 2 and time.perf_counter() - t0 < 60
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "no-such-rev-x" in lines[0] and "Traceback" not in res.stderr
