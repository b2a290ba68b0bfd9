"""Unit quaternions and ZYX Euler angles in numpy, in the model's convention (eq 3, docs/spec.md section 1).

PX4 logs attitudes as unit quaternions ``q = [w, x, y, z]`` rotating body FRD into world NED (the
same frames as quadgen).  The model works with ZYX Euler angles ``eta = (phi, theta, psi)`` and
``R(eta) = Rz(psi) Ry(theta) Rx(phi)`` (:func:`quadgen.model.kinematics.rotation`).  This module is
the one place where the two meet: :func:`rotation_from_quat` is the body -> world matrix of ``q`` and
:func:`quat_to_euler_zyx` the angles with ``R(eta) == rotation_from_quat(q)`` (the tests check that
identity against the symbolic ``rotation``).  Every function works on arrays ``(..., 4)`` or
``(..., 3)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["euler_zyx_to_quat", "quat_to_euler_zyx", "rotation_from_quat", "unit_quaternions"]


def unit_quaternions(q: Any) -> np.ndarray:
    """``q`` (..., 4) normalised to unit length; a zero or non-finite quaternion becomes NaN."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"quaternions must have 4 components [w, x, y, z] on the last axis, got {q.shape}")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = q / norm
    return np.where(np.isfinite(out) & (norm > 0), out, np.nan)


def rotation_from_quat(q: Any) -> np.ndarray:
    """Body -> world rotation matrices (..., 3, 3) of unit quaternions ``[w, x, y, z]`` (normalised here)."""
    w, x, y, z = np.moveaxis(unit_quaternions(q), -1, 0)
    r = np.empty(w.shape + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def quat_to_euler_zyx(q: Any) -> np.ndarray:
    """ZYX Euler angles (..., 3) = (phi, theta, psi) in rad of quaternions ``[w, x, y, z]``.

    From the rotation matrix of eq (3): ``theta = -asin(R31)``, ``phi = atan2(R32, R33)``,
    ``psi = atan2(R21, R11)``; phi and psi in (-pi, pi], theta in [-pi/2, pi/2].  At theta = +-pi/2
    (gimbal lock) only phi - psi (or phi + psi) is defined; there psi is set to 0.
    """
    r = rotation_from_quat(q)
    theta = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    phi = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    psi = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    lock = np.abs(r[..., 2, 0]) > 1.0 - 1e-12
    if np.any(lock):
        # R12 = -sin(psi - sign * phi) ... with psi = 0: phi from the remaining entries.
        phi = np.where(lock, np.arctan2(-r[..., 1, 2], r[..., 1, 1]), phi)
        psi = np.where(lock, 0.0, psi)
    return np.stack([phi, theta, psi], axis=-1)


def euler_zyx_to_quat(eta: Any) -> np.ndarray:
    """Unit quaternions ``[w, x, y, z]`` (..., 4) of ZYX Euler angles (..., 3), w >= 0."""
    eta = np.asarray(eta, dtype=float)
    if eta.shape[-1] != 3:
        raise ValueError(f"Euler angles must have 3 components on the last axis, got {eta.shape}")
    half = eta / 2
    cr, sr = np.cos(half[..., 0]), np.sin(half[..., 0])
    cp, sp = np.cos(half[..., 1]), np.sin(half[..., 1])
    cy, sy = np.cos(half[..., 2]), np.sin(half[..., 2])
    q = np.stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ], axis=-1)
    return np.where(q[..., :1] < 0, -q, q)
