"""One home each: the actor's plausibility bound, the lazy definition of heavy classes (PEP 562), and
the learner's step beside the agent without an import circle (docs/architecture.md).

- the bound |x| <= 1e4 that the checkpoint check and the actor's C both apply is written once
  (:data:`quadgen.codegen.actor_arrays.PLAUSIBLE_ABS`), and :mod:`quadgen.rl.checkpoint` refuses
  past it;
- :func:`quadgen.io.lazy.lazy_attributes` defines a module's heavy classes on first access, once
  (also when threads ask at once), named as if written at the module's top; ``rl/networks.py`` and
  ``sim/learning/env.py`` use it, and no module carries its own copy of the pattern;
- ``rl/agent.py`` and ``rl/fused.py`` import each other in no way, not even for annotations.
"""

from __future__ import annotations

import ast
import sys
import threading
import types
from pathlib import Path

import numpy as np
import pytest

from quadgen.codegen import actor_arrays
from quadgen.io.lazy import lazy_attributes

PACKAGE = Path(__file__).resolve().parents[1] / "quadgen"


def _assigned_constants(path: Path) -> dict[str, object]:
    """Module-level ``NAME = <number>`` assignments of a file."""
    out = {}
    for node in ast.parse(path.read_text()).body:
        target = node.targets[0] if isinstance(node, ast.Assign) and len(node.targets) == 1 else \
            node.target if isinstance(node, ast.AnnAssign) else None
        if isinstance(target, ast.Name) and isinstance(node.value, ast.Constant) \
                and isinstance(node.value.value, int | float) and not isinstance(node.value.value, bool):
            out[target.id] = node.value.value
    return out


def test_the_plausibility_bound_has_one_home():
    bound = actor_arrays.PLAUSIBLE_ABS
    copies = [f"{p.relative_to(PACKAGE.parent)}: {name}" for p in sorted(PACKAGE.rglob("*.py"))
              if p != PACKAGE / "codegen" / "actor_arrays.py"
              for name, value in _assigned_constants(p).items() if "ABS" in name and value == bound]
    assert not copies, f"a second definition of the plausibility bound {bound:g}: {copies}"


def test_the_checkpoint_refuses_past_the_one_bound(tmp_path):
    from quadgen.rl.checkpoint import CheckpointError, check_plausible

    check_plausible({"W1": np.full(3, actor_arrays.PLAUSIBLE_ABS)}, tmp_path / "a.pt")
    with pytest.raises(CheckpointError, match="beyond the plausible bound 10000"):
        check_plausible({"W1": np.full(3, np.nextafter(actor_arrays.PLAUSIBLE_ABS, np.inf))}, tmp_path / "a.pt")


# ------------------------------------------------------------------------------------ lazy classes


def _module(name: str, calls: list[int]) -> types.ModuleType:
    mod = types.ModuleType(name)
    sys.modules[name] = mod

    def define() -> dict[str, object]:
        calls.append(1)

        class Heavy:
            pass

        return {"Heavy": Heavy, "_Base": object, "SPACE": (1, 2)}

    mod.__getattr__ = lazy_attributes(name, ("Heavy", "SPACE"), define)
    return mod


def test_lazy_attributes_define_once_on_first_access():
    calls: list[int] = []
    mod = _module("quadgen_lazy_probe", calls)
    try:
        assert not calls and "Heavy" not in vars(mod)
        threads = [threading.Thread(target=lambda: mod.Heavy) for _ in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert calls == [1]
        heavy = mod.Heavy
        assert vars(mod)["Heavy"] is heavy and mod.SPACE == (1, 2) and mod._Base is object  # bound in the module
        assert (heavy.__module__, heavy.__qualname__) == ("quadgen_lazy_probe", "Heavy")
        assert object.__module__ == "builtins"   # what is not a class defined there is left alone
        with pytest.raises(AttributeError, match="has no attribute 'Other'"):
            mod.Other  # noqa: B018
        assert calls == [1]
    finally:
        del sys.modules["quadgen_lazy_probe"]


def test_no_module_keeps_its_own_copy_of_the_lazy_pattern():
    copies = [str(p.relative_to(PACKAGE.parent)) for p in sorted(PACKAGE.rglob("*.py"))
              if p != PACKAGE / "io" / "lazy.py" and "globals().update(" in p.read_text()]
    assert not copies, f"a module defines its lazy classes by hand (use quadgen.io.lazy): {copies}"


def test_the_networks_and_environments_are_lazy_through_the_helper():
    from quadgen.rl import networks
    from quadgen.sim.learning import env

    for mod in (networks, env):
        assert getattr(mod.__getattr__, "lazy_names", None), mod.__name__
    assert set(networks.__getattr__.lazy_names) == {"Actor", "Critic"}
    assert set(env.__getattr__.lazy_names) == {"GainTuningVecEnv", "GainTuningEnv", "OBS_SPACE", "ACT_SPACE"}


# --------------------------------------------------------------------------------- no import circle


def _quadgen_imports(path: Path) -> set[str]:
    """Every quadgen module ``path`` imports, anywhere (annotation-only imports included)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("quadgen"):
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("quadgen"))
    return out


def test_the_fused_step_does_not_know_the_agent():
    assert "quadgen.rl.agent" not in _quadgen_imports(PACKAGE / "rl" / "fused.py")
    assert "quadgen.rl.fused" in _quadgen_imports(PACKAGE / "rl" / "agent.py")
