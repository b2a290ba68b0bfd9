"""The registry: every piece of the model as a named ``casadi.Function`` with named inputs/outputs.

Code generation, the simulator, training and linearisation all consume this one dictionary.
``build(params)`` folds the constants in; ``build(params, parametric=True)`` adds a trailing input
``P`` (layout.PARAMS) instead, so generated code takes the vehicle and rates as data.
"""

from __future__ import annotations

import casadi as ca

from quadgen.model import controller, dynamics, gains, guard, kinematics, layout, motor, observation, reward
from quadgen.model.constants import Consts
from quadgen.model.params import Params

#: Names of the registry, in a stable order (code generation walks them in this order).
FUNCTION_NAMES: tuple[str, ...] = (
    "plant_rhs", "plant_step", "allocation", "motor_thrusts", "feedback_linearization",
    "feedback_linearization_el", "gain_law", "reward", "outer_loop", "inner_loop",
    "controller_step", "closed_loop_step", "agent_guard", "outer_filter_rest", "wrap_angle", "gains_from_action",
) + tuple(f"observation_{kind}" for kind in layout.OBSERVATIONS) + ("observation_memory",) + motor.MOTOR_FUNCTIONS


def _sym(name: str, n: int) -> ca.SX:
    return ca.SX.sym(name, n)


def build(params: Params, parametric: bool = False) -> dict[str, ca.Function]:
    """All model functions by name (see FUNCTION_NAMES and docs/CONTRACTS.md)."""
    p_sym = _sym("P", layout.N_PARAMS)
    c = Consts(p_sym if parametric else params.to_vector())
    substeps = params.simulation.rk4_substeps
    extra_in = [p_sym] if parametric else []
    extra_name = ["P"] if parametric else []

    def fn(name: str, ins: list[ca.SX], in_names: list[str], outs: list[ca.SX], out_names: list[str]) -> ca.Function:
        return ca.Function(name, ins + extra_in, outs, in_names + extra_name, out_names)

    x, t4, d = _sym("x", layout.N_STATE), _sym("T", 4), _sym("d", layout.N_DIST)
    eta, eta_dot, omega, v = _sym("eta", 3), _sym("eta_dot", 3), _sym("omega", 3), _sym("v", 3)
    ctrl, ref, gvec = _sym("ctrl_state", layout.N_CTRL), _sym("ref", layout.N_REF), _sym("gains", layout.N_GAINS)
    reg: dict[str, ca.Function] = {}
    reg["plant_rhs"] = fn("plant_rhs", [x, t4, d], ["x", "T", "d"], [dynamics.plant_rhs(x, t4, d, c)], ["x_dot"])
    reg["plant_step"] = fn(
        "plant_step", [x, t4, d], ["x", "T", "d"], [dynamics.plant_step(x, t4, d, c, substeps)], ["x_next"]
    )
    reg["allocation"] = fn("allocation", [t4], ["T"], [dynamics.allocation(t4, c)], ["u"])
    total, moments = _sym("T_total", 1), _sym("M", 3)
    reg["motor_thrusts"] = fn(
        "motor_thrusts", [total, moments], ["T_total", "M"], [dynamics.motor_thrusts(total, moments, c)], ["T"]
    )
    # The motor law, eqs (M1)-(M3) (quadgen/model/motor.py); it holds no vehicle constant: never P.
    reg.update(motor.functions())
    reg["feedback_linearization"] = fn(
        "feedback_linearization", [eta, eta_dot, omega, v], ["eta", "eta_dot", "omega", "v"],
        [controller.feedback_linearization(eta, eta_dot, omega, v, c)], ["M_B"],
    )
    reg["feedback_linearization_el"] = fn(
        "feedback_linearization_el", [eta, eta_dot, v], ["eta", "eta_dot", "v"],
        [controller.feedback_linearization_el(eta, eta_dot, v, c)], ["M_B"],
    )
    k0, n, a = _sym("k0", layout.N_TUNED), _sym("n", layout.N_TUNED), _sym("a", 1)
    # gain_law and reward hold no vehicle constant: they never take P.
    reg["gain_law"] = ca.Function("gain_law", [k0, n, a], [gains.gain_law(k0, n, a)], ["k0", "n", "a"], ["k"])
    manual = _sym("manual", layout.N_GAINS)
    full, fallback = gains.gains_from_action(manual, n, a)
    reg["gains_from_action"] = ca.Function(
        "gains_from_action", [manual, n, a], [full, fallback], ["manual", "n", "a"], ["gains", "fallback"])
    err = _sym("err_norm", 1)
    reg["reward"] = ca.Function("reward", [err], [reward.reward_expr(err)], ["err_norm"], ["r"])
    zf_xy, zf_att, i_vel = _sym("zf_xy", 2), _sym("zf_att", 2), _sym("i_vel", 3)
    outer = controller.outer_loop(x, ref, gvec, zf_xy, c, integ=i_vel)
    reg["outer_loop"] = fn(
        "outer_loop", [x, ref, gvec, zf_xy, i_vel], ["x", "ref", "gains", "zf_xy", "i_vel"],
        [outer["tau_T"], outer["T_total"], ca.vertcat(outer["phi_r"], outer["theta_r"]), outer["zf"],
         outer["integ"]],
        ["tau_T", "T_total", "att_r", "zf_xy_next", "i_vel_next"],
    )
    eta_r = _sym("eta_r", 3)
    inner = controller.inner_loop(eta, eta_dot, eta_r, gvec, zf_att, c)
    reg["inner_loop"] = fn(
        "inner_loop", [eta, eta_dot, eta_r, gvec, zf_att], ["eta", "eta_dot", "eta_r", "gains", "zf_att"],
        [inner["v"], inner["e_eta"], inner["zf"]], ["v", "e_eta", "zf_att_next"],
    )
    step = controller.controller_step(ctrl, x, ref, gvec, c)
    reg["controller_step"] = fn(
        "controller_step", [ctrl, x, ref, gvec], ["ctrl_state", "x_meas", "ref", "gains"],
        [step["ctrl_next"], step["T"], step["aux"]], ["ctrl_state_next", "T", "aux"],
    )
    motors, noise, lag = _sym("motors", 4), _sym("noise", layout.N_STATE), _sym("lag", 1)
    meas = controller.controller_step(ctrl, x + noise, ref, gvec, c)
    motors_next = motor.motor_step(motors, meas["T"], lag)
    reg["closed_loop_step"] = fn(
        "closed_loop_step", [x, motors, ctrl, ref, gvec, d, noise, lag],
        ["x", "motors", "ctrl_state", "ref", "gains", "d", "noise", "lag"],
        [dynamics.plant_step(x, motors_next, d, c, substeps), motors_next, meas["ctrl_next"], meas["T"], meas["aux"]],
        ["x_next", "motors_next", "ctrl_state_next", "T_cmd", "aux"],
    )
    # The guard runs at the agent period (compiled in, like the agent schedule); it holds no vehicle constant.
    obs_u, err1, sat1 = _sym("obs_u", layout.N_OBS), _sym("err_norm", 1), _sym("sat", 1)
    gstate, n_act = _sym("guard_state", layout.N_GUARD), _sym("n", layout.N_TUNED)
    g = guard.agent_guard(obs_u, err1, sat1, gstate, n_act, params.agent.period_s)
    reg["agent_guard"] = ca.Function(
        "agent_guard", [obs_u, err1, sat1, gstate, n_act], [g["n_eff"], g["state_next"], g["engaged"]],
        ["obs_u", "err_norm", "sat", "guard_state", "n"], ["n_eff", "guard_state_next", "engaged"],
    )
    reg["outer_filter_rest"] = ca.Function(
        "outer_filter_rest", [x, gvec], [controller.outer_filter_rest(x, gvec)], ["x_meas", "gains"], ["zf_xy"])
    angle = _sym("a", 1)
    reg["wrap_angle"] = ca.Function("wrap_angle", [angle], [kinematics.wrap_angle(angle)], ["angle"], ["wrapped"])
    e_eta_in, first = _sym("e_eta", 3), _sym("first", 1)
    for kind in layout.OBSERVATIONS:
        # The observation holds no vehicle constant: it never takes P.
        outs = [observation.observation(kind, x, ref, e_eta_in, first),
                observation.observation_valid(x, ref, e_eta_in, first)]
        reg[f"observation_{kind}"] = ca.Function(
            f"observation_{kind}", [x, ref, e_eta_in, first], outs,
            ["x_meas", "ref", "e_eta", "first"], ["obs", "valid"])
    # The memory of the observation kinds that have one, at the agent period; no vehicle constant.
    memory, obs_in, valid_in = _sym("memory", layout.N_MEMORY), _sym("obs", layout.N_OBS), _sym("valid", 1)
    mem = observation.observation_memory(memory, obs_in, valid_in, first, params.agent.period_s)
    reg["observation_memory"] = ca.Function(
        "observation_memory", [memory, obs_in, valid_in, first], [mem["obs_out"], mem["memory_next"]],
        ["memory", "obs", "valid", "first"], ["obs_out", "memory_next"])
    missing = set(FUNCTION_NAMES) - set(reg)
    assert not missing, missing
    return {name: reg[name] for name in FUNCTION_NAMES}

