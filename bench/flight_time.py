"""Wall time of the flight loop: a 45 s single-vehicle flight and a training vector step, the generated C
flight loop against the loop in Python, and the vector step against the code of an earlier commit, side
by side in one run (docs/simulator_speed.md).

- ``flight``: one 45 s flight of the paper's task with the manual gains (``quadgen.sim.engine.runner.fly``)
  on the C backend, the C flight loop (``loop = "auto"``, the whole episode in as few calls as the
  disturbances allow) and the Python loop over ``closed_loop_step`` (``loop = "python"``, the
  readable reference), nominal and outdoor; the NumPy backend (its loop in Python) nominal.  Target:
  median <= 0.1 s on the C backend, nominal (goal 20 ms).
- ``vector_step``: one training vector step of 16 vehicles (20 controller steps each):
  ``BatchedFlight.agent_step`` and ``GainTuningVecEnv.step`` with a random action, both loops of
  today's code, in this process.
- ``baseline``: the same two calls of the code of commit ``--baseline`` (default 0d755b3, the tree
  the speed target was filed against: "a training vector step at least 10x faster than today") and
  of today's tree, each in a worker process with that tree first on the path (bench/_vector_step.py;
  the old tree is a temporary ``git worktree``, removed afterwards; the JSON records the commit).
  Target: at least 10x.

The two loops fly the same flight bit for bit (tests/test_flight_loop_c.py); the repeats alternate
between all cases (and between the two trees' workers) so that they see the same load.  Medians of
wall time and of process CPU time (the machine is shared: the load average before and after is
recorded).  Writes bench/results/flight_time.json.

    .venv/bin/python bench/flight_time.py [--repeats 7] [--vector-steps 300] [--baseline REV | --no-baseline]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _worktree  # noqa: E402
from _results import write_json  # noqa: E402
from _vector_step import CALLS, VEHICLES, cases, timed  # noqa: E402

from quadgen.model import load_params  # noqa: E402
from quadgen.sim.engine.backend import load_backend  # noqa: E402
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402

LOOPS = ("auto", "python")
#: The commit the speed target was filed against.
BASELINE = "0d755b3"
WORKER = Path(__file__).resolve().parent / "_vector_step.py"


def alternate(cases: dict[str, Callable[[], object]], repeats: int) -> dict[str, dict[str, float]]:
    """Median and minimum wall and CPU seconds of each case, the cases alternated ``repeats`` times."""
    samples: dict[str, list[tuple[float, float]]] = {k: [] for k in cases}
    for fn in cases.values():  # warm-up: libraries built and loaded, caches filled
        fn()
    for _ in range(repeats):
        for name, fn in cases.items():
            samples[name].append(timed(fn))
    return {name: {"median_s": statistics.median(w for w, _ in s), "min_s": min(w for w, _ in s),
                   "cpu_median_s": statistics.median(c for _, c in s)} for name, s in samples.items()}


def flights(repeats: int) -> list[dict]:
    """The 45 s single-vehicle flight per backend, loop and scenario."""
    params = load_params()
    c = load_backend("c", params)
    cases, meta = {}, {}
    for backend, scenario, loop in [("c", s, lp) for s in ("nominal", "outdoor") for lp in LOOPS] + [
            ("numpy", "nominal", "python")]:
        flight = make_flight(params, scenario, "paper", 1, c if backend == "c" else backend)
        flight.loop = loop
        key = f"{backend}/{scenario}/{loop}"
        cases[key] = lambda f=flight: fly(f, [0])
        meta[key] = {"backend": backend, "scenario": scenario, "loop": "c" if loop == "auto" else "python",
                     "controller_steps": flight.episode_steps * flight.k_per_agent}
    res = alternate(cases, repeats)
    return [{**meta[k], **v} for k, v in res.items()]


def vector_steps(steps: int, repeats: int) -> list[dict]:
    """One vector step of 16 vehicles: BatchedFlight.agent_step and GainTuningVecEnv.step, both loops."""
    cases_by_key, meta = {}, {}
    for loop in LOOPS:
        name = "c" if loop == "auto" else "python"
        for what, fn in cases(steps, loop).items():
            cases_by_key[f"{what}/{name}"] = fn
            meta[f"{what}/{name}"] = {"call": what, "loop": name, "vehicles": VEHICLES, "controller_steps": 20}
    res = alternate(cases_by_key, repeats)
    rows = []
    for key, v in res.items():
        rows.append({**meta[key], "median_us": 1e6 * v["median_s"] / steps, "min_us": 1e6 * v["min_s"] / steps,
                     "cpu_median_us": 1e6 * v["cpu_median_s"] / steps})
    return rows


class Worker:
    """bench/_vector_step.py in a process of its own with ``tree`` first on the path."""

    def __init__(self, tree: Path, steps: int) -> None:
        env = {**os.environ, "PYTHONPATH": str(tree)}
        self.proc = subprocess.Popen([sys.executable, str(WORKER), str(steps)], cwd=tree, env=env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        hello = self._answer()
        if Path(hello["quadgen"]).resolve().parents[1] != tree.resolve():
            raise RuntimeError(f"the worker imported another quadgen than the tree's: {hello['quadgen']}")

    def _answer(self) -> dict | list:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait()
            tail = (self.proc.stderr.read() if self.proc.stderr else "").strip().splitlines()[-1:] or ["no output"]
            raise RuntimeError(f"the vector-step worker failed (exit {self.proc.returncode}): {tail[0]}")
        return json.loads(line)

    def time(self, call: str) -> tuple[float, float]:
        """(wall s, CPU s) of one repeat of ``call``."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(call + "\n")
        self.proc.stdin.flush()
        wall, cpu = self._answer()
        return wall, cpu

    def close(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(OSError):
                assert self.proc.stdin is not None
                self.proc.stdin.write("\n")
                self.proc.stdin.flush()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def baseline_steps(rev: str, steps: int, repeats: int) -> dict:
    """The vector step of commit ``rev``'s code and of today's, each in its own worker, repeats
    alternated; medians in microseconds per vector step and the speed-ups of today's code."""
    commit = _worktree.resolve(rev)
    samples: dict[str, dict[str, list[tuple[float, float]]]] = {t: {c: [] for c in CALLS} for t in ("old", "new")}
    with _worktree.checkout(commit) as tree:
        workers = {"old": Worker(tree, steps), "new": Worker(_worktree.REPO, steps)}
        try:
            for _ in range(repeats):
                for call in CALLS:
                    for which, worker in workers.items():
                        samples[which][call].append(worker.time(call))
        finally:
            for worker in workers.values():
                worker.close()

    def medians(s: list[tuple[float, float]]) -> dict[str, float]:
        return {"median_us": 1e6 * statistics.median(w for w, _ in s) / steps,
                "min_us": 1e6 * min(w for w, _ in s) / steps,
                "cpu_median_us": 1e6 * statistics.median(c for _, c in s) / steps}

    out: dict = {"commit": commit, "vehicles": VEHICLES, "controller_steps": 20, "repeats": repeats,
                 "vector_steps_per_repeat": steps}
    for which in ("old", "new"):
        out[which] = {call: medians(samples[which][call]) for call in CALLS}
    out["speedup"] = {}
    for call in CALLS:
        old, new = out["old"][call], out["new"][call]
        out["speedup"][call] = old["median_us"] / new["median_us"]
        out["speedup"][f"{call} (cpu)"] = old["cpu_median_us"] / new["cpu_median_us"]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--vector-steps", type=int, default=300, help="vector steps per repeat")
    parser.add_argument("--baseline", default=BASELINE, metavar="REV",
                        help=f"the commit whose vector step today's is timed against (default {BASELINE})")
    parser.add_argument("--no-baseline", action="store_true", help="skip the comparison with --baseline")
    args = parser.parse_args()
    if args.repeats < 1 or args.vector_steps < 1:
        print("flight_time: --repeats and --vector-steps must be at least 1", file=sys.stderr)
        return 2
    commit = None
    if not args.no_baseline:  # before any long work: a bad revision is one line, not a traceback
        try:
            commit = _worktree.resolve(args.baseline)
        except (ValueError, OSError) as exc:
            print(f"flight_time: --baseline: {exc}", file=sys.stderr)
            return 2
    load_before = os.getloadavg()
    flight_rows = flights(args.repeats)
    vector_rows = vector_steps(args.vector_steps, args.repeats)
    try:
        baseline = None if commit is None else baseline_steps(commit, args.vector_steps, args.repeats)
    except (RuntimeError, subprocess.CalledProcessError) as exc:
        print(f"flight_time: the baseline {args.baseline} could not be timed: {exc}", file=sys.stderr)
        return 1
    by = {(r["backend"], r["scenario"], r["loop"]): r for r in flight_rows}
    vec = {(r["call"], r["loop"]): r for r in vector_rows}
    speedup = {f"flight_{s}": by[("c", s, "python")]["median_s"] / by[("c", s, "c")]["median_s"]
               for s in ("nominal", "outdoor")}
    for call in CALLS:
        speedup[call] = vec[(call, "python")]["median_us"] / vec[(call, "c")]["median_us"]
        speedup[f"{call} (cpu)"] = vec[(call, "python")]["cpu_median_us"] / vec[(call, "c")]["cpu_median_us"]
    out = {"cpus": os.cpu_count(), "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
           "nice": os.nice(0), "repeats": args.repeats, "flight": flight_rows, "vector_step": vector_rows,
           "speedup_c_loop_vs_python_loop": speedup}
    if baseline is not None:
        out["baseline"] = baseline
    for r in flight_rows:
        print(f"{r['backend']:5s} {r['scenario']:8s} {r['loop']:6s} 45 s flight: median {r['median_s']:.4f} s "
              f"(cpu {r['cpu_median_s']:.4f} s, min {r['min_s']:.4f} s)")
    for r in vector_rows:
        print(f"{r['call']:26s} {r['loop']:6s} 16 x 20 steps: median {r['median_us']:.0f} us "
              f"(cpu {r['cpu_median_us']:.0f} us)")
    for k, v in speedup.items():
        print(f"speed-up of the C loop over the Python loop, {k}: {v:.1f}x")
    if baseline is not None:
        for call in CALLS:
            old, new = baseline["old"][call], baseline["new"][call]
            print(f"{call:26s} commit {baseline['commit'][:7]}: median {old['median_us']:.0f} us "
                  f"(cpu {old['cpu_median_us']:.0f} us); today {new['median_us']:.0f} us "
                  f"(cpu {new['cpu_median_us']:.0f} us): {baseline['speedup'][call]:.1f}x")
    print(f"load average {load_before} -> {out['loadavg_after']}")
    print(f"wrote {write_json('flight_time.json', out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
