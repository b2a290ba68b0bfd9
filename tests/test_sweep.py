"""`quadgen sweep`: the sweep file's checks, grid expansion, and real sweeps on local Ray with tiny budgets
(killed and resumed; a failing trial next to one that completes)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadgen.cli import main
from quadgen.sweep import SweepError, expand, load_sweep
from quadgen.sweep.records import SweepFolder
from quadgen.sweep.summary import mean_sem

ROOT = Path(__file__).resolve().parents[1]

# A training of 100 env steps on 2 vehicles (no full episode): seconds, but the real train + evaluate path.
TINY = """
[train.set]
num_envs = 2
batch_size = 32
buffer_size = 5000
learning_starts = 32
max_env_steps = 100
max_wall_s = 0.0
checkpoint_every = 0
"""


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# --- the sweep file ---------------------------------------------------------------------------------

@pytest.mark.parametrize("path", sorted((ROOT / "sweeps").glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_sweep_file_expands(path):
    plan = expand(load_sweep(path))
    assert plan.trials or plan.is_search
    for t in plan.trials:
        assert t["id"].startswith(t["group"]) and t["id"].endswith(f"seed{t['seed']}")
        json.dumps(t)  # self-contained and JSON-able: it travels to a Ray worker and into sweep.json


def test_nominal_seeds_is_the_readme_study():
    plan = expand(load_sweep(ROOT / "sweeps" / "nominal_seeds.toml"))
    assert [t["seed"] for t in plan.trials] == [0, 1, 2]
    from quadgen.rl.config import load_train_config

    for t in plan.trials:
        # the default config, on the one torch thread of a trial's one reserved CPU
        assert t["config"] == load_train_config(None, {"seed": t["seed"], "torch_threads": 1}).to_dict()
        assert t["evaluation"]["seeds"] == [0] and t["evaluation"]["static_text"]


@pytest.mark.parametrize(("cpus", "asked", "runs"), [(1, None, 1), (2, None, 2), (4, 3, 3), (2, 1, 1), (1.5, 2, 1)])
def test_a_trial_runs_no_more_torch_threads_than_its_cpus(tmp_path, cpus, asked, runs):
    text = (ROOT / "sweeps" / "nominal_seeds.toml").read_text().replace("\ncpus = 1 ", f"\ncpus = {cpus} ")
    assert f"cpus = {cpus} " in text
    if asked is not None:
        (tmp_path / "threads.toml").write_text(f"torch_threads = {asked}\n")
        text = text.replace('configs = ["default"]', 'configs = ["threads.toml"]')
    (tmp_path / "sweep.toml").write_text(text)
    plan = expand(load_sweep(tmp_path / "sweep.toml"))
    assert {t["config"]["torch_threads"] for t in plan.trials} == {runs}


def test_grid_is_the_product_of_its_axes(tmp_path):
    (tmp_path / "td3.toml").write_text('algorithm = "td3"\n')
    (tmp_path / "gusty.toml").write_text('base = "wind"\nw20 = 8.0\n')
    path = _write(tmp_path, """
[grid]
seeds = [3, 4]
scenarios = ["nominal", "gusty.toml"]
configs = ["default", "td3.toml"]
[grid.keys]
gamma = [0.9, 0.99]
[train.set]
max_wall_s = 5.0
""")
    plan = expand(load_sweep(path))
    assert len(plan.trials) == 2 * 2 * 2 * 2
    ids = {t["id"] for t in plan.trials}
    assert "gusty-td3-gamma=0.9-seed4" in ids and "nominal-default-gamma=0.99-seed3" in ids
    t = next(t for t in plan.trials if t["id"] == "gusty-td3-gamma=0.9-seed4")
    assert (t["config"]["algorithm"], t["config"]["gamma"], t["config"]["seed"], t["config"]["max_wall_s"]) == \
        ("td3", 0.9, 4, 5.0)
    assert t["scenario"]["table"]["w20"] == 8.0 and t["scenario"]["base"] == "wind"
    from quadgen.sim.conditions.scenarios import get_scenario
    from quadgen.sweep.plan import scenario_config

    scen = scenario_config(json.loads(json.dumps(t["scenario"])))  # as a worker gets it
    assert scen == get_scenario(str(tmp_path / "gusty.toml")) and scen.w20 == 8.0 and scen.turbulence
    assert t["evaluation"]["static_source"] is None  # no static optimum is shipped for wind
    assert len({t["group"] for t in plan.trials}) == 8  # a group is a trial without its seed


@pytest.mark.parametrize(("text", "message"), [
    ("[grid]\nseed = [0]\n", "[grid]: unknown key 'seed'"),
    ("[grid]\nseeds = [0, 0]\n", "appears twice"),
    ("[grid]\nseeds = [-1]\n", "integer >= 0"),
    ("[grid]\nscenarios = [\"mars\"]\n", "unknown scenario 'mars'"),
    ("[grid]\nscenarios = [\"none.toml\"]\n", "scenario file not found"),
    ("[grid]\nconfigs = [\"nowhere.toml\"]\n", "training config not found"),
    ("[grid.keys]\nseed = [1, 2]\n", "the training seed is the axis [grid].seeds"),
    ("[grid.keys]\ngama = [0.9]\n", "'gama' is not a training config key"),
    ("[grid.keys]\ngamma = [1.5]\n", "'gamma' = 1.5: must be in [0, 1]"),
    ("[grid.keys]\ngamma = [0.9]\n[train.set]\ngamma = 0.5\n", "both set 'gamma'"),
    ("[train]\nreward = \"fun\"\n", "unknown reward 'fun'"),
    ("[train]\ninit_gains = \"static\"\n[grid]\nscenarios = [\"wind\"]\n", "no static optimum is shipped"),
    ("[evaluation]\nkind = \"matrix\"\n", "unknown kind 'matrix'"),
    ("[evaluation]\nstatic = \"missing.toml\"\n", "not found"),
    ("[resources]\ncpus = 0\n", "cpus > 0 or gpus > 0"),
    ("[search]\nmetric = \"tuned_rmse\"\n", "at least one config key"),
    ("[grid]\nseeds = [0, 1]\n[search.space]\ngamma = { low = 0.9, high = 0.99 }\n", "one grid cell"),
    ("[search.space]\ngamma = { low = 0.5, high = 1.5 }\n", "[search.space].gamma = 1.5"),
    ("[search.space]\nactor_lr = { low = 0, high = 1e-3, log = true }\n", "a log range needs 'low' > 0"),
    ("not toml [", "not valid TOML"),
])
def test_bad_sweep_files_are_refused_with_the_key_named(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises((SweepError, ValueError)) as err:
        expand(load_sweep(path))
    assert message in str(err.value)


def test_cli_reports_bad_input_in_one_line(tmp_path, capsys):
    path = _write(tmp_path, "[grid]\nseeds = \"zero\"\n")
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[grid].seeds must be a non-empty list" in err[0]
    assert main(["sweep", str(tmp_path / "absent.toml")]) == 2
    assert "sweep file not found" in capsys.readouterr().err
    good = _write(tmp_path, TINY, "good.toml")
    assert main(["sweep", str(good), "--out", str(tmp_path / "out"), "--address", "127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot reach the Ray cluster at 127.0.0.1:1" in err[0]
    assert not (tmp_path / "out").exists()  # nothing written for a sweep that cannot start


def test_help_names_every_option(capsys):
    with pytest.raises(SystemExit) as done:
        main(["sweep", "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith("usage: quadgen sweep ") and "SWEEP.toml" in text
    assert text.split("\n\n")[1].rstrip().endswith(".")
    for option in ("--out DIR", "--address ADDR", "--resume", "--max-concurrent K", "--dry-run"):
        assert option in text
    assert "..." not in text


def test_dry_run_lists_the_trials_and_writes_nothing(tmp_path, capsys):
    path = _write(tmp_path, "[grid]\nseeds = [0, 1]\n" + TINY)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--dry-run"]) == 0
    assert capsys.readouterr().out.split() == ["2", "trials:", "nominal-default-seed0", "nominal-default-seed1"]
    assert not (tmp_path / "out").exists()


def test_sweep_folder_is_never_mixed_up(tmp_path):
    plan = expand(load_sweep(_write(tmp_path, "[grid]\nseeds = [0, 1]\n" + TINY)))
    folder = SweepFolder(tmp_path / "out")
    with pytest.raises(SweepError, match="holds no sweep"):
        folder.prepare(plan.record(), "", resume=True)
    folder.prepare(plan.record(), "", resume=False)
    with pytest.raises(SweepError, match="already holds the sweep"):
        folder.prepare(plan.record(), "", resume=False)
    more = expand(load_sweep(_write(tmp_path, "[grid]\nseeds = [0, 1, 2]\n" + TINY)))
    folder.prepare(more.record(), "", resume=True)  # more seeds: the old trials keep their specs
    changed = expand(load_sweep(_write(tmp_path, "[grid]\nseeds = [0, 1]\n" + TINY.replace("100", "200"))))
    with pytest.raises(SweepError, match=r"trial nominal-default-seed0 was planned with other settings "
                                         r"\(config.max_env_steps: 100 -> 200\)"):
        folder.prepare(changed.record(), "", resume=True)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "file").write_text("x")
    with pytest.raises(SweepError, match="not an empty folder"):
        SweepFolder(tmp_path / "other").prepare(plan.record(), "", resume=False)


def test_mean_and_standard_error():
    m, se = mean_sem([1.0, 2.0, 3.0, None])
    assert m == pytest.approx(2.0) and se == pytest.approx(1.0 / 3 ** 0.5)
    assert mean_sem([4.0]) == (4.0, None) and mean_sem([]) == (None, None)


def test_resumed_search_tells_optuna_the_finished_trials(tmp_path):
    """A search resumes from its records: the searcher starts with them as evaluated points and samples
    new configs inside the space."""
    from quadgen.sweep.runner import make_searcher

    path = _write(tmp_path, "[search]\nmetric = \"tuned_rmse\"\nsamples = 3\n"
                            "[search.space]\ngamma = { low = 0.9, high = 0.99 }\n"
                            "tau = { values = [0.001, 0.005] }\n" + TINY)
    plan = expand(load_sweep(path))
    finished = [{"axes": {"gamma": 0.95, "tau": 0.001}, "tuned_rmse": 0.01}]
    searcher = make_searcher(plan, finished)
    trials = searcher._ot_study.trials
    assert len(trials) == 1 and trials[0].params == finished[0]["axes"] and trials[0].value == 0.01
    suggested = searcher.suggest("t1")
    assert 0.9 <= suggested["gamma"] <= 0.99 and suggested["tau"] in (0.001, 0.005)


def test_trial_continues_an_interrupted_training_and_never_retrains_a_finished_one(tmp_path):
    """execute() (a trial without Ray): a training left at 100 env steps (its last.pt) continues to the
    trial's 200; a later attempt of the finished trial evaluates again without training."""
    from quadgen.model.params import load_params
    from quadgen.rl.config import config_from_dict
    from quadgen.rl.train import train
    from quadgen.rl.training_task import env_factory
    from quadgen.sweep.trial import execute

    (spec,) = expand(load_sweep(_write(tmp_path, TINY.replace("100", "200")))).trials
    folder = tmp_path / "trial"
    partial = config_from_dict({**spec["config"], "max_env_steps": 100}, base={})
    train(env_factory(load_params(), "nominal", "eq26", partial), partial, folder / "train", progress=False)
    first = execute(spec, folder)
    assert first["status"] == "ok", first.get("traceback")
    assert first["resumed_training"] and first["env_steps"] == 200 and first["stop_reason"] == "max_env_steps"
    episodes_csv = (folder / "train" / "episodes.csv").stat().st_mtime_ns
    again = execute(spec, folder)
    assert again["status"] == "ok" and again["env_steps"] == 200
    assert (folder / "train" / "episodes.csv").stat().st_mtime_ns == episodes_csv  # not trained again
    assert again["tuned_rmse"] == first["tuned_rmse"]
    assert len((folder / "attempts.txt").read_text().splitlines()) == 2


# --- real sweeps on local Ray -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def local_ray():
    """One local Ray instance for the in-process sweeps of this module (run_sweep uses it as it is)."""
    import ray

    from quadgen.sweep.runner import _init_ray

    started, _ = _init_ray(None, None)
    yield
    if started:
        ray.shutdown()


def test_sweep_killed_and_resumed_does_not_rerun_the_finished_trial(tmp_path, local_ray, capsys):
    """Two trials one after the other; `quadgen sweep` is killed (SIGKILL to it and its Ray) once the first
    has its record; the resumed sweep runs only the second, and the summary has both."""
    path = _write(tmp_path, "[grid]\nseeds = [0, 1]\n[resources]\nmax_concurrent = 1\n" + TINY)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "quadgen.cli", "sweep", str(path), "--out", str(out)]
    first = out / "trials" / "nominal-default-seed0"
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 180
        while not (first / "record.json").is_file():
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "the first trial did not finish"
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    record = json.loads((first / "record.json").read_text())
    assert record["status"] == "ok" and record["tuned_rmse"] > 0
    second = out / "trials" / "nominal-default-seed1"
    assert not (second / "record.json").exists()
    # the killed sweep's worker of the second trial (if it had started) goes down with Ray
    pids = [int(line.split("pid=")[1]) for line in (second / "attempts.txt").read_text().splitlines()] \
        if (second / "attempts.txt").exists() else []
    deadline = time.monotonic() + 30
    while any(_alive(p) for p in pids):
        assert time.monotonic() < deadline, "a trial of the killed sweep is still running"
        time.sleep(0.2)

    from quadgen.sweep.runner import run_sweep

    summary = run_sweep(expand(load_sweep(path)), out, resume=True)
    console = capsys.readouterr()
    assert "2 trials (1 finished earlier, 1 to run)" in console.err
    assert json.loads((first / "record.json").read_text()) == record  # not rerun ...
    assert len((first / "attempts.txt").read_text().splitlines()) == 1  # ... not even started
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["counts"] == {"ok": 2, "error": 0, "pending": 0}
    rows = {r["id"]: r for r in summary["trials"]}
    assert set(rows) == {"nominal-default-seed0", "nominal-default-seed1"}
    for r in rows.values():
        assert r["status"] == "ok" and r["env_steps"] == 100 and r["eval_seeds"] == [0]
        assert r["manual_rmse"] == pytest.approx(12.76e-3, rel=0.01)  # the paper's task, manual gains
        assert r["static_rmse"] == pytest.approx(8.41e-3, rel=0.01)  # the shipped static optimum
        assert r["change_pct"] == pytest.approx((r["tuned_rmse"] / r["manual_rmse"] - 1) * 100)
    (group,) = summary["groups"]
    tuned = [r["tuned_rmse"] for r in rows.values()]
    assert group["ok"] == 2 and group["tuned_rmse_mean"] == pytest.approx(sum(tuned) / 2)
    assert group["tuned_rmse_sem"] == pytest.approx(abs(tuned[0] - tuned[1]) / 2)
    assert group["wins_vs_static"] == sum(r["tuned_rmse"] < r["static_rmse"] for r in rows.values())
    csv_lines = (out / "summary.csv").read_text().splitlines()
    assert len(csv_lines) == 3 and csv_lines[0].startswith("id,group,seed")
    assert "nominal-default " in console.out and "wins vs static" in console.out  # the table on the console


def test_failing_trial_is_reported_and_the_other_completes(tmp_path, local_ray):
    """Two trials at once: one fails in its training (an initial action of the wrong length), the other
    completes; the failure is in the summary with its error and traceback, and on disk for a resume."""
    from quadgen.sweep.runner import run_sweep

    path = _write(tmp_path, "[grid.keys]\ninitial_action = [[], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]\n"
                            "[resources]\nmax_concurrent = 2\n" + TINY)
    plan = expand(load_sweep(path))
    out = tmp_path / "out"
    summary = run_sweep(plan, out, stream=sys.stderr)
    assert not summary["complete"] and summary["counts"] == {"ok": 1, "error": 1, "pending": 0}
    rows = {r["axes"]["initial_action"] and "bad" or "good": r for r in summary["trials"]}
    assert rows["good"]["status"] == "ok" and rows["good"]["tuned_rmse"] > 0
    assert rows["bad"]["status"] == "error"
    assert "ConfigError" in rows["bad"]["error"] and "6 entries" in rows["bad"]["error"]
    assert "Traceback" in rows["bad"]["traceback"]
    assert SweepFolder(out).record(rows["bad"]["id"])["status"] == "error"  # on disk: a resume reruns it


def test_search_samples_configs_inside_the_space(tmp_path, local_ray):
    """An Optuna search of two trials over one config key: both train and are evaluated; the summary
    names the best one."""
    from quadgen.sweep.runner import run_sweep

    path = _write(tmp_path, "[search]\nmetric = \"tuned_rmse\"\nsamples = 2\nseed = 3\n"
                            "[search.space]\ngamma = { low = 0.9, high = 0.99 }\n"
                            "[resources]\nmax_concurrent = 2\n" + TINY)
    out = tmp_path / "out"
    summary = run_sweep(expand(load_sweep(path)), out)
    rows = summary["trials"]
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows)
    gammas = [r["axes"]["gamma"] for r in rows]
    assert all(0.9 <= g <= 0.99 for g in gammas) and gammas[0] != gammas[1]
    for r in rows:  # the sampled value is what the trial trained with
        config = (out / "trials" / r["id"] / "train" / "config.toml").read_text()
        assert f"gamma = {r['axes']['gamma']!r}" in config
    best = min(rows, key=lambda r: r["tuned_rmse"])
    assert summary["best"] == {"id": best["id"], "metric": "tuned_rmse", "value": best["tuned_rmse"],
                               "axes": best["axes"]}


def test_trial_larger_than_the_machine_is_refused_before_anything_is_written(tmp_path, local_ray):
    import ray

    from quadgen.sweep.runner import run_sweep

    cpus = ray.cluster_resources()["CPU"]
    plan = expand(load_sweep(_write(tmp_path, f"[resources]\ncpus = {cpus + 1:g}\n" + TINY)))
    with pytest.raises(SweepError, match=rf"asks for {cpus + 1:g} CPUs \(\[resources\]\) but .* has {cpus:g}"):
        run_sweep(plan, tmp_path / "out")
    assert not (tmp_path / "out").exists()
