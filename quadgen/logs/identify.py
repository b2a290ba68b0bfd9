"""`quadgen identify`: least squares of quadgen's symbolic plant on a flight log.

The model is the registry's ``plant_rhs`` (eqs 1-2, the mixer of eq 5, linear rotor drag), taken
with ``build(params, parametric=True)`` so that the vehicle constants are inputs.  A log determines
only what changes the motion it records, so the fitted quantities are:

- ``hover_ratio`` h = m g / (4 Tmax): the motor command that holds the weight (the mass is the
  base parameters' value; Tmax follows as m g / (4 h));
- ``motor_tau_s``: the first-order motor time constant of the motor law (eq M1 of
  quadgen/model/motor.py, the vehicle's ``[vehicle] motor_tau_s``), and ``delay_s``, a pure delay
  from the logged command to the thrust;
- ``roll_/pitch_/yaw_inertia_ratio``: Ixx / (a Tmax), Iyy / (a Tmax), Izz / (cD_cL Tmax) with
  a = l sqrt(2)/2, the inertias relative to eq (5)'s torque map (s^2); with the base parameters' arm
  l and yaw ratio cD_cL they give Ixx, Iyy, Izz;
- ``drag_xy``, ``drag_z``: linear drag, acceleration per body-axis speed (1/s), the plant's
  disturbance input d (no wind);
- ``bias_p, bias_q, bias_r``: constant angular accelerations (rad/s^2: trim, centre-of-mass offset).

Residuals (the equation and output errors of the plant on the logged signals, see
:mod:`quadgen.logs.identify_data`):

- specific force: the accelerometer against ``R^T (p_dd - g e3)`` of the plant at the logged attitude,
  velocity and lagged commands, sample by sample;
- body rates: the gyro against the plant's angular acceleration integrated over windows of about 1 s,
  each window's own starting rate removed (its mean).  Integrating instead of differentiating keeps
  the gyro noise white, so the rate controller's reaction to that noise (which enters the commands)
  does not bias the fit, as it does for a differentiated and filtered gyro.

Each residual group (three rate axes, three force axes) is weighted by its RMS; the solver is
scipy's trust-region least squares with the analytic Jacobian of the CasADi model (compiled by
CasADi's JIT when a C compiler is present).  Uncertainties are one standard deviation from the
Jacobian at the optimum, cluster-robust over the windows (residuals inside a window may correlate);
the formal (white-residual) value is reported beside.  Neither includes model error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from quadgen.logs.errors import LogError
from quadgen.logs.identify_data import IdentData
from quadgen.model import build, layout
from quadgen.model.kinematics import rotation
from quadgen.model.motor import motor_lag_factor, step_coefficients
from quadgen.model.params import Params

__all__ = ["FIT_NAMES", "FIT_UNITS", "IdentResult", "PlantModel", "fit", "lagged"]

FIT_NAMES: tuple[str, ...] = (
    "motor_tau_s", "delay_s", "hover_ratio", "roll_inertia_ratio", "pitch_inertia_ratio", "yaw_inertia_ratio",
    "drag_xy", "drag_z", "bias_p", "bias_q", "bias_r",
)
FIT_UNITS: dict[str, str] = {
    "motor_tau_s": "s", "delay_s": "s", "hover_ratio": "1", "roll_inertia_ratio": "s^2 (Ixx / (l sqrt(2)/2 Tmax))",
    "pitch_inertia_ratio": "s^2 (Iyy / (l sqrt(2)/2 Tmax))", "yaw_inertia_ratio": "s^2 (Izz / (cD_cL Tmax))",
    "drag_xy": "1/s", "drag_z": "1/s", "bias_p": "rad/s^2", "bias_q": "rad/s^2", "bias_r": "rad/s^2",
    "Tmax": "N", "Ixx": "kg m^2", "Iyy": "kg m^2", "Izz": "kg m^2",
}
_LOWER = np.array([0.002, -0.01, 0.02, 1e-5, 1e-5, 1e-5, 0.0, 0.0, -50.0, -50.0, -50.0])
_UPPER = np.array([0.5, 0.1, 1.0, 10.0, 10.0, 100.0, 5.0, 5.0, 50.0, 50.0, 50.0])
_N_PHYS = 6  # hover_ratio .. drag_z, the inputs of the CasADi model


def lagged(u: np.ndarray, dt: float, tau: float, delay: float) -> np.ndarray:
    """The motor law (eqs M2-M3 of quadgen/model/motor.py: time constant ``tau``, exact for commands
    held over ``dt``) from rest at the first command, then a pure ``delay`` (linear interpolation on
    the grid; the first value before the start, the last after the end).  A negative delay (at most a
    sample or so) is an advance: it absorbs the half-sample ambiguity of when a logged command starts
    to act.  The law is linear, y_k = a y_k-1 + b u_k with (a, b) its own coefficients
    (:func:`~quadgen.model.motor.step_coefficients`), run as one filter over the whole log."""
    from scipy import signal

    a, b = step_coefficients(float(motor_lag_factor(dt, tau)))
    y = signal.lfilter([b], [1.0, -a], u, axis=0, zi=(a * u[0])[None, :])[0]
    if delay == 0:
        return y
    n = u.shape[0]
    s = np.arange(n) - delay / dt
    i = np.clip(np.floor(s).astype(np.intp), 0, n - 1)
    j = np.clip(i + 1, 0, n - 1)
    w = np.clip(s - i, 0.0, 1.0)[:, None]
    out = (1 - w) * y[i] + w * y[j]
    out[s < 0] = y[0]
    return out


class PlantModel:
    """(rates_dot (3), specific force (3)) of the parametric ``plant_rhs`` and its Jacobian with
    respect to the lagged commands (4) and the six physical fit quantities, over many samples."""

    def __init__(self, params: Params) -> None:
        v = params.vehicle
        self.params = params
        rhs = build(params, parametric=True)["plant_rhs"]
        x, uf, th = ca.SX.sym("x", layout.N_STATE), ca.SX.sym("uf", 4), ca.SX.sym("th", _N_PHYS)
        h, rx, ry, rz, dxy, dz = (th[i] for i in range(_N_PHYS))
        tmax = v.m * v.g / (4 * h)
        arm = v.l * math.sqrt(0.5)
        p = ca.SX(params.to_vector())
        i = layout.PARAMS.index
        p[i("Tmax")] = tmax
        p[i("Ixx")] = rx * arm * tmax
        p[i("Iyy")] = ry * arm * tmax
        p[i("Izz")] = rz * v.cD_cL * tmax
        d = ca.SX.zeros(layout.N_DIST)
        d[layout.DIST.index("drag_xy")] = dxy
        d[layout.DIST.index("drag_z")] = dz
        xdot = rhs(x, tmax * uf, d, p)
        r = rotation(x[6:9])
        force = ca.mtimes(r.T, xdot[3:6] - ca.vertcat(0, 0, v.g))
        out = ca.vertcat(xdot[9:12], force)
        args = ([x, uf, th], [out, ca.jacobian(out, ca.vertcat(uf, th))], ["x", "uf", "th"], ["y", "J"])
        try:
            self.fn = ca.Function("identify_model", *args, {"jit": True, "compiler": "shell",
                                                            "jit_options": {"flags": ["-O2"], "verbose": False}})
            self.fn(np.zeros(layout.N_STATE), np.zeros(4), np.ones(_N_PHYS))
            self.compiled = True
        except RuntimeError:  # no C compiler: CasADi's virtual machine (a few times slower)
            self.fn = ca.Function("identify_model", *args)
            self.compiled = False
        self._maps: dict[int, ca.Function] = {}

    def evaluate(self, x: np.ndarray, uf: np.ndarray, th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x (n, 12), uf (n, 4), th (6,) -> y (n, 6), J (n, 6, 10)."""
        n = x.shape[0]
        if n not in self._maps:
            self._maps[n] = self.fn.map(n)
        y, jac = self._maps[n](x.T, uf.T, th)
        y = np.asarray(y).T
        jac = np.asarray(jac).reshape(6, n, 4 + _N_PHYS).transpose(1, 0, 2)
        return y, jac


@dataclass
class IdentResult:
    """Fitted values with uncertainties, residuals, and the vehicle constants they imply."""

    values: dict[str, float]
    sigma: dict[str, float]
    sigma_formal: dict[str, float]
    derived: dict[str, float]
    derived_sigma: dict[str, float]
    residual_rms: dict[str, float]
    r2: dict[str, float]
    samples: int
    windows: int
    used_s: float
    solver: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """For the JSON report (with units)."""
        return {
            "fit": {k: {"value": v, "sigma": self.sigma[k], "sigma_formal": self.sigma_formal[k]}
                    for k, v in self.values.items()},
            "derived": {k: {"value": v, "sigma": self.derived_sigma[k]} for k, v in self.derived.items()},
            "residual_rms": self.residual_rms, "r2": self.r2, "samples": self.samples, "windows": self.windows,
            "used_s": self.used_s, "solver": self.solver,
            "units": {**FIT_UNITS, "residual_rms": "rad/s (p, q, r, integrated) and m/s^2 (fx, fy, fz)",
                      "r2": "1 (explained share of the variance)", "used_s": "s", "samples": "1", "windows": "1"},
        }


_GROUPS = ("p", "q", "r", "fx", "fy", "fz")


class _Problem:
    """Residuals and Jacobian for scipy; caches the last evaluation."""

    def __init__(self, data: IdentData, model: PlantModel) -> None:
        self.d = data
        self.model = model
        self.idx = data.windows.reshape(-1)
        self.shape = data.windows.shape
        d = data
        x = np.zeros((d.t.size, layout.N_STATE))
        x[:, 3:6] = d.v
        x[:, 6:9] = d.eta
        x[:, 9:12] = d.omega
        self.x = x[self.idx]
        w = d.omega[d.windows]
        self.rate_meas = w - w.mean(axis=1, keepdims=True)
        self.force_meas = d.f[self.idx]
        self.scale = np.ones(6)
        self._key: bytes | None = None

    def _integrate(self, a: np.ndarray) -> np.ndarray:
        """Per window: cumulative trapezoid of a (nw, L, ...) from 0, less its window mean."""
        c = np.concatenate([np.zeros_like(a[:, :1]), np.cumsum((a[:, 1:] + a[:, :-1]) * (self.d.dt / 2), axis=1)],
                           axis=1)
        return c - c.mean(axis=1, keepdims=True)

    def evaluate(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = theta.tobytes()
        if key == self._key:
            return self._r, self._j
        d = self.d
        tau, delay = float(theta[0]), float(theta[1])
        uf = lagged(d.u, d.dt, tau, delay)
        eps_t, eps_d = 1e-4 * tau, 0.05 * d.dt
        duf_dtau = (lagged(d.u, d.dt, tau + eps_t, delay) - lagged(d.u, d.dt, tau - eps_t, delay)) / (2 * eps_t)
        d_hi, d_lo = delay + eps_d, delay - eps_d
        duf_ddel = (lagged(d.u, d.dt, tau, d_hi) - lagged(d.u, d.dt, tau, d_lo)) / (d_hi - d_lo)
        y, jac = self.model.evaluate(self.x, uf[self.idx], theta[2:2 + _N_PHYS])
        n_p = theta.size
        dy = np.zeros((y.shape[0], 6, n_p))
        dy[:, :, 0] = np.einsum("nij,nj->ni", jac[:, :, :4], duf_dtau[self.idx])
        dy[:, :, 1] = np.einsum("nij,nj->ni", jac[:, :, :4], duf_ddel[self.idx])
        dy[:, :, 2:2 + _N_PHYS] = jac[:, :, 4:]
        y[:, 0:3] += theta[8:11]
        dy[:, 0, 8] = dy[:, 1, 9] = dy[:, 2, 10] = 1.0
        nw, length = self.shape
        rate = self.rate_meas - self._integrate(y[:, 0:3].reshape(nw, length, 3))
        drate = -self._integrate(dy[:, 0:3].reshape(nw, length, 3, n_p))
        force = self.force_meas - y[:, 3:6]
        dforce = -dy[:, 3:6]
        s = self.scale
        r = np.concatenate([(rate / s[0:3]).reshape(-1), (force / s[3:6]).reshape(-1)])
        j = np.concatenate([(drate / s[0:3, None]).reshape(-1, n_p), (dforce / s[3:6, None]).reshape(-1, n_p)])
        self._key, self._r, self._j = key, r, j
        self._rate, self._force = rate, force
        return r, j

    def raw_residuals(self) -> tuple[np.ndarray, np.ndarray]:
        """Unweighted (rate (nw, L, 3), force (n, 3)) residuals of the last evaluation."""
        return self._rate, self._force

    def clusters(self) -> np.ndarray:
        """Window index of every residual row."""
        nw, length = self.shape
        w = np.repeat(np.arange(nw), length)
        return np.concatenate([np.repeat(w, 3), np.repeat(w, 3)])


def _initial(data: IdentData, params: Params) -> np.ndarray:
    """A start from the data: h from the mean command, inertia ratios from a linear fit at tau = 50 ms."""
    v = params.vehicle
    u = data.u[data.windows.reshape(-1)]
    h = float(np.clip(np.mean(u), 0.05, 0.95))
    tmax = v.m * v.g / (4 * h)
    arm = v.l * math.sqrt(0.5)
    uf = lagged(data.u, data.dt, 0.05, 0.0)[data.windows]
    t1, t2, t3, t4 = (tmax * uf[..., i] for i in range(4))
    torques = (arm * (t2 + t3 - t1 - t4), arm * (t1 + t3 - t2 - t4), v.cD_cL * (t1 + t2 - t3 - t4))
    scales = (arm * tmax, arm * tmax, v.cD_cL * tmax)
    ratios = []
    for ax in range(3):
        m = torques[ax] / scales[ax]  # angular acceleration times the ratio
        c = np.concatenate([np.zeros_like(m[:, :1]), np.cumsum((m[:, 1:] + m[:, :-1]) * data.dt / 2, axis=1)], axis=1)
        c = (c - c.mean(axis=1, keepdims=True)).reshape(-1)
        w = data.omega[data.windows][..., ax]
        w = (w - w.mean(axis=1, keepdims=True)).reshape(-1)
        k = float(np.dot(c, w) / max(np.dot(c, c), 1e-30))  # omega ~ k * integral, k = 1 / ratio
        ratios.append(1.0 / k if k > 0 else 0.05)
    x0 = np.array([0.05, 0.005, h, *ratios, 0.1, 0.1, 0.0, 0.0, 0.0])
    return np.clip(x0, _LOWER + 1e-9, _UPPER - 1e-9)


def _covariances(j: np.ndarray, r: np.ndarray, clusters: np.ndarray, n_free: int) -> tuple[np.ndarray, np.ndarray]:
    """(cluster-robust, formal) covariance of the parameters from the Jacobian and residuals."""
    jtj = j.T @ j
    bread = np.linalg.pinv(jtj)
    dof = max(r.size - n_free, 1)
    formal = bread * float(r @ r) / dof
    scores = j * r[:, None]
    g = np.zeros((int(clusters.max()) + 1, j.shape[1]))
    np.add.at(g, clusters, scores)
    n_g = g.shape[0]
    meat = g.T @ g * (n_g / max(n_g - 1, 1))
    return bread @ meat @ bread, formal


def _derived(theta: np.ndarray, params: Params) -> np.ndarray:
    v = params.vehicle
    tmax = v.m * v.g / (4 * theta[2])
    arm = v.l * math.sqrt(0.5)
    return np.array([tmax, theta[3] * arm * tmax, theta[4] * arm * tmax, theta[5] * v.cD_cL * tmax])


def fit(data: IdentData, params: Params, max_nfev: int = 60) -> IdentResult:
    """Fit the plant to ``data`` (mass, arm and cD_cL of ``params``); LogError when the fit fails."""
    from scipy import optimize

    model = PlantModel(params)
    prob = _Problem(data, model)
    x = _initial(data, params)
    # First pass: unit weights scaled by the signals' spread; second: by the first pass's residuals.
    rate0, force0 = prob.rate_meas, prob.force_meas - prob.force_meas.mean(axis=0)
    prob.scale = np.concatenate([np.maximum(rate0.reshape(-1, 3).std(axis=0), 1e-6),
                                 np.maximum(force0.std(axis=0), 1e-6)])
    lower = _LOWER.copy()
    lower[1] = -data.dt  # an advance of at most one sample
    x = np.maximum(x, lower + 1e-9)
    sol = None
    for _ in range(2):
        sol = optimize.least_squares(lambda th: prob.evaluate(th)[0], x, jac=lambda th: prob.evaluate(th)[1],
                                     bounds=(lower, _UPPER), x_scale="jac", max_nfev=max_nfev, method="trf")
        x = sol.x
        prob.evaluate(x)
        rate, force = prob.raw_residuals()
        prob.scale = np.concatenate([np.sqrt(np.mean(rate.reshape(-1, 3) ** 2, axis=0)),
                                     np.sqrt(np.mean(force**2, axis=0))])
        prob._key = None
    assert sol is not None
    r, j = prob.evaluate(x)
    if not np.all(np.isfinite(r)):
        raise LogError("identify: the fit diverged (non-finite residuals)")
    n_free = x.size + 3 * data.windows.shape[0]  # each window's mean rate is removed
    cov, cov_formal = _covariances(j, r, prob.clusters(), n_free)
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    sig_f = np.sqrt(np.maximum(np.diag(cov_formal), 0.0))
    # Derived constants by the delta method, through a numerical Jacobian of the map.
    d0 = _derived(x, params)
    dj = np.zeros((d0.size, x.size))
    for k in range(2, 6):
        e = np.zeros_like(x)
        e[k] = 1e-6 * max(abs(x[k]), 1e-9)
        dj[:, k] = (_derived(x + e, params) - _derived(x - e, params)) / (2 * e[k])
    d_sig = np.sqrt(np.maximum(np.diag(dj @ cov @ dj.T), 0.0))
    rate, force = prob.raw_residuals()
    rate_var = prob.rate_meas.reshape(-1, 3).var(axis=0)
    force_var = prob.force_meas.var(axis=0)
    rms = np.concatenate([np.sqrt(np.mean(rate.reshape(-1, 3) ** 2, axis=0)), np.sqrt(np.mean(force**2, axis=0))])
    r2 = 1.0 - rms**2 / np.maximum(np.concatenate([rate_var, force_var]), 1e-30)
    names_d = ("Tmax", "Ixx", "Iyy", "Izz")
    return IdentResult(
        values=dict(zip(FIT_NAMES, map(float, x), strict=True)),
        sigma=dict(zip(FIT_NAMES, map(float, sig), strict=True)),
        sigma_formal=dict(zip(FIT_NAMES, map(float, sig_f), strict=True)),
        derived=dict(zip(names_d, map(float, d0), strict=True)),
        derived_sigma=dict(zip(names_d, map(float, d_sig), strict=True)),
        residual_rms=dict(zip(_GROUPS, map(float, rms), strict=True)),
        r2=dict(zip(_GROUPS, map(float, r2), strict=True)),
        samples=int(data.windows.size), windows=int(data.windows.shape[0]), used_s=data.used_s,
        solver={"status": int(sol.status), "message": str(sol.message), "nfev": int(sol.nfev),
                "cost": float(sol.cost), "compiled": model.compiled,
                "at_bound": [FIT_NAMES[i] for i in np.nonzero(sol.active_mask)[0]]},
    )
