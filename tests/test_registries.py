"""One registry each for the trajectory families, the reward kinds and the shipped files; every other
list of their names is derived from it (docs/architecture.md, "Registries").

Per registry: what the other modules offer equals the registry (the randomiser's families, the
robustness matrix's trajectories, the names ``get_trajectory`` takes, the CLI's choices and help
texts, the default reward, the shipped paths), and a walk of the package's source with :mod:`ast`
finds no second hand-written list of the same names (a literal tuple or list of them, a comparison
with one, a constant naming a shipped file) outside the registry's module.
"""

from __future__ import annotations

import ast
import contextlib
import io
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import pytest

from quadgen.data import artefacts
from quadgen.robustness import matrix
from quadgen.sim.learning import randomize, rewards
from quadgen.sim.reference import trajectory_families as tf
from quadgen.sim.reference.trajectories import get_trajectory, trajectory_names

PACKAGE = Path(__file__).resolve().parents[1] / "quadgen"
#: Where PX4's own names live (quadgen/px4/missions.py: Offboard missions called ``circle``,
#: ``figure8``, ...): PX4 missions, not the simulator's trajectory families, so not scanned for them.
PX4 = PACKAGE / "px4"


@cache
def _trees() -> dict[Path, ast.Module]:
    return {p: ast.parse(p.read_text(), filename=str(p)) for p in sorted(PACKAGE.rglob("*.py"))}


def _docstrings(tree: ast.Module) -> set[int]:
    """ids of the docstring constants (of the module, classes, functions and attributes)."""
    return {id(node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)}


def _strings(tree: ast.Module) -> Iterator[ast.Constant]:
    """The string constants of ``tree`` that are not docstrings (f-string pieces included)."""
    docs = _docstrings(tree)
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node


def _where(path: Path, node: ast.AST) -> str:
    return f"{path.relative_to(PACKAGE.parent)}:{node.lineno}"


def _lists_of(names: set[str], home: Path, skip: tuple[Path, ...] = ()) -> list[str]:
    """Hand-written lists of ``names`` outside ``home``: a tuple, list or set literal (or a dict's keys)
    holding two or more of them, or a comparison (``==``, ``!=``, ``in``) with one of them."""
    found = []
    for path, tree in _trees().items():
        if path == home or any(path.is_relative_to(s) for s in skip):
            continue
        for node in ast.walk(tree):
            items: list[ast.expr] = []
            if isinstance(node, ast.Tuple | ast.List | ast.Set):
                items = list(node.elts)
            elif isinstance(node, ast.Dict):
                items = [k for k in node.keys if k is not None]
            hits = [e.value for e in items if isinstance(e, ast.Constant) and e.value in names]
            if len(hits) >= 2:
                found.append(f"{_where(path, node)}: a list of {hits}")
            if isinstance(node, ast.Compare):
                consts = [c.value for c in (node.left, *node.comparators)
                          if isinstance(c, ast.Constant) and isinstance(c.value, str)]
                if any(c in names for c in consts):
                    found.append(f"{_where(path, node)}: a comparison with {[c for c in consts if c in names]}")
    return found


# --------------------------------------------------------------------------- trajectory families


def test_the_trajectory_lists_are_the_registry():
    named = [n for family in tf.REGISTRY.values() for n in family.named]
    assert list(tf.FAMILIES) == named
    assert ("paper", *tf.REGISTRY) == randomize.FAMILIES
    assert ("paper", *(f.representative for f in tf.REGISTRY.values())) == matrix.TRAJECTORIES
    assert all(f.representative in f.named for f in tf.REGISTRY.values())
    assert set(trajectory_names()) == {"paper", "helix", *named}
    for name in named:  # each named trajectory is its family's generator with the registered keywords
        family = next(f for f in tf.REGISTRY.values() if name in f.named)
        assert repr(get_trajectory(name)) == repr(family.generator(**family.named[name]))


def test_the_trajectory_help_lists_the_registry():
    from quadgen.sim.conditions import cli_options

    text = cli_options.TRAJECTORY_HELP
    assert all(name in text for name in trajectory_names())


def test_no_second_list_of_family_names():
    names = set(tf.FAMILIES) | set(tf.REGISTRY)
    found = _lists_of(names, PACKAGE / "sim" / "reference" / "trajectory_families.py", skip=(PX4,))
    assert not found, "family names written by hand (derive them from trajectory_families.REGISTRY):\n" + \
        "\n".join(found)


def test_the_randomiser_draws_every_family_of_the_registry(params):
    from quadgen.sim.conditions.scenarios import get_scenario

    cfg = randomize.randomize_from_dict({"trajectories": list(randomize.FAMILIES), "yaw_follows_path": 0.5})
    r = randomize.DomainRandomizer(cfg, params, get_scenario("nominal"), get_trajectory("paper"))
    draw = r.draw(list(range(64)), tables=False)
    assert set(draw.families) == set(randomize.FAMILIES)
    for what, traj in zip(draw.trajectory_params, draw.trajectories, strict=True):
        if what["family"] != "paper":
            family = tf.REGISTRY[what["family"]]
            keywords = {k: v for k, v in what.items() if k != "family"}
            assert repr(traj) == repr(family.generator(params=params.trajectory, **keywords))


# --------------------------------------------------------------------------------- reward kinds


def test_the_reward_lists_are_the_registry():
    from quadgen.rl import training_task
    from quadgen.sim.learning import env

    assert tuple(rewards.REWARD_KINDS) == env.REWARDS
    assert rewards.DEFAULT_REWARD in rewards.REWARD_KINDS
    import inspect

    assert inspect.signature(training_task.manual_baseline).parameters["reward"].default == rewards.DEFAULT_REWARD


def test_the_train_reward_option_is_the_registry(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")
    from quadgen.cli import main

    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--reward {" + ",".join(rewards.REWARD_KINDS) + "}" in text
    assert " ".join(rewards.REWARD_HELP.split()) in text


def test_no_second_list_of_reward_names():
    found = _lists_of(set(rewards.REWARD_KINDS), PACKAGE / "sim" / "learning" / "rewards.py")
    consts = [f"{_where(p, c)}: {c.value!r}" for p, tree in _trees().items()
              if p != PACKAGE / "sim" / "learning" / "rewards.py"
              for c in _strings(tree) if c.value in rewards.REWARD_KINDS]
    assert not found + consts, "reward kinds written by hand (derive them from sim/learning/rewards.py):\n" + \
        "\n".join(found + consts)


# ------------------------------------------------------------------------------ shipped files

#: Shipped names written outside the registry in modules that are other engineers' at present
#: (quadgen/px4, quadgen/deploy/sitl*.py): to derive from quadgen.data.artefacts there.  The table can
#: only shrink.
KNOWN_SHIPPED_COPIES: frozenset[tuple[str, str]] = frozenset()


def _shipped_copies() -> set[tuple[str, str]]:
    """(module, name) of every string constant outside the registry that is a shipped file's name or a
    companion suffix, or holds its path as the user sees it (``quadgen/data/NAME``)."""
    names = set(artefacts.SHIPPED) | {artefacts.ENVELOPE_SUFFIX, artefacts.WEIGHTS_SUFFIX}
    home = PACKAGE / "data" / "artefacts.py"
    found = set()
    for path, tree in _trees().items():
        if path == home:
            continue
        for c in _strings(tree):
            for name in names:
                if c.value == name or f"quadgen/data/{name}" in c.value:
                    found.add((path.relative_to(PACKAGE.parent).as_posix(), name))
    return found


def test_every_shipped_file_is_registered_and_exists():
    data = PACKAGE / "data"
    on_disk = {p.relative_to(data).as_posix() for p in data.rglob("*") if p.is_file()
               and "__pycache__" not in p.parts and p.suffix != ".py"}
    folders = {n for n in on_disk if "/" in n and n.split("/")[0] in artefacts.FOLDERS}
    assert on_disk - folders == set(artefacts.SHIPPED)
    for folder in artefacts.FOLDERS:
        assert (data / folder).is_dir()
    assert all(artefacts.shipped_path(name).is_file() for name in artefacts.SHIPPED)


def test_the_shipped_paths_are_the_registry():
    from quadgen.codegen import actor_weights, paths
    from quadgen.deploy import envelope, export
    from quadgen.rl import shipped

    agent = artefacts.shipped_path(artefacts.DEFAULT_AGENT)
    assert shipped.DEFAULT_AGENT == paths.DEFAULT_AGENT == agent
    assert paths.DATA == artefacts.DATA_DIR
    assert actor_weights.weights_path(agent).name == artefacts.DEFAULT_AGENT + artefacts.WEIGHTS_SUFFIX
    assert envelope.envelope_path(agent).name == artefacts.DEFAULT_AGENT + artefacts.ENVELOPE_SUFFIX
    assert export.SHIPPED_NAME == artefacts.DEFAULT_AGENT
    assert shipped.shipped_static("matrix") == artefacts.shipped_path(artefacts.static_set("matrix"))
    assert shipped.shipped_static("no such scenario") is None


def test_no_second_copy_of_a_shipped_name():
    found = _shipped_copies() - KNOWN_SHIPPED_COPIES
    assert not found, "shipped file names written by hand (derive them from quadgen/data/artefacts.py):\n" + \
        "\n".join(f"{m}: {n}" for m, n in sorted(found))


def test_known_shipped_copies_only_shrink():
    stale = KNOWN_SHIPPED_COPIES - _shipped_copies()
    assert not stale, f"KNOWN_SHIPPED_COPIES lists what no longer occurs; remove: {sorted(stale)}"


def test_the_help_texts_name_the_registered_files(monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")
    from quadgen.cli import main

    def helped(command: str) -> str:
        out = io.StringIO()
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
            main([command, "--help"])
        return " ".join(out.getvalue().split())

    agent = artefacts.shown(artefacts.DEFAULT_AGENT)
    for command in ("evaluate", "sitl", "export", "robustness"):
        assert agent in helped(command), command
    assert artefacts.shown(artefacts.static_set("matrix")) in helped("robustness")
    assert artefacts.shown(artefacts.DEFAULT_TRAIN) in helped("train")
