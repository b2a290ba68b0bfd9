"""Backend of the autopilot: the generated controller, the deployed actor and the gain law as one
single-precision C unit.

``render_autopilot_c(params)`` renders ``quadgen_autopilot.h`` / ``quadgen_autopilot.c`` from
``templates/c/quadgen_autopilot.*.j2``; the rates (QUADGEN_STEPS_PER_AGENT), the gain-law range a of
eq 22, the attitude envelope and the names of the tuned gains come from the parameters and the model,
nothing is typed in by hand.  The autopilot calls ``quadgen_controller_step`` / ``quadgen_gain_law``
(rendered from the model) and ``quadgen_actor_infer`` (rendered from the actor weights,
:mod:`quadgen.codegen.actor_c`).
"""

from __future__ import annotations

import math

from quadgen.codegen.header import AUTOPILOT_SOURCE, do_not_edit
from quadgen.codegen.literals import float_literal
from quadgen.codegen.templating import environment
from quadgen.model import envelope, layout
from quadgen.model.controller import TILT_COS_MIN
from quadgen.model.guard import GUARD_STATE_INIT
from quadgen.model.kinematics import COS_THETA_MIN
from quadgen.model.params import DEPLOYED, Params, load_controller, load_params
from quadgen.model.plausibility import INPUT_BOUNDS

HEADER_TEMPLATE = "c/quadgen_autopilot.h.j2"
SOURCE_TEMPLATE = "c/quadgen_autopilot.c.j2"


def gain_box() -> list[tuple[str, str, str]]:
    """(gain, low, high) of each manual gain (layout.GAINS order) as C literals: the plausible range of
    a parameter file's gains in :mod:`quadgen.model.plausibility` (``INPUT_BOUNDS["gain"]``: a ratio to
    the nominal controller's gain; ``INPUT_BOUNDS["integral_gain"]``: the same ratio of the nominal's,
    or of the deployed controller's where the nominal has none), the box the generated
    ``quadgen_autopilot_config_check`` holds the manual gains to."""
    nominal = load_params().gains.to_vector()
    deployed = load_controller(DEPLOYED).gains.to_vector()
    out = []
    for i, name in enumerate(layout.GAINS):
        if name in layout.INTEGRAL_GAINS:
            bound, ref = INPUT_BOUNDS["integral_gain"], nominal[i] if nominal[i] > 0 else deployed[i]
        else:
            bound, ref = INPUT_BOUNDS["gain"], nominal[i]
        out.append((name, float_literal(bound.low * ref), float_literal(bound.high * ref)))
    return out


def gain_box_rule() -> str:
    """The box of :func:`gain_box` in words, for the generated comments and the refusal reason."""
    gain, integral = INPUT_BOUNDS["gain"], INPUT_BOUNDS["integral_gain"]
    return (f"{gain.range()} of the nominal controller's gains, {', '.join(layout.INTEGRAL_GAINS)} "
            f"{integral.range()} (of the {DEPLOYED} controller's where the nominal's is 0)")


def context(params: Params, observation: str = "paper") -> dict[str, object]:
    """The template context of the autopilot for ``params`` and an actor trained on the
    ``observation`` kind (quadgen/model/observation.py)."""
    steps = params.steps_per_agent
    if steps < 1 or not math.isclose(steps, params.agent.period_s * params.controller.rate_hz, rel_tol=1e-9):
        raise ValueError(f"agent period {params.agent.period_s} s is not a whole number of controller periods")
    pos = [(layout.STATE[i], layout.REF[i]) for i in range(3)]
    return {
        "steps_per_agent": steps,
        "rate_hz": f"{params.controller.rate_hz:g}",
        "rate_hz_c": float_literal(params.controller.rate_hz),
        "agent_period_c": float_literal(params.agent.period_s),
        "gain_law_a_c": float_literal(params.agent.gain_law_a),
        "tilt_cos_min_c": float_literal(TILT_COS_MIN),
        "cos_theta_min_c": float_literal(COS_THETA_MIN),
        "two_pi_c": float_literal(2 * math.pi),
        "n_obs": layout.N_OBS,
        "n_tuned": layout.N_TUNED,
        "tuned_names": list(layout.TUNED_GAINS),
        "positions": pos,
        "angles": list(layout.STATE[6:9]),
        "yaw": layout.STATE[8],
        "yaw_ref": layout.REF[3],
        # One validity rule (quadgen.model.envelope) for the controller and the actor's observation.
        "state_bounds": [(name, float_literal(b)) for name, b in zip(layout.STATE, envelope.STATE_BOUND, strict=True)],
        "integral_gains": list(layout.INTEGRAL_GAINS),
        "gain_box": gain_box(),
        "gain_box_rule": gain_box_rule(),
        "guard_init": [float_literal(v) for v in GUARD_STATE_INIT],
        "observation_kind": observation,
        "memory_kinds": list(layout.MEMORY_KINDS),
    }


def render_autopilot_c(params: Params | None = None, observation: str = "paper") -> dict[str, str]:
    """``{"quadgen_autopilot.h": ..., "quadgen_autopilot.c": ...}``, deterministic byte for byte."""
    ctx = context(params if params is not None else load_params(), observation)
    env = environment()
    return {
        "quadgen_autopilot.h": env.get_template(HEADER_TEMPLATE).render(
            ctx, header=do_not_edit(HEADER_TEMPLATE, AUTOPILOT_SOURCE)),
        "quadgen_autopilot.c": env.get_template(SOURCE_TEMPLATE).render(
            ctx, header=do_not_edit(SOURCE_TEMPLATE, AUTOPILOT_SOURCE)),
    }
