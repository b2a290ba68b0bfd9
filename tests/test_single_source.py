"""Written once: the angle wrap, the agent's observation and the action -> gains map are registry
functions (quadgen/model), and the simulator and the generated autopilot call the generated forms.

- behaviour: a flight of the simulator evaluates ``observation_<kind>``, ``gains_from_action`` and
  ``wrap_angle`` through its backend (recorded calls), and the autopilot's C calls the generated
  ``quadgen_observation_<kind>`` and ``quadgen_gains_from_action``;
- no copy: no hand-written wrap formula, observation or gain-law call is left in the package, the
  templates or the PX4 module.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from quadgen.model import layout
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight

ROOT = Path(__file__).resolve().parents[1]
#: Hand-written wrap formulas (numpy and C) that the registry's wrap_angle replaces.
WRAP_COPIES = re.compile(r"np\.mod\(\s*np\.pi|atan2f?\(\s*(np\.)?sinf?\(|fmodf?\([^)]*(M_PI|PI)")


def _sources(*globs: str) -> list[Path]:
    return sorted(p for g in globs for p in ROOT.glob(g) if "generated" not in p.parts)


def test_the_flight_calls_the_generated_functions(params):
    backend = load_backend("c", params)
    called: list[str] = []
    original = backend.call

    def recording(fn, *args):
        called.append(fn)
        return original(fn, *args)

    backend.call = recording  # type: ignore[method-assign]
    if hasattr(backend, "prepared"):  # the pre-bound form of call (same functions, fewer checks)
        prepared = backend.prepared

        def recording_prepared(fn, n):
            called.append(fn)
            return prepared(fn, n)

        backend.prepared = recording_prepared  # type: ignore[method-assign]
    for kind in layout.OBSERVATIONS:
        called.clear()
        flight = make_flight(params, "nominal", "paper", 2, backend, observation=kind)
        flight.loop = "python"  # the reference loop: every registry function through the backend's call

        def policy(obs: np.ndarray) -> np.ndarray:
            return np.full((len(obs), layout.N_TUNED), 0.3)

        fly(flight, [0, 1], policy=policy)
        assert f"observation_{kind}" in called and "gains_from_action" in called and "wrap_angle" in called
    # The C flight loop's agent step calls the same generated batch functions from C (its results are
    # the reference loop's bit for bit: tests/test_flight_loop_c.py).
    loop_c = (ROOT / "generated" / "c" / "host" / "quadgen_flight.c").read_text()
    view = (ROOT / "quadgen" / "sim" / "engine" / "agent_view.py").read_text()
    assert all(f"quadgen_host_observation_{kind}_batch," in loop_c for kind in layout.OBSERVATIONS)
    assert "quadgen_host_wrap_angle_batch(" in loop_c and "quadgen_host_gains_from_action_batch" in view


def test_the_autopilot_calls_the_generated_functions():
    source = (ROOT / "generated" / "c" / "quadgen_autopilot.c").read_text()
    assert re.search(r"quadgen_observation_(paper|tracking)\(", source)
    assert "quadgen_gains_from_action(" in source
    assert "quadgen_gain_law(" not in source  # the tuned-gain law only through gains_from_action
    controller = (ROOT / "generated" / "c" / "quadgen_controller.c").read_text()
    for kind in layout.OBSERVATIONS:
        assert f"int quadgen_observation_{kind}(" in controller


def test_no_hand_written_copy_remains():
    offenders = []
    for path in _sources("quadgen/**/*.py", "templates/**/*.j2", "px4_app/**/*.cpp", "px4_app/**/*.hpp"):
        text = path.read_text()
        if path.name == "kinematics.py":  # the one symbolic definition
            continue
        if WRAP_COPIES.search(text):
            offenders.append(f"{path.relative_to(ROOT)}: an angle-wrap formula")
        if path.suffix == ".j2" and "quadgen_autopilot" in path.name and "quadgen_gain_law(" in text:
            offenders.append(f"{path.relative_to(ROOT)}: the gain law called outside gains_from_action")
        outside = not {"model", "codegen"} & set(path.parts)  # the definition and its printers
        if path.suffix == ".py" and outside and re.search(r"\.gain_law\(|\[\"gain_law\"\]", text):
            offenders.append(f"{path.relative_to(ROOT)}: the gain law called outside gains_from_action")
    assert not offenders, offenders
