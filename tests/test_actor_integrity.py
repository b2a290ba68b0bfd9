"""The integrity of the weights the generated actor C carries, and of the generated tree.

- The weights file records the digest of its float arrays (quadgen.io.digest.arrays_digest), the
  generated header carries the same digest, and a hand-edited number in the weights file is refused.
- ``quadgen codegen --check`` reads the compressed arrays back from generated/c and fails in one
  line on a flipped weight or scale, or on a header naming other weights.
- ``--check`` fails on a file under the generated tree that codegen does not write (bytecode
  caches aside).
- Implausible weights (a weights file holding 2.4e24) are refused when rendering, in one line.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from quadgen.codegen import actor_weights, render
from quadgen.codegen.__main__ import main
from quadgen.codegen.actor_arrays import check_arrays, random_actor_arrays
from quadgen.codegen.actor_integrity import embedded_digest
from quadgen.codegen.actor_weights import ActorWeights, WeightsError
from quadgen.codegen.paths import DEFAULT_AGENT, generated_dir
from quadgen.io.digest import DIGEST_KIND, arrays_digest


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    """A freshly rendered generated tree (what `make codegen` writes)."""
    out = tmp_path_factory.mktemp("generated")
    assert main(["--out", str(out)]) == 0
    return out


@pytest.fixture()
def copy(tree, tmp_path) -> Path:
    dst = tmp_path / "gen"
    shutil.copytree(tree, dst)
    return dst


def _check(out: Path, capsys) -> tuple[int, list[str]]:
    capsys.readouterr()
    rc = main(["--out", str(out), "--check"])
    return rc, capsys.readouterr().err.splitlines()


def test_digest_recorded_in_the_weights_file_and_carried_by_the_c():
    weights_file = actor_weights.weights_path(DEFAULT_AGENT)
    data = json.loads(weights_file.read_text())
    weights = actor_weights.read(weights_file)
    digest = arrays_digest(check_arrays(weights.arrays))
    assert data["digest_kind"] == DIGEST_KIND and data["arrays_digest"] == digest == weights.digest
    header = (generated_dir() / "c" / "quadgen_actor.h").read_text()
    assert embedded_digest(header) == (DIGEST_KIND, digest)


def test_hand_edited_weights_file_is_refused():
    text = actor_weights.dumps(ActorWeights(random_actor_arrays(3), "test"))
    edited = re.sub(r'("W2": \[\n      \[)(-?[0-9.e-]+)', lambda m: m.group(1) + "0.123", text, count=1)
    assert edited != text
    with pytest.raises(WeightsError, match="do not match their recorded digest"):
        actor_weights.loads(edited)
    with pytest.raises(WeightsError, match="version"):
        actor_weights.loads(text.replace('"version": 2', '"version": 1'))


def test_check_passes_on_a_fresh_tree(tree, capsys):
    rc, err = _check(tree, capsys)
    assert rc == 0, err


@pytest.mark.parametrize(("array", "token"), [("w2", "int"), ("w1", "int"), ("sb2", "word"), ("b3", "float")])
def test_flipped_weight_fails_check_in_one_line(copy, capsys, array, token):
    """One number of the actor's C changed: --check names it (and nothing else) in one line."""
    path = copy / "c" / "quadgen_actor.c"
    text = path.read_text()
    m = re.search(rf"quadgen_actor_{array}\[[^=]*= \{{\s*\{{?\s*(0x[0-9A-F]{{8}}u|-?[0-9][0-9.e+-]*f?)", text)
    assert m, array
    old = m.group(1)
    if token == "word":  # the lowest bit of the scale's half
        new = f"0x{int(old[2:-1], 16) ^ 1:08X}u"
    else:
        new = str(int(old) + (1 if int(old) < 127 else -1)) if token == "int" else \
            repr(float(np.nextafter(np.float32(float(old[:-1])), np.float32(np.inf)))) + "f"
    path.write_text(text[:m.start(1)] + new + text[m.end(1):])
    rc, err = _check(copy, capsys)
    assert rc == 1 and len(err) == 1, err
    assert f"quadgen_actor_{array}[0]" in err[0] and "edited by hand or corrupted" in err[0]
    assert "quadgen codegen --check:" in err[0]


def test_header_naming_other_weights_fails_check(copy, capsys):
    path = copy / "c" / "quadgen_actor.h"
    text = path.read_text()
    kind, digest = embedded_digest(text)
    assert kind == DIGEST_KIND and digest
    path.write_text(text.replace(digest, "0" * 64))
    rc, err = _check(copy, capsys)
    assert rc == 1 and len(err) == 1 and "was rendered from the weights" in err[0] and "stale" in err[0], err
    path.write_text(text.replace(f'#define QUADGEN_ACTOR_WEIGHTS_DIGEST "{digest}"\n', ""))
    rc, err = _check(copy, capsys)
    assert rc == 1 and len(err) == 1 and "carries no weights digest" in err[0], err


def test_extra_file_fails_check(copy, capsys):
    (copy / "c" / "quadgen_extra.c").write_text("int x;\n")
    (copy / "notes.txt").write_text("hand-written\n")
    cache = copy / "python" / "__pycache__"
    cache.mkdir()
    (cache / "quadgen_sim.cpython-311.pyc").write_bytes(b"\0")  # what importing the simulator leaves
    rc, err = _check(copy, capsys)
    assert rc == 1
    assert "2 file(s) under" in err[0] and "that codegen does not write" in err[0]
    assert err[1:3] == ["  c/quadgen_extra.c", "  notes.txt"] and "remove the files" in err[-1]
    (copy / "c" / "quadgen_extra.c").unlink()
    (copy / "notes.txt").unlink()
    rc, err = _check(copy, capsys)
    assert rc == 0, err


def test_implausible_weights_file_is_refused_when_rendering(tmp_path, monkeypatch, capsys):
    """A weights file holding 2.4e24 (finite, consistent with its digest) renders nothing: one line,
    exit 2 for `make codegen`, 1 for --check."""
    arrays = {k: v.copy() for k, v in check_arrays(random_actor_arrays(0)).items()}
    arrays["W2"][3, 7] = 2.4e24
    path = tmp_path / "agent.pt.actor.json"
    path.write_text(actor_weights.dumps(ActorWeights(arrays, "tests/agent.pt", observation="paper")))
    weights = actor_weights.read(path)  # the file itself is well-formed
    monkeypatch.setattr(render, "shipped_weights", lambda: weights)
    out = tmp_path / "gen"
    capsys.readouterr()
    assert main(["--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("quadgen codegen: error: ") and \
        "W2[3][7] = 2.4e+24 is beyond the plausibility bound" in err[0], err
    assert not out.exists() or not any(out.rglob("*.c"))
    assert main(["--out", str(out), "--check"]) == 1
    assert len(capsys.readouterr().err.splitlines()) == 1
