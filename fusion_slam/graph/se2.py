"""SE(2) pose algebra on (x, y, yaw) arrays, in GTSAM's Pose2 conventions.

Poses are (x, y, yaw) with yaw wrapped to (-pi, pi]; ``compose(a, b)`` is ``a (+) b`` (``b``
expressed in ``a``'s frame) and broadcasts over leading axes. Covariances are in local coordinates
(x, y, theta) with the noise on the right, as GTSAM's ``BetweenFactorPose2`` uses them.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from fusion_slam.types import wrap_angle


def check_covariance(
    cov: np.ndarray, what: str, error: type[Exception], shape: tuple[int, int] | None = None
) -> np.ndarray:
    """``cov`` as a symmetric float array (``0.5 (cov + cov^T)``); raise ``error`` naming ``what``
    unless it is square (of ``shape`` when given), finite, symmetric and positive definite."""
    cov = np.asarray(cov, dtype=np.float64)
    if shape is not None and cov.shape != shape:
        raise error(f"{what} must have shape {shape}, got {cov.shape}")
    if cov.ndim != 2 or cov.shape[0] != cov.shape[1]:
        raise error(f"{what} must be a square matrix, got shape {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise error(f"{what} contains NaN or inf")
    sym = 0.5 * (cov + cov.T)
    # np.allclose(sym, cov, rtol=1e-6, atol=1e-12) without its overhead (a hot path: every
    # radar velocity and odometry covariance passes here)
    if not np.all(np.abs(sym - cov) <= 1e-12 + 1e-6 * np.abs(cov)):
        raise error(f"{what} is not symmetric")
    if np.linalg.eigvalsh(sym).min() <= 0.0:
        raise error(f"{what} is not positive definite")
    return sym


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


def fuse_measurements(
    z1: np.ndarray, info1: np.ndarray, z2: np.ndarray, info2: np.ndarray, iterations: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """Fuse two independent measurements (x, y, yaw) of one relative pose, with information
    matrices (3, 3) in GTSAM's local coordinates, into one: ``(z, info)`` where ``z`` minimises
    the two between-factor costs ``|Log(z_i^-1 h)|^2_{info_i}`` (Gauss-Newton from ``z1``) and
    ``info`` is their Hessian there. One between factor on ``z`` then has the optimum and the
    curvature of the two factors together."""
    measured = [gtsam.Pose2(*np.asarray(z, dtype=np.float64)) for z in (z1, z2)]
    infos = [np.asarray(i, dtype=np.float64) for i in (info1, info2)]
    h = measured[0]
    for _ in range(iterations):
        hessian, gradient = np.zeros((3, 3)), np.zeros(3)
        for z, info in zip(measured, infos):
            error = z.between(h)
            jac = gtsam.Pose2.LogmapDerivative(error)  # d Log(z^-1 h Exp(d)) / dd at d = 0
            hessian += jac.T @ info @ jac
            gradient += jac.T @ info @ gtsam.Pose2.Logmap(error)
        step = -np.linalg.solve(hessian, gradient)
        h = h.compose(gtsam.Pose2.Expmap(step))
        if np.max(np.abs(step)) < 1e-12:
            break
    return np.array([h.x(), h.y(), h.theta()]), 0.5 * (hessian + hessian.T)


__all__ = ["adjoint_of_inverse", "compose", "compose_covariance", "fuse_measurements", "inverse"]
