"""Wall time of one 45 s single-vehicle flight (the paper's task, manual gains) per backend and scenario.

Target: under 2 s on the C backend, nominal.  Median over repeats; writes bench/results/flight_time.json.

    .venv/bin/python bench/flight_time.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.model import load_params  # noqa: E402
from quadgen.sim.env import make_flight  # noqa: E402
from quadgen.sim.runner import fly  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    params = load_params()
    rows = []
    for backend, scenario in (("c", "nominal"), ("c", "outdoor"), ("numpy", "nominal")):
        flight = make_flight(params, scenario, "paper", 1, backend)
        times = []
        for r in range(args.repeats):
            t0 = time.perf_counter()
            fly(flight, [r])
            times.append(time.perf_counter() - t0)
        med = statistics.median(times)
        rows.append({"backend": backend, "scenario": scenario, "median_s": med, "min_s": min(times),
                     "steps": flight.episode_steps * flight.k_per_agent})
        print(f"{backend:6s} {scenario:8s} 45 s flight: median {med:.3f} s, min {min(times):.3f} s "
              f"({flight.episode_steps * flight.k_per_agent / med:,.0f} controller steps/s)")
    print(f"wrote {write_json('flight_time.json', rows)}")


if __name__ == "__main__":
    main()
