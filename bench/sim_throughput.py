"""Closed-loop simulator throughput: vehicle-steps per second of ``closed_loop_step`` by backend and N.

Backends: the generated host C (``c``: one thread, bit-identical to CasADi; ``c_fast``: glibc's
vector sin/cos in the lane kernels, within 3 ulp; ``c_omp``: ``c`` on every core with OpenMP, when
the compiler supports it), the generated NumPy module (``numpy``) and the CasADi function's own
``map(N, "serial")`` of the same step (``casadi``, the reference), all in this run on the same
states.  Each measurement steps N vehicles near hover for a fixed number of controller periods
(outputs fed back as in a simulation); the figure is the median over repeats.  Prints a table with
the ratio to CasADi and writes ``bench/results/sim_throughput.json`` (a list of rows
``{"backend", "n", "steps_per_s"}``) atomically.

    .venv/bin/python bench/sim_throughput.py [--sizes 1 64 1024 4096] [--repeats 5] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.codegen import cbuild
from quadgen.model import layout, load_params
from quadgen.sim.backend import Backend, load_backend

RESULTS = Path(__file__).resolve().parent / "results" / "sim_throughput.json"


def initial_batch(n: int, seed: int = 0) -> list[np.ndarray]:
    """Inputs of closed_loop_step for n vehicles hovering at 2 m with small random offsets."""
    p = load_params()
    rng = np.random.default_rng(seed)
    x = np.zeros((n, layout.N_STATE))
    x[:, 0:3] = rng.uniform(-0.5, 0.5, (n, 3)) + [0.0, 0.0, -2.0]
    x[:, 3:6] = rng.uniform(-0.2, 0.2, (n, 3))
    x[:, 6:9] = rng.uniform(-0.05, 0.05, (n, 3))
    x[:, 9:12] = rng.uniform(-0.1, 0.1, (n, 3))
    hover = p.vehicle.m * p.vehicle.g / 4
    motors = np.full((n, layout.N_MOTORS), hover)
    ctrl = np.zeros((n, layout.N_CTRL))
    ref = np.tile([0.0, 0.0, -2.0, 0.0], (n, 1))
    gains = np.tile(p.gains.to_vector(), (n, 1))
    d = np.zeros((n, layout.N_DIST))
    noise = np.zeros((n, layout.N_STATE))
    lag = np.ones((n, 1))
    return [x, motors, ctrl, ref, gains, d, noise, lag]


def run_steps(backend: Backend, inputs: list[np.ndarray], steps: int) -> float:
    """Seconds for ``steps`` closed-loop steps (state, motors and filter state fed back)."""
    x, motors, ctrl, ref, gains, d, noise, lag = inputs
    t0 = time.perf_counter()
    for _ in range(steps):
        x, motors, ctrl, _, _ = backend.closed_loop_step(x, motors, ctrl, ref, gains, d, noise, lag)
    return time.perf_counter() - t0


def measure(backend: Backend, n: int, repeats: int, target_s: float) -> float:
    """Median vehicle-steps/s of ``backend`` at batch size ``n``."""
    inputs = initial_batch(n)
    run_steps(backend, inputs, 2)  # warm-up: compile maps, fault pages in
    probe = max(run_steps(backend, inputs, 3) / 3, 1e-7)
    steps = max(3, int(target_s / probe))
    rates = [n * steps / run_steps(backend, inputs, steps) for _ in range(repeats)]
    return statistics.median(rates)


def write_atomic(rows: list[dict[str, Any]], path: Path) -> None:
    """Write ``rows`` as JSON to ``path`` via a temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(rows, fh, indent=2)
            fh.write("\n")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def backends() -> dict[str, Backend]:
    """The backends to compare (``c_omp`` only where OpenMP is available and there is > 1 core)."""
    out: dict[str, Backend] = {"c": load_backend("c"), "c_fast": load_backend("c", exact=False)}
    cores = os.cpu_count() or 1
    if cores > 1 and cbuild.openmp_available(cbuild.find_compiler()):
        out["c_omp"] = load_backend("c", threads=cores)
    out["numpy"] = load_backend("numpy")
    out["casadi"] = load_backend("casadi")
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the table, write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=0.3, help="target duration of one repeat")
    ap.add_argument("--quick", action="store_true", help="3 repeats of 0.1 s")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    repeats, seconds = (3, 0.1) if args.quick else (args.repeats, args.seconds)
    rows: list[dict[str, Any]] = []
    bks = backends()
    for n in args.sizes:
        for name, backend in bks.items():
            rate = measure(backend, n, repeats, seconds)
            rows.append({"backend": name, "n": n, "steps_per_s": round(rate, 1)})
    write_atomic(rows, args.out)
    ref = {r["n"]: r["steps_per_s"] for r in rows if r["backend"] == "casadi"}
    print(f"{'backend':<8} {'N':>6} {'vehicle-steps/s':>16} {'us/step':>9} {'x casadi':>9}")
    for r in rows:
        ratio = r["steps_per_s"] / ref[r["n"]] if r["n"] in ref else float("nan")
        print(f"{r['backend']:<8} {r['n']:>6} {r['steps_per_s']:>16,.0f} {1e6 / r['steps_per_s']:>9.3f} {ratio:>9.1f}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
