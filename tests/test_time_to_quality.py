"""bench/time_to_quality.py: the learning-curve schema, the "within 1 point and stays there" rule, and the
fast recipe on the paper's task and with domain randomisation (short real runs)."""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import pytest

from quadgen.cli import main as cli_main
from quadgen.rl.config import load_train_config
from tests import bench_loader

ROOT = Path(__file__).resolve().parents[1]


def bench_module():
    return bench_loader.bench_module("time_to_quality")


def test_within_one_point_means_reached_and_never_left() -> None:
    ttq = bench_module()
    static = -34.0
    assert ttq.time_within([[1, -10, 0], [2, -33.5, 0], [3, -34.5, 0]], static) == 2
    assert ttq.time_within([[1, -33.5, 0], [2, -30.0, 0], [3, -33.2, 0]], static) == 3  # left once: later time
    assert ttq.time_within([[1, -33.5, 0], [2, -32.0, 0]], static) is None  # ended outside
    assert ttq.time_within([[1, float("nan"), 0], [2, -33.0, 0]], static) == 2
    assert ttq.time_within([], static) is None


def test_bench_writes_the_issue_schema(tmp_path: Path, monkeypatch) -> None:
    """A real (tiny) run: curve rows [wall_s, change_vs_manual_pct, change_vs_static_pct] consistent with
    the recorded RMSEs, wall times increasing, load and CPU count recorded."""
    ttq = bench_module()
    import _results

    monkeypatch.setattr(_results, "RESULTS_DIR", tmp_path)
    monkeypatch.setattr(ttq, "RESULTS_DIR", tmp_path)
    cfg = tmp_path / "tiny.toml"
    cfg.write_text("num_envs = 2\nbatch_size = 64\nlearning_starts = 64\nmax_wall_s = 4.0\ncheckpoint_every = 0\n")
    monkeypatch.setattr(sys, "argv", ["time_to_quality.py", "--configs", f"{cfg}:squared_error", "--seeds", "3",
                                      "--snapshot-every-s", "1", "--name", "ttq.json", "--plot"])
    ttq.main()
    data = json.loads((tmp_path / "ttq.json").read_text())
    assert data["cpu_count"] >= 1 and len(data["loadavg_start"]) == 3
    (run,) = data["runs"]
    assert run["config"] == f"{cfg}:squared_error" and run["reward"] == "squared_error"
    assert run["seed"] == 3 and "time_to_within_1pt_s" in run
    curve = run["curve"]
    assert len(curve) >= 3 and all(len(p) == 3 for p in curve)
    assert all(b[0] > a[0] for a, b in zip(curve, curve[1:], strict=False))
    ratio = data["static_rmse"] / data["manual_rmse"]
    for _, vs_manual, vs_static in curve:
        assert 1 + vs_manual / 100 == pytest.approx((1 + vs_static / 100) * ratio, rel=1e-9)
    assert curve[0][1] == pytest.approx(0.0, abs=2.0)  # the untrained actor flies about the manual gains
    delivered = run["best_pt_curve"]  # what the run hands over at each snapshot: its best.pt then
    assert [p[0] for p in delivered] == [p[0] for p in curve] and run["best_pt_updates"] >= 1
    assert delivered[0][1:] == curve[0][1:]  # no best.pt yet: the untrained actor
    assert delivered[-1][1] == pytest.approx(run["best_pt_change_vs_manual_pct"])
    assert data["static_change_vs_manual_pct"] < -30  # the shipped static optimum on the paper's task
    assert (tmp_path / "ttq.png").stat().st_size > 10_000


def test_fast_recipe_departs_from_table_5_only_where_it_says(tmp_path: Path) -> None:
    fast = load_train_config(ROOT / "configs" / "fast.toml")
    default = load_train_config()
    keys = set(tomllib.loads((ROOT / "configs" / "fast.toml").read_text()))
    changed = {k for k in default.to_dict() if getattr(fast, k) != getattr(default, k)}
    assert changed == keys and "initial_action" not in keys  # no warm start: a fresh agent
    assert fast.learner == "fused" and fast.batch_size < default.batch_size


def test_fast_recipe_trains_with_domain_randomisation(tmp_path: Path, capsys) -> None:
    """configs/fast.toml with configs/randomize.toml's [randomize] table: `quadgen train` runs and saves."""
    text = (ROOT / "configs" / "fast.toml").read_text().replace("max_wall_s = 60.0", "max_wall_s = 4.0")
    randomize = (ROOT / "configs" / "randomize.toml").read_text()
    combined = tmp_path / "fast_randomize.toml"
    combined.write_text(text + "\nnum_envs = 4\nlearning_starts = 256\n" + randomize[randomize.index("[randomize]"):])
    out = tmp_path / "run"
    code = cli_main(["train", "--config", str(combined), "--reward", "paired_squared_error", "--out", str(out),
                     "--no-progress", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["updates"] > 0 and (out / "last.pt").is_file() and (out / "best.pt").is_file()
    saved = tomllib.loads((out / "config.toml").read_text())
    assert saved["randomize"]["scenario"] and saved["batch_size"] == 256 and saved["learner"] == "fused"


def test_speedup_counts_a_run_that_never_got_there_at_its_budget() -> None:
    ttq = bench_module()

    def run(config: str, t: float | None, budget: float) -> dict:
        return {"config": config, "time_to_within_1pt_s": t, "budget_s": budget}

    runs = [run("d", None, 600), run("d", 300, 600), run("d", None, 600), run("f", 20, 60), run("f", 30, 60),
            run("f", 25, 60)]
    s = ttq.speedups(runs, ["d", "f"])["f"]
    assert s["median_ratio"] is None and s["median_ratio_at_least"] == pytest.approx(600 / 25)
    runs[0]["time_to_within_1pt_s"] = 100
    assert ttq.speedups(runs, ["d", "f"])["f"]["median_ratio"] == pytest.approx(300 / 25)  # median of 100, 300, inf
    runs[3]["time_to_within_1pt_s"] = None  # one fast run never got there: its median is that of 25, 30, inf
    assert ttq.summary(runs, ["d", "f"])["f"]["median_s"] == 30
    runs[4]["time_to_within_1pt_s"] = None  # most never did: no median, no claim
    assert ttq.speedups(runs, ["d", "f"])["f"] == {"median_ratio": None, "median_ratio_at_least": None}
    with pytest.raises(ValueError, match="unknown reward"):
        ttq.parse_config("default:eq27")
