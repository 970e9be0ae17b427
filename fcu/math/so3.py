"""Geometry of SO(3) (thesis ch. 2).

Conventions (docs/frames.md): R maps body (FRD) to inertial (NED) coordinates; Omega is in
body axes; quaternions are w-first (MAVLink order) and represent the same rotation as R. Angles are
in radians.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from fcu.math import quat

Vec3 = np.ndarray
Mat3 = np.ndarray

_EYE3 = np.eye(3)


def hat(s: Vec3) -> Mat3:
    """Skew matrix with hat(s) @ y == cross(s, y)."""
    x, y, z = float(s[0]), float(s[1]), float(s[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def vee(S: Mat3) -> Vec3:
    """Inverse of hat for a skew matrix (the skew part is taken when S is not exactly skew)."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def rodrigues(phi: Sequence[float]) -> tuple[float, ...]:
    """exp(hat(phi)) by Rodrigues' formula (2.23) as a row-major 9-tuple of plain floats
    (the hot path's form): rotation by |phi| rad about phi/|phi|."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    t2 = x * x + y * y + z * z
    a, b = rodrigues_coeffs(t2)
    return rodrigues_of(x, y, z, t2, a, b)


def rodrigues_coeffs(t2: float) -> tuple[float, float]:
    """Rodrigues' a = sin(t)/t and b = (1 - cos(t))/t^2 for t^2 = |phi|^2 (rad^2)."""
    if t2 < 1e-16:
        return 1.0 - t2 / 6.0, 0.5 - t2 / 24.0  # Taylor terms: exact to rounding here
    t = math.sqrt(t2)
    return math.sin(t) / t, (1.0 - math.cos(t)) / t2


def rodrigues_of(x: float, y: float, z: float, t2: float, a: float, b: float
                 ) -> tuple[float, ...]:
    """I + a K + b K^2 with K = hat(phi), K^2 = phi phi^T - t2 I (2.23), for phi = (x, y, z),
    t2 = |phi|^2 and rodrigues_coeffs' (a, b): the products and sums only (the compiled
    lanes take the sine and cosine apart and vectorise these)."""
    return (1.0 + b * (x * x - t2), -a * z + b * x * y, a * y + b * x * z,
            a * z + b * x * y, 1.0 + b * (y * y - t2), -a * x + b * y * z,
            -a * y + b * x * z, a * x + b * y * z, 1.0 + b * (z * z - t2))


def exp(phi: Vec3) -> Mat3:
    """Rodrigues' formula (2.23) as a 3x3 numpy matrix."""
    return np.array(rodrigues(phi)).reshape(3, 3)


def log(R: Mat3) -> Vec3:
    """Rotation vector phi with exp(phi) == R and |phi| in [0, pi]."""
    cos_t = min(1.0, max(-1.0, 0.5 * (float(np.trace(R)) - 1.0)))
    w = vee(R - R.T)  # 2 sin(theta) n
    # atan2 keeps theta accurate near 0 and near pi, where acos of the trace alone is not.
    theta = math.atan2(0.5 * float(np.linalg.norm(w)), cos_t)
    if theta < 1e-6:
        return 0.5 * w * (1.0 + theta**2 / 6.0)
    if math.pi - theta < 1e-2:
        # Near pi the skew part vanishes; read the axis from the symmetric part,
        # (R + R^T)/2 = cos(theta) I + (1 - cos(theta)) n n^T.
        B = (0.5 * (R + R.T) - cos_t * _EYE3) / (1.0 - cos_t)
        k = int(np.argmax(np.diag(B)))
        n = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
        n /= np.linalg.norm(n)
        # Fix the sign with the (small) skew part when it is informative.
        if float(w @ n) < 0.0:
            n = -n
        return theta * n
    return (theta / (2.0 * math.sin(theta))) * w


def angle_between(X: Mat3, Y: Mat3) -> float:
    """Rotation angle theta in [0, pi] of X^T Y (2.26 gives |vee(skew)| = sin theta)."""
    cos_t = 0.5 * (float(np.trace(X.T @ Y)) - 1.0)
    sin_t = float(np.linalg.norm(vee(X.T @ Y - Y.T @ X) / 2.0))
    return math.atan2(sin_t, min(1.0, max(-1.0, cos_t)))


def euler_zyx_to_R(roll: float, pitch: float, yaw: float) -> Mat3:
    """R = exp(yaw e3) exp(pitch e2) exp(roll e1) (2.31-2.33); angles in rad."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def R_to_euler_zyx(R: Mat3) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad with pitch in [-pi/2, pi/2]; at gimbal lock roll is set to 0."""
    # The inverse map of 2.1.26: pitch = atan2(-R31, sqrt(R32^2 + R33^2)). asin(-R31) loses
    # half the digits near +-pi/2, and a test on |R31| cannot resolve cos(pitch) below ~1e-6.
    cp = math.hypot(float(R[2, 1]), float(R[2, 2]))
    pitch = math.atan2(-float(R[2, 0]), cp)
    if cp < 1e-8:
        roll = 0.0
        yaw = math.atan2(-float(R[0, 1]), float(R[1, 1]))
    else:
        roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
        yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return roll, pitch, yaw


def quat_to_R(q: np.ndarray) -> Mat3:
    """Rotation matrix of the quaternion q = (w, x, y, z) (normalised first)."""
    q = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(q))
    if not n > 0.0 or not math.isfinite(n):
        raise ValueError("quaternion has zero or non-finite norm")
    return np.array(quat.quat_to_mat(q / n)).reshape(3, 3)


def R_to_quat(R: Mat3) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of R (Shepperd's method, stable everywhere)."""
    return np.array(quat.mat_to_quat(np.asarray(R, dtype=float).ravel().tolist()))


def orthonormalize(R: Mat3) -> Mat3:
    """Nearest rotation matrix to R in the Frobenius norm (SVD projection, det = +1)."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, float(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def is_rotation(R: Mat3, tol: float = 1e-9) -> bool:
    """True when R^T R == I and det R == 1 within tol."""
    return bool(
        np.allclose(R.T @ R, _EYE3, atol=tol) and abs(float(np.linalg.det(R)) - 1.0) < tol
    )
