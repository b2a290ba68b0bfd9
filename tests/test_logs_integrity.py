"""Damaged flight logs: ``quadgen log``, ``replay`` and ``identify`` refuse a corrupt or truncated ULog
in one line, and with ``--force`` analyse what could be read under a warning that says what was lost.

The damaged files are made in tmp_path from tests/data/px4_sih_stock.ulg (PX4 v1.14 SITL + SIH, 80 s,
take-off at 11.3 s): 5,000 bytes inverted in one block of its data, 5,000 single bytes inverted at random
places of its data, and the file cut before the take-off.
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from quadgen.logs.reader import open_log
from tests.helpers import run_cli

#: The CLI in this process; an argparse exit escaping the dispatcher fails the test.
_run = partial(run_cli, exits=False)

LOG = Path(__file__).resolve().parent / "data" / "px4_sih_stock.ulg"


def _damaged(tmp_path: Path, kind: str) -> Path:
    data = bytearray(LOG.read_bytes())
    n = len(data)
    if kind == "block":
        data[n // 2: n // 2 + 5000] = bytes(b ^ 0xFF for b in data[n // 2: n // 2 + 5000])
    elif kind == "scattered":
        for i in np.random.default_rng(0).choice(np.arange(n // 5, n), 5000, replace=False):
            data[i] ^= 0xFF
    elif kind == "cut":
        data = data[: n // 10]  # about 8 s of the 80: before the take-off
    path = tmp_path / f"{kind}.ulg"
    path.write_bytes(bytes(data))
    return path



def test_the_intact_log_is_clean():
    log = open_log(LOG)
    assert log.warnings == [] and not log.integrity.damaged and log.integrity.problems() == []


@pytest.mark.parametrize("kind", ["block", "scattered"])
@pytest.mark.parametrize("command", ["log", "replay", "identify"])
def test_corrupt_log_is_refused_in_one_line(tmp_path, capsys, kind, command):
    path = _damaged(tmp_path, kind)
    rc, out, err = _run(capsys, [command, str(path)])
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"quadgen {command}: error: {path}: ") and "corrupt" in err and "--force" in err, err


def test_corrupt_log_with_force_is_analysed_under_a_warning(tmp_path, capsys):
    path = _damaged(tmp_path, "block")
    rc, out, _ = _run(capsys, ["log", str(path), "--force", "--json"])
    assert rc == 0
    rep = json.loads(out)
    assert any("corrupt" in w for w in rep["warnings"]), rep["warnings"]
    assert rep["integrity"]["corrupt"] is True and rep["integrity"]["truncated"] is False
    rc, out, _ = _run(capsys, ["log", str(path), "--force"])
    assert rc == 0 and "warning: " in out and "corrupt" in out


def test_scattered_corruption_with_force_never_crashes(tmp_path, capsys):
    """Inverted timestamp bytes used to make a log of 18e12 s (a 2.6 PiB array): out-of-order samples are
    dropped, so the log spans its 80 s; the analysis then runs or refuses in one line."""
    path = _damaged(tmp_path, "scattered")
    log = open_log(path)
    assert log.duration_s < 100.0 and sum(log.integrity.out_of_order.values()) > 0
    rc, out, err = _run(capsys, ["log", str(path), "--force"])
    assert "Traceback" not in err
    assert (rc == 0 and "corrupt" in out) or (rc == 2 and len(err.strip().splitlines()) == 1), (rc, out, err)


def test_truncated_log_says_it_is_truncated(tmp_path, capsys):
    path = _damaged(tmp_path, "cut")
    log = open_log(path)
    assert log.integrity.truncated and not log.integrity.corrupt
    rc, _, err = _run(capsys, ["log", str(path)])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "truncated" in err and "--force" in err, err
    rc, _, err = _run(capsys, ["log", str(path), "--force"])
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "no airborne segment" in err and "truncated" in err, err  # the refusal says why the flight is missing
