"""The newcomer's path: `make run` says what each stage does and how long it took (and skips what is
done), the README tour's training command finishes real episodes in its budget, and the tour's
commands end with a summary that says what was flown, trained or written, where, and what next.

The Makefile is driven with a stand-in ``python`` (``PYTHON=`` and ``VENV=`` on the make command line):
its ``-m venv`` makes a venv whose ``python`` logs what it is asked to do, so the stages run in a
second, without a network, and the checkout's own ``.venv`` and ``out/`` are not touched.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from quadgen.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: The tour's training command runs with at most this budget here (the README's own may be larger): the fast
#: config's first 16 episodes end after about 6 s on the shared 2 cores (load 3.8), the paper's config's after
#: about 15-18 s (its 12 s left the vehicles at step 595 of 900).
TOUR_TEST_BUDGET_S = 15.0

FAKE_PYTHON = """#!/usr/bin/env bash
# A stand-in python: `-m venv DIR` makes DIR/bin/python (this script); every other call is logged.
if [ "$1" = "-m" ] && [ "$2" = "venv" ]; then mkdir -p "$3/bin" && cp "$0" "$3/bin/python"; fi
echo "$*" >> "$FAKE_LOG"
if [ "$*" = "-m quadgen.codegen --check" ] && [ -n "$FAKE_STALE" ]; then exit 1; fi
exit 0
"""


def tour_commands() -> list[list[str]]:
    """The commands of the README's "A five-minute tour" block, comments removed, as argument lists."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## A five-minute tour", 1)[1].split("\n## ", 1)[0]
    block = section.split("```sh", 1)[1].split("```", 1)[0]
    return [words for line in block.splitlines() if (words := shlex.split(line, comments=True))]


def _tour_train() -> list[str]:
    trains = [c for c in tour_commands() if c[:2] == ["quadgen", "train"]]
    assert len(trains) == 1, f"the tour should train once: {trains}"
    return trains[0]


# ------------------------------------------------------------------------------------ make run


@pytest.fixture()
def fake_make(tmp_path):
    """``make TARGET`` in the checkout with the stand-in python; returns (run, log file)."""
    if shutil.which("make") is None or not (ROOT / "Makefile").is_file():
        pytest.skip("needs make and the checkout's Makefile")
    python = tmp_path / "python"
    python.write_text(FAKE_PYTHON)
    python.chmod(0o755)
    log = tmp_path / "calls.log"
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    env["FAKE_LOG"] = str(log)

    def run(target: str, **extra: str) -> str:
        proc = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), target, f"PYTHON={python}",
                               f"VENV={tmp_path / 'venv'}"], env={**env, **extra}, capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc.stdout

    return run, log


def test_make_run_prints_one_timed_line_per_stage_and_skips_what_is_done(fake_make):
    run, log = fake_make
    first = run("run")
    for stage in ("venv", "install", "default job"):
        assert re.search(rf"^make run: \d/4 {stage}: done in \d+ s", first, re.MULTILINE), first
    assert re.search(r"^make run: 3/4 codegen: skipped, generated/ is current", first, re.MULTILINE), first
    assert "out/" in first.splitlines()[-1]  # where the results are
    calls = log.read_text().splitlines()
    big = [c for c in calls if "pip install" in c and ("torch" in c or "-e" in c.split())]
    assert len(big) == 2 and not any("--quiet" in c or " -q" in c for c in big), calls  # pip's own progress
    assert "-m quadgen.cli run" in calls

    log.write_text("")
    second = run("run")
    assert re.search(r"^make run: 1/4 venv: skipped, .*venv exists", second, re.MULTILINE), second
    assert re.search(r"^make run: 2/4 install: skipped, .*newer than pyproject.toml", second, re.MULTILINE), second
    again = log.read_text().splitlines()
    assert not any("venv" in c.split()[:2] or "pip" in c for c in again), again  # nothing installed twice
    assert "-m quadgen.cli run" in again


def test_make_run_regenerates_stale_code(fake_make):
    run, log = fake_make
    out = run("run", FAKE_STALE="1")
    assert re.search(r"^make run: 3/4 codegen: done in \d+ s", out, re.MULTILINE), out
    assert "-m quadgen.codegen" in log.read_text().splitlines()


def test_make_venv_shows_the_pip_commands(fake_make):
    run, _ = fake_make
    out = run("venv")
    assert "pip install torch==2.13.0" in out and "pip install -e" in out, out


# ------------------------------------------------------------------------ the tour: training


def test_the_tours_training_command_finishes_episodes_in_a_short_budget(tmp_path):
    """The README's `quadgen train ...` line, as written, with at most TOUR_TEST_BUDGET_S of wall time:
    real episodes finish and the summary says what was trained, where, and what to run next."""
    argv = _tour_train()[1:]
    budget = TOUR_TEST_BUDGET_S
    if "--max-wall-s" in argv:
        budget = min(budget, float(argv[argv.index("--max-wall-s") + 1]))
    out = tmp_path / "try"
    proc = subprocess.run([sys.executable, "-m", "quadgen.cli", *argv, "--out", str(out), "--max-wall-s",
                           f"{budget:g}", "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    summary = proc.stdout
    episodes = re.search(r"after (\d+) episodes", summary)
    assert episodes and int(episodes.group(1)) > 0, summary
    assert str(out / "best.pt") in summary and "quadgen evaluate" in summary, summary
    assert "vs manual" in summary, summary


def test_a_budget_that_ends_before_any_episode_says_why_and_what_to_do(capsys, tmp_path):
    rc = main(["train", "--max-wall-s", "0.01", "--no-progress", "--out", str(tmp_path / "run")])
    out, err = capsys.readouterr()
    assert rc == 0
    assert "episodes of 900 agent steps" in err and "16 vehicles" in err, err  # said up front
    assert "no episode finished" in out and "--config fast" in out and "--max-wall-s" in out, out


# ------------------------------------------------------------------------ the tour: summaries


def test_selfcheck_ends_with_its_verdict(capsys):
    assert main(["selfcheck"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert "stable" in last and "unit circle" in last, last


def test_simulate_names_the_files_it_wrote(capsys, tmp_path):
    csv = tmp_path / "hop.csv"
    csv.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1,0\n4,0,0,-1,0\n")
    assert main(["simulate", "--trajectory", str(csv), "--out", str(tmp_path / "sim")]) == 0
    out = capsys.readouterr().out
    assert f"written to {tmp_path / 'sim'}/" in out and "timeseries.csv" in out and "error_norm.png" in out, out


def test_evaluate_names_the_files_it_wrote(capsys, tmp_path):
    assert main(["evaluate", "--out", str(tmp_path / "eval")]) == 0
    out = capsys.readouterr().out
    assert f"written to {tmp_path / 'eval'}/: fig6_error_norm.png, fig7_gains.png" in out, out


def test_sitl_says_what_flew_and_reads_the_status_bits(capsys):
    from quadgen.deploy import sitl_cli

    assert sitl_cli.sitl_main([]) == 0
    out = capsys.readouterr().out
    assert "compiled C autopilot" in out and "Python plant" in out, out
    assert "actor ran at 900 agent steps" in out and "no fault or limit bit in its 18000 controller steps" in out, out
    assert "status (controller steps): agent_step" not in out


def test_firmware_check_summary_says_what_passed_and_where_the_report_is():
    from quadgen.deploy import firmware_cli

    results = [SimpleNamespace(name="actor", passed=True), SimpleNamespace(name="controller_step", passed=True)]
    line = firmware_cli._summary(results, Path("build/firmware/report.json"))
    assert "2 of 2 checks passed on the Cortex-M4F" in line and "report: build/firmware/report.json" in line
    assert "failed" not in line
    results[1].passed = False
    line = firmware_cli._summary(results, Path("r.json"))
    assert "1 of 2 checks passed" in line and "failed: controller_step" in line
