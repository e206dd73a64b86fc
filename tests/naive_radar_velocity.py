"""Plain numpy twin of the radar ego-velocity RANSAC kernel (``fusion_slam.graph.radar_velocity``)."""

from __future__ import annotations

import numpy as np


def ransac_inliers_numpy(
    units: np.ndarray, doppler_m_s: np.ndarray, idx: np.ndarray, threshold_m_s: float
) -> np.ndarray:
    """MSAC over the minimal sets ``idx`` (k, dims), all solved at once, the best refined twice by
    ``lstsq`` on its inliers: the reference twin of ``_ransac_inliers``. The inlier mask (n,)."""
    n, dims = units.shape
    a = -units[idx]  # (k, dims, dims)
    b = doppler_m_s[idx]  # (k, dims)
    ok = np.abs(np.linalg.det(a)) > 1e-3
    if not np.any(ok):
        return np.zeros(n, dtype=bool)
    v = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]  # (k', dims)
    resid = doppler_m_s[None, :] + v @ units.T  # (k', n)
    cost = np.minimum(resid**2, threshold_m_s**2).sum(axis=1)
    best = v[int(np.argmin(cost))]
    inliers = np.abs(doppler_m_s + units @ best) < threshold_m_s
    for _ in range(2):
        if inliers.sum() < dims:
            break
        best, *_ = np.linalg.lstsq(-units[inliers], doppler_m_s[inliers], rcond=None)
        inliers = np.abs(doppler_m_s + units @ best) < threshold_m_s
    return inliers
