"""SE(2) pose algebra on (x, y, yaw) arrays, in GTSAM's Pose2 conventions.

Poses are (x, y, yaw) with yaw wrapped to (-pi, pi]; ``compose(a, b)`` is ``a (+) b`` (``b``
expressed in ``a``'s frame) and broadcasts over leading axes. Covariances are in local coordinates
(x, y, theta) with the noise on the right, as GTSAM's ``BetweenFactorPose2`` uses them.
"""

from __future__ import annotations

import math

import numpy as np

from fusion_slam.types import wrap_angle


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """SE(2) ``a (+) b`` for poses (x, y, yaw); broadcasts over leading axes."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack(
        [
            a[..., 0] + c * b[..., 0] - s * b[..., 1],
            a[..., 1] + s * b[..., 0] + c * b[..., 1],
            wrap_angle(a[..., 2] + b[..., 2]),
        ],
        axis=-1,
    )


def inverse(pose: np.ndarray) -> np.ndarray:
    """SE(2) inverse of one (x, y, yaw) pose."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    return np.array([-c * x - s * y, s * x - c * y, -th])


def adjoint_of_inverse(delta: np.ndarray) -> np.ndarray:
    """GTSAM's Pose2 AdjointMap of delta^-1 (local coordinates x, y, theta)."""
    c, s = math.cos(delta[2]), math.sin(delta[2])
    ix, iy, _ = inverse(delta)
    return np.array([[c, s, iy], [-s, c, -ix], [0.0, 0.0, 1.0]])


def compose_covariance(cov_ab: np.ndarray, pose_bc: np.ndarray, cov_bc: np.ndarray) -> np.ndarray:
    """Covariance (3, 3) of ``T_ab (+) T_bc`` from independent ``cov_ab`` and ``cov_bc``:
    ``Ad(T_bc^-1) cov_ab Ad(T_bc^-1)^T + cov_bc``."""
    ad = adjoint_of_inverse(pose_bc)
    out = ad @ np.asarray(cov_ab) @ ad.T + np.asarray(cov_bc)
    return 0.5 * (out + out.T)


__all__ = ["adjoint_of_inverse", "compose", "compose_covariance", "inverse"]
