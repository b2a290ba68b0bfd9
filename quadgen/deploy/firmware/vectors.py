"""Golden input vectors of the firmware checks: controller-step rows (flight-like near hover with
settled filter states, rough rows that saturate the motors, adversarial rows with NaN and Inf) and
autopilot rows (agent steps and the controller steps between them), in the float32 layouts of the
harness adapters (:mod:`quadgen.deploy.firmware.adapters`: rows are packed by block name, adversarial
values placed by element name)."""

from __future__ import annotations

import numpy as np

from quadgen.deploy.firmware.adapters import AUTOPILOT, CONTROLLER
from quadgen.model import layout
from quadgen.model.params import load_params
from quadgen.sim.engine.backend import load_backend

__all__ = ["AUTOPILOT_N_IN", "AUTOPILOT_N_OUT", "CONTROLLER_N_IN", "CONTROLLER_N_OUT", "autopilot_inputs",
           "controller_inputs"]

#: controller_step harness: ctrl_state, x_meas, ref, gains -> T, e_eta, ctrl_state_next (adapters.CONTROLLER).
CONTROLLER_N_IN, CONTROLLER_N_OUT = CONTROLLER.n_in, CONTROLLER.n_out
#: autopilot harness (adapters.AUTOPILOT).
AUTOPILOT_N_IN, AUTOPILOT_N_OUT = AUTOPILOT.n_in, AUTOPILOT.n_out


def _settled_filters(ctrl: np.ndarray, x: np.ndarray, ref: np.ndarray, gains: np.ndarray,
                     iterations: int = 40) -> np.ndarray:
    """Filter states that the controller reaches holding these inputs (the double host model)."""
    backend = load_backend("c")
    for _ in range(iterations):
        ctrl = backend.controller_step(ctrl, x, ref, gains)[0]
    return ctrl


def controller_inputs(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, CONTROLLER_N_IN) controller-step vectors.  First half: flight-like rows near hover with settled filter
    states (motors inside their range); second half: rough rows (random filter states, larger
    errors: saturating motors); the last rows adversarial (NaN and Inf in measurement, reference and
    filter state; theta = +-pi/2; |phi| > 90 deg; upside down)."""
    manual = load_params().gains.to_vector()
    half = n // 2

    def rows_of(m: int, scale: float) -> tuple[np.ndarray, ...]:
        # The altitude loop is stiff (k_P1,z k_P2,z = 176 s^-2): flight-like z errors are centimetres.
        vel, err = np.array([0.3, 0.3, 0.05]) * scale, np.array([0.2, 0.2, 0.02, 0.2]) * scale
        x = np.concatenate([rng.normal(0, 2, (m, 3)), rng.normal(0, 1, (m, 3)) * vel,
                            rng.normal(0, 0.05 * scale, (m, 2)), rng.uniform(-np.pi, np.pi, (m, 1)),
                            rng.normal(0, 0.1 * scale, (m, 3))], axis=1)
        x[:, 2] = -np.abs(x[:, 2])
        ref = np.concatenate([x[:, 0:3], x[:, 8:9]], axis=1) + rng.normal(0, 1, (m, 4)) * err
        # Velocity and acceleration feed-forward (PX4 trajectory_setpoint), a quarter of the rows without.
        ff = np.concatenate([rng.normal(0, 1, (m, 3)) * vel * 3, rng.normal(0, 0.5 * scale, (m, 3))], axis=1)
        ff[rng.random(m) < 0.25] = 0.0
        ref = np.concatenate([ref, ff], axis=1)
        gains = manual * rng.uniform(0.6, 1.4, (m, layout.N_GAINS))
        return x, ref, gains

    x1, r1, g1 = rows_of(half, 1.0)
    c1 = _settled_filters(np.zeros((half, layout.N_CTRL)), x1, r1, g1)
    x2, r2, g2 = rows_of(n - half, 5.0)
    # Rough filter states; the integrators at 0, where they stay with the shipped gains (k_I = 0).
    c2 = np.concatenate([rng.normal(0.0, 0.1, (n - half, len(layout.FILTER_STATE))),
                         np.zeros((n - half, len(layout.INTEGRATOR_STATE)))], axis=1)
    rows = CONTROLLER.inputs.pack({"ctrl_state": np.concatenate([c1, c2]), "x_meas": np.concatenate([x1, x2]),
                                   "ref": np.concatenate([r1, r2]), "gains": np.concatenate([g1, g2])},
                                  dtype=np.float32)
    half_pi = np.float32(np.pi / 2)
    meas, ref, ctrl = "x_meas", "ref", "ctrl_state"
    adversarial = [((meas, "x"), np.nan), ((meas, "z"), np.inf), ((meas, "phi"), np.nan),
                   ((meas, "theta"), -np.inf), ((meas, "p"), np.nan), ((ref, "x_r"), np.inf),
                   ((ref, "psi_r"), np.nan), ((ctrl, "zf_x"), np.nan), ((ctrl, "zf_theta"), np.inf),
                   ((ctrl, "i_x"), np.nan), ((ctrl, "i_z"), -np.inf),
                   ((meas, "theta"), half_pi), ((meas, "theta"), -half_pi), ((meas, "phi"), 2.0),
                   ((meas, "phi"), -2.5), ((meas, "phi"), np.float32(np.pi)), ((meas, "r"), np.nan),
                   ((ref, "vx_r"), np.nan), ((ref, "az_r"), 1e20), ((meas, "p"), 1e3), ((meas, "x"), 1e29),
                   ((ref, "x_r"), np.nan)]
    for j, (where, value) in enumerate(adversarial, start=1):
        if j < n - half:
            rows[-j, CONTROLLER.inputs.index(*where)] = value
    return rows


def autopilot_inputs(rng: np.random.Generator, n: int, agent_first: bool) -> np.ndarray:
    """(n, AUTOPILOT_N_IN) autopilot vectors (adapters.AUTOPILOT): flight-like rows, half of them agent
    steps (phase 0), with the actor on or off, then adversarial rows (NaN/Inf measurement, reference,
    held e_eta; theta = +-pi/2; |phi| > 90 deg).  `agent_first`: the first rows (those the
    instruction count cycles over) are agent steps with the actor on, else controller-only steps."""
    ctrl_rows = CONTROLLER.inputs.unpack(controller_inputs(rng, n).astype(np.float64))
    meas, ref, ctrl = ctrl_rows["x_meas"], ctrl_rows["ref"], ctrl_rows["ctrl_state"]
    k = load_params().gains.tuned() * rng.uniform(0.6, 1.4, (n, layout.N_TUNED))
    e_eta = rng.normal(0, 0.05, (n, 3))
    phase = np.where(rng.random(n) < 0.5, 0.0, rng.integers(1, 20, n).astype(float))
    enabled = (rng.random(n) < 0.8).astype(float)
    has_e = (rng.random(n) < 0.9).astype(float)
    phase[:8] = 0.0 if agent_first else 7.0
    enabled[:8] = 1.0
    has_e[:8] = 1.0
    rows = AUTOPILOT.inputs.pack({"meas": meas, "ref": ref, "ctrl_state": ctrl, "k": k, "e_eta": e_eta,
                                  "phase": phase, "actor_enabled": enabled, "has_e_eta": has_e}, dtype=np.float32)
    col = AUTOPILOT.inputs.index
    adversarial = [(("e_eta", "e_phi"), np.nan), (("e_eta", "e_psi"), np.inf), (("meas", "x"), 1e30),
                   (("meas", "psi"), np.nan), (("meas", "p"), 1e3)]
    for j, (where, value) in enumerate(adversarial, start=1):
        rows[-20 - j, col(*where)] = value
        rows[-20 - j, col("phase", "phase")] = 0.0
    return rows
