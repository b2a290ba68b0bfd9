"""A 45 s closed-loop flight with the manual gains flies the same path on the NumPy and C backends."""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.model import layout, load_params
from quadgen.sim.engine.backend import Backend, load_backend

PARAMS = load_params()
DT = PARAMS.controller.dt
ALTITUDE, RADIUS = 2.0, 7.0


def reference(t: np.ndarray) -> np.ndarray:
    """Minimal section-5 task (NED, psi_r = 0): take-off to 2 m over 10 s, 2.5 s hover, one circle of
    radius 7 m in 20 s entered tangentially from the hover point, 2.5 s hover, 10 s landing."""
    ref = np.zeros((t.size, layout.N_REF))
    up = np.clip(t / 10.0, 0.0, 1.0)
    down = np.clip((t - 35.0) / 10.0, 0.0, 1.0)
    ref[:, 2] = -ALTITUDE * (up - down)
    on_circle = (t >= 12.5) & (t < 32.5)
    phase = 2 * np.pi * (t - 12.5) / 20.0
    ref[:, 0] = np.where(on_circle, RADIUS * np.sin(phase), 0.0)
    ref[:, 1] = np.where(on_circle, RADIUS * (1 - np.cos(phase)), 0.0)
    return ref


def fly(backend: Backend, steps: int, noise: np.ndarray, d: np.ndarray, lag: np.ndarray) -> np.ndarray:
    """Positions (steps, N, 3) of N vehicles flying the reference from rest on the ground."""
    n = d.shape[0]
    x = np.zeros((n, layout.N_STATE))
    motors = np.zeros((n, layout.N_MOTORS))
    ctrl = np.zeros((n, layout.N_CTRL))
    gains = np.tile(PARAMS.gains.to_vector(), (n, 1))
    refs = reference(np.arange(steps) * DT)
    path = np.empty((steps, n, 3))
    for k in range(steps):
        ref = np.broadcast_to(refs[k], (n, layout.N_REF))
        x, motors, ctrl, _, _ = backend.closed_loop_step(x, motors, ctrl, ref, gains, d, noise[k], lag)
        path[k] = x[:, 0:3]
    return path


@pytest.fixture(scope="module")
def flights() -> dict[str, np.ndarray]:
    steps = int(round(45.0 / DT))
    rng = np.random.default_rng(3)
    # Vehicle 0 nominal; vehicle 1 with wind, rotor drag, gyroscopic torque, motor lag and sensor noise.
    d = np.zeros((2, layout.N_DIST))
    d[1, :9] = [1.5, -1.0, 0.0, 0.3, 0.1, 3e-5, 0.0, 0.0, 0.0]
    lag = np.array([[1.0], [1 - np.exp(-DT / 0.02)]])
    noise = np.zeros((steps, 2, layout.N_STATE))
    noise[:, 1, 0:3] = rng.normal(0, 0.01, (steps, 3))
    noise[:, 1, 6:12] = rng.normal(0, 0.002, (steps, 6))
    out = {name: fly(load_backend(name, PARAMS), steps, noise, d, lag) for name in ("c", "numpy")}
    out["c_fast"] = fly(load_backend("c", PARAMS, exact=False), steps, noise, d, lag)
    return out


def test_numpy_and_c_fly_the_same_path(flights: dict[str, np.ndarray]) -> None:
    diff = np.abs(flights["numpy"] - flights["c"]).max()
    assert diff < 1e-9, f"paths differ by {diff:.3g} m"


def test_vector_libm_flies_the_same_path(flights: dict[str, np.ndarray]) -> None:
    """exact=False (libmvec sin/cos, within 3 ulp) stays on the exact path to far below a nanometre."""
    assert np.abs(flights["c_fast"] - flights["c"]).max() < 1e-9


def test_the_flight_follows_the_task(flights: dict[str, np.ndarray]) -> None:
    """Sanity of the scenario itself: airborne at 2 m, around the circle, back on the ground."""
    path = flights["c"][:, 0]
    t = np.arange(path.shape[0]) * DT
    hover = (t > 11.0) & (t < 12.5)
    assert np.all(np.abs(path[hover, 2] + ALTITUDE) < 0.1)
    assert path[:, 1].max() > 1.8 * RADIUS * 0.9
    assert abs(path[-1, 2]) < 0.05 and np.hypot(*path[-1, :2]) < 0.5


def test_array_path_flies_the_same_as_c() -> None:
    """The first 0.5 s of the take-off for 32 vehicles (NumPy's array code, above SCALAR_MAX)."""
    n, steps = 32, 200
    rng = np.random.default_rng(5)
    d = np.zeros((n, layout.N_DIST))
    d[:, 0:3] = rng.uniform(-2, 2, (n, 3))
    lag = rng.uniform(0.05, 1.0, (n, 1))
    noise = rng.normal(0, 1e-3, (steps, n, layout.N_STATE))
    paths = [fly(load_backend(name, PARAMS), steps, noise, d, lag) for name in ("c", "numpy")]
    assert np.abs(paths[0] - paths[1]).max() < 1e-12
