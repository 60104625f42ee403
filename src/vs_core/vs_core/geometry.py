"""Rigid-body geometry on batched arrays: SO(3)/SE(3) exponential and logarithm.

Conventions (all modules): a pose ``T_wc`` (..., 4, 4) maps camera-frame coordinates to
world coordinates, ``X_w = R_wc X_c + t_wc``. Twists are ``(v, w)`` (..., 6) in the camera
frame, v in metres per unit time, w in radians per unit time. Angles are radians here.
"""

from __future__ import annotations

import math
import struct

import numpy as np

_SMALL_ANGLE = 1e-6


def _check_last(name: str, a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape[a.ndim - len(shape):] != shape or a.ndim < len(shape):
        raise ValueError(f"{name} must have shape (..., {', '.join(map(str, shape))}), got {a.shape}")
    return a


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``skew(w) @ x == cross(w, x)``. w (..., 3) -> (..., 3, 3)."""
    w = _check_last("w", w, (3,))
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -w[..., 2], w[..., 1]
    K[..., 1, 0], K[..., 1, 2] = w[..., 2], -w[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -w[..., 1], w[..., 0]
    return K


def _skew_squared(w: np.ndarray, theta2: np.ndarray) -> np.ndarray:
    """skew(w) @ skew(w) = w w^T - |w|^2 I, elementwise."""
    K2 = w[..., :, None] * w[..., None, :]
    for i in range(3):
        K2[..., i, i] -= theta2
    return K2


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula. Rotation vector w (..., 3) [rad] -> rotation matrix (..., 3, 3)."""
    w = _check_last("w", w, (3,))
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a[..., None, None] * skew(w) + b[..., None, None] * _skew_squared(w, theta**2)


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle of the axis-angle form of R (..., 3, 3), in [0, pi] rad (atan2, exact near 0 and pi)."""
    R = _check_last("R", R, (3, 3))
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    cos = (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0) / 2.0
    return np.arctan2(np.linalg.norm(vee, axis=-1) / 2.0, cos)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector theta*u (..., 3) [rad] of R (..., 3, 3), theta in [0, pi].

    Near pi the axis comes from the diagonal of (R + I)/2 = u u^T (sign fixed by the
    skew part, which is arbitrary at exactly pi).
    """
    R = _check_last("R", R, (3, 3))
    theta = rotation_angle(R)
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    sin = np.sin(theta)
    small = theta < _SMALL_ANGLE
    near_pi = theta > np.pi - 1e-3
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small | near_pi, 1.0, sin)))
    w = scale[..., None] * vee
    if np.any(near_pi):
        B = (R + np.eye(3)) / 2.0
        diag = np.clip(np.diagonal(B, axis1=-2, axis2=-1), 0.0, None)
        k = np.argmax(diag, axis=-1)
        col = np.take_along_axis(B, k[..., None, None].repeat(3, -1), -2)[..., 0, :]
        u = col / np.sqrt(np.take_along_axis(diag, k[..., None], -1))
        sign = np.where(np.sum(u * vee, -1) < 0.0, -1.0, 1.0)
        u = u / np.linalg.norm(u, axis=-1, keepdims=True) * sign[..., None]
        w = np.where(near_pi[..., None], theta[..., None] * u, w)
    return w


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Exponential of a twist xi = (v, w) (..., 6) -> homogeneous transform (..., 4, 4).

    ``T @ se3_exp(xi * dt)`` moves a pose T by the constant body-frame twist xi for dt.
    """
    xi = _check_last("xi", xi, (6,))
    if xi.shape == (1, 6):
        return se3_exp_one(xi[0].tolist())
    v, w = xi[..., :3], xi[..., 3:]
    theta = np.sqrt(np.add.reduce(w * w, axis=-1))  # np.linalg.norm(w, axis=-1) without its checks
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    c = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (safe - np.sin(safe)) / safe**3)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    K = skew(w)
    K2 = _skew_squared(w, theta**2)
    V = np.eye(3) + b[..., None, None] * K + c[..., None, None] * K2
    T = np.zeros(xi.shape[:-1] + (4, 4))
    T[..., :3, :3] = np.eye(3) + a[..., None, None] * K + b[..., None, None] * K2
    T[..., :3, 3] = _matvec(V, v)
    T[..., 3, 3] = 1.0
    return T


_POSE_ONE = struct.Struct("<16d")


def se3_exp_one(xi: list) -> np.ndarray:
    """``se3_exp`` of one twist xi (6,) as Python floats -> (1, 4, 4): the batched expressions in the same
    order (numpy's add.reduce of three is left to right; numpy's sin, cos and cube), so bit for bit the
    batch's row."""
    v0, v1, v2, w0, w1, w2 = xi
    t = math.sqrt((w0 * w0 + w1 * w1) + w2 * w2)
    t2 = t * t
    if t < _SMALL_ANGLE:
        a, b, c = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    else:
        theta = np.array((t,))
        sin, cos, cube = float(np.sin(theta)[0]), float(np.cos(theta)[0]), float((theta**3)[0])
        a, b, c = sin / t, (1.0 - cos) / t2, (t - sin) / cube
    # K = skew(w) (zero diagonal), K2 = w w^T - t2 I; R = (I + a K) + b K2, V = (I + b K) + c K2
    k01, k02, k12 = -w2, w1, -w0
    k10, k20, k21 = w2, -w1, w0
    q00, q01, q02 = w0 * w0 - t2, w0 * w1, w0 * w2
    q10, q11, q12 = w1 * w0, w1 * w1 - t2, w1 * w2
    q20, q21, q22 = w2 * w0, w2 * w1, w2 * w2 - t2
    z = 0.0  # K's diagonal: a * z and b * z as the batch computes them (NaN stays NaN)
    V00, V01, V02 = (1.0 + b * z) + c * q00, (0.0 + b * k01) + c * q01, (0.0 + b * k02) + c * q02
    V10, V11, V12 = (0.0 + b * k10) + c * q10, (1.0 + b * z) + c * q11, (0.0 + b * k12) + c * q12
    V20, V21, V22 = (0.0 + b * k20) + c * q20, (0.0 + b * k21) + c * q21, (1.0 + b * z) + c * q22
    T = bytearray(_POSE_ONE.size)
    _POSE_ONE.pack_into(
        T, 0, (1.0 + a * z) + b * q00, (0.0 + a * k01) + b * q01, (0.0 + a * k02) + b * q02,
        (V00 * v0 + V01 * v1) + V02 * v2,
        (0.0 + a * k10) + b * q10, (1.0 + a * z) + b * q11, (0.0 + a * k12) + b * q12,
        (V10 * v0 + V11 * v1) + V12 * v2,
        (0.0 + a * k20) + b * q20, (0.0 + a * k21) + b * q21, (1.0 + a * z) + b * q22,
        (V20 * v0 + V21 * v1) + V22 * v2,
        0.0, 0.0, 0.0, 1.0)
    return np.frombuffer(T).reshape(1, 4, 4)


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous transform (..., 4, 4) from R (..., 3, 3) and t (..., 3)."""
    R = _check_last("R", R, (3, 3))
    t = _check_last("t", t, (3,))
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms T (..., 4, 4)."""
    T = _check_last("T", T, (4, 4))
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_pose(Rt, -_matvec(Rt, T[..., :3, 3]))


def transform_points(T: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Apply T (..., 4, 4) to points X (..., N, 3): ``R X + t``."""
    T = _check_last("T", T, (4, 4))
    X = _check_last("X", X, (3,))
    return _matvec(T[..., None, :3, :3], X) + T[..., None, :3, 3]


def _matvec(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """M (..., 3, 3) times x (..., 3), broadcast, summed in a fixed order (batch-independent)."""
    return np.stack([M[..., i, 0] * x[..., 0] + M[..., i, 1] * x[..., 1] + M[..., i, 2] * x[..., 2] for i in range(3)], -1)


def axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation about the x, y or z axis by angle (...) [rad] -> (..., 3, 3)."""
    if axis not in ("x", "y", "z"):
        raise ValueError(f"axis must be 'x', 'y' or 'z', got {axis!r}")
    angle = np.asarray(angle, dtype=float)
    w = np.zeros(angle.shape + (3,))
    w[..., "xyz".index(axis)] = angle
    return so3_exp(w)
