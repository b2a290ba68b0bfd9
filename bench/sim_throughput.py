"""Closed-loop simulator throughput: vehicle-steps per second of ``closed_loop_step`` by backend and N.

Two ways to step: one batch call per controller step from Python (``closed_loop_step``, the path of
before) and the generated flight loop (``*_loop``: 20 controller steps, one agent step, per call,
quadgen/sim/engine/flight_loop.py).  Backends: the generated host C (``c``: one thread, bit-identical to
CasADi; ``c_fast``: glibc's vector sin/cos in the lane kernels, within 4 ulp each, see
docs/simulator_speed.md; ``*_omp``: on every core with OpenMP, when the compiler supports it), the
generated NumPy module (``numpy``) and the CasADi function's own ``map(N, "serial")`` of the same
step (``casadi``, the reference), all in this run on the same states.  Each measurement steps N
vehicles near hover for a fixed number of controller periods (outputs fed back as in a simulation);
the figures are the medians over repeats of the wall-clock rate and of the rate per second of process
CPU time (the machine is shared: the load average before and after is recorded).  Prints a table with
the ratio to CasADi and writes ``bench/results/sim_throughput.json`` atomically.

    .venv/bin/python bench/sim_throughput.py [--sizes 1 64 1024 4096] [--repeats 5] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.codegen import cbuild
from quadgen.model import layout, load_params
from quadgen.sim.engine.backend import Backend, load_backend
from quadgen.sim.engine.flight_loop import CFlightLoop

LOOP_STEPS = 20  # controller steps per call of the flight loop: one agent step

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


def loop_stepper(backend: Backend, inputs: list[np.ndarray]) -> Callable[[int], tuple[float, float]]:
    """(wall s, CPU s) of ``calls`` calls of the flight loop, LOOP_STEPS controller steps each."""
    x, motors, ctrl, ref, gains, d, noise, lag = (np.ascontiguousarray(a) for a in inputs)
    n = x.shape[0]
    loop = CFlightLoop(backend, n, LOOP_STEPS)
    loop.bind_state(x, motors, ctrl)
    loop.bind_vehicles(gains, backend.P, None)
    loop.bind_reference(np.repeat(layout.full_reference(ref)[None], LOOP_STEPS, axis=0))
    d3 = np.broadcast_to(d, (LOOP_STEPS, n, layout.N_DIST))
    noise3 = np.broadcast_to(noise, (LOOP_STEPS, n, layout.N_STATE))

    def run(calls: int) -> tuple[float, float]:
        w, c = time.perf_counter(), time.process_time()
        for _ in range(calls):
            loop.run(0, d3, noise3, lag, 0, loop.single, 0)
        return time.perf_counter() - w, time.process_time() - c

    return run


def step_stepper(backend: Backend, inputs: list[np.ndarray]) -> Callable[[int], tuple[float, float]]:
    """(wall s, CPU s) of ``calls`` x LOOP_STEPS batch calls of closed_loop_step from Python."""
    def run(calls: int) -> tuple[float, float]:
        w, c = time.perf_counter(), time.process_time()
        run_steps(backend, inputs, calls * LOOP_STEPS)
        return time.perf_counter() - w, time.process_time() - c

    return run


def measure(backend: Backend, n: int, repeats: int, target_s: float, loop: bool) -> tuple[float, float]:
    """Median vehicle-steps/s of ``backend`` at batch size ``n``: per second of wall time and of CPU time."""
    run = (loop_stepper if loop else step_stepper)(backend, initial_batch(n))
    run(1)  # warm-up: compile maps, fault pages in
    probe = max(run(1)[0], 1e-7)
    calls = max(1, int(target_s / probe))
    times = [run(calls) for _ in range(repeats)]
    steps = n * calls * LOOP_STEPS
    return statistics.median(steps / w for w, _ in times), statistics.median(steps / max(c, 1e-9) for _, c in times)


def write_atomic(rows: Any, path: Path) -> None:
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


def backends() -> dict[str, tuple[Backend, bool]]:
    """The backends to compare and whether through the flight loop (``*_omp`` only where OpenMP is
    available and there is > 1 core)."""
    c, fast = load_backend("c"), load_backend("c", exact=False)
    out: dict[str, tuple[Backend, bool]] = {"c": (c, False), "c_fast": (fast, False), "c_loop": (c, True),
                                            "c_fast_loop": (fast, True)}
    cores = os.cpu_count() or 1
    if cores > 1 and cbuild.openmp_available(cbuild.find_compiler()):
        out["c_omp"] = (load_backend("c", threads=cores), False)
        out["c_omp_loop"] = (out["c_omp"][0], True)
        out["c_fast_omp_loop"] = (load_backend("c", threads=cores, exact=False), True)
    out["numpy"] = (load_backend("numpy"), False)
    out["casadi"] = (load_backend("casadi"), False)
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
    load_before = os.getloadavg()
    for n in args.sizes:
        for name, (backend, loop) in bks.items():
            wall, cpu = measure(backend, n, repeats, seconds, loop)
            rows.append({"backend": name, "n": n, "steps_per_s": round(wall, 1), "cpu_steps_per_s": round(cpu, 1),
                         "path": "flight loop" if loop else "closed_loop_step per step",
                         "threads": getattr(backend, "threads", 1), "exact": getattr(backend, "exact", True)})
    out = {"cpus": os.cpu_count(), "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
           "nice": os.nice(0), "repeats": repeats, "rows": rows}
    write_atomic(out, args.out)
    ref = {r["n"]: r["steps_per_s"] for r in rows if r["backend"] == "casadi"}
    print(f"{'backend':<16} {'N':>6} {'vehicle-steps/s':>16} {'per CPU s':>12} {'us/step':>9} {'x casadi':>9}")
    for r in rows:
        ratio = r["steps_per_s"] / ref[r["n"]] if r["n"] in ref else float("nan")
        print(f"{r['backend']:<16} {r['n']:>6} {r['steps_per_s']:>16,.0f} {r['cpu_steps_per_s']:>12,.0f} "
              f"{1e6 / r['steps_per_s']:>9.3f} {ratio:>9.1f}")
    print(f"load average {load_before} -> {out['loadavg_after']}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
