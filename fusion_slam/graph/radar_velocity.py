"""Radar ego-velocity from one frame of Doppler detections.

Two estimators, both returning a :class:`VelocityMeasurement` (or None for an empty or too-sparse
frame, never a zero):

- ``median``: the paper's Algorithm 1. Keep detections with ``|theta| < theta_v`` where
  ``theta = atan(x / y)`` (TI frame: x right, y forward), project each Doppler onto the boresight
  (``v_d / cos theta``) and take the median. Doppler is positive when receding, so flying forward a
  static point ahead has a negative Doppler and the forward speed is ``-median(v_d / cos theta)``.
  The lateral component is not observed; it is returned as 0 with the pseudo-measurement sigma
  ``median_lateral_sigma_m_s`` (the paper's assumption that the sensor moves along its boresight).
- ``ransac``: least squares of the sensor velocity ``v_s`` (2D, or 3D with ``fit_3d``) to every
  Doppler reading of a static world, ``v_d,i = -u_i . v_s`` with ``u_i`` the unit line of sight,
  with RANSAC (MSAC scoring) rejecting moving targets and multipath; the covariance is
  ``s^2 (A^T A)^-1`` from the inlier residuals (``s`` floored at ``doppler_sigma_floor_m_s``).
  A 3D fit of a frame without elevation spread (a 2D radar: every z = 0) falls back to 2D.

Both add ``velocity_sigma_floor_m_s`` in quadrature to each axis (unmodelled errors: timing, a
non-rigid scene). The body-frame velocity is that of the body origin: the radar sees
``v_sensor = v_body + omega x l`` with ``l`` the translation of ``radar_to_body``, so the lever-arm
term is removed with the gyro yaw rate.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from fusion_slam import FusionSlamError
from fusion_slam._jit import NJIT
from fusion_slam.config.odometry import OdometryConfig

log = logging.getLogger(__name__)

ESTIMATORS = ("median", "ransac")
_MIN_RANGE_M = 1e-3
_MAX_CONDITION = 1e6  # of A^T A: beyond this the lines of sight do not constrain every axis
_MAX_CONDITION_3D = 1e4  # a 3D fit falls back to 2D when the elevations barely differ


class RadarVelocityError(FusionSlamError):
    """Radar detections or the radar extrinsic are malformed."""


@dataclass(frozen=True)
class VelocityMeasurement:
    """One frame's ego-velocity estimate.

    ``velocity_radar_m_s`` (3,): the sensor's velocity in the radar frame (TI: x right, y forward,
    z up; z is 0 unless fitted in 3D). ``velocity_body_m_s`` (2,): the body origin's velocity in
    the body frame (x forward, y left), lever arm removed. ``cov_body`` (2, 2) and ``cov_radar``
    (3, 3) in (m/s)^2, with the ``velocity_sigma_floor_m_s`` added; ``fit_cov_body`` (2, 2): the
    fit's own covariance without it (what the Doppler residuals say). ``inlier_ratio``: inliers /
    usable detections; ``residual_rms_m_s``: RMS
    Doppler residual over inliers; ``n_used``: detections the estimate rests on; ``inliers`` (n,):
    mask over the input detections.
    """

    velocity_radar_m_s: np.ndarray
    velocity_body_m_s: np.ndarray
    cov_body: np.ndarray
    cov_radar: np.ndarray
    inlier_ratio: float
    residual_rms_m_s: float
    n_used: int
    n_total: int
    estimator: str
    inliers: np.ndarray = field(repr=False)
    fit_cov_body: np.ndarray = field(repr=False)


def check_extrinsic(radar_to_body: np.ndarray) -> np.ndarray:
    """Return ``radar_to_body`` as a float (4, 4) array; raise if it is not a rigid transform."""
    t = np.asarray(radar_to_body, dtype=np.float64)
    if t.shape != (4, 4):
        raise RadarVelocityError(f"radar_to_body must be 4x4, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise RadarVelocityError("radar_to_body contains NaN or inf")
    rot = t[:3, :3]
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-5) or np.linalg.det(rot) < 0:
        raise RadarVelocityError("radar_to_body rotation is not a proper rotation matrix")
    return t


def median_heading_speed(
    x_m: np.ndarray, y_m: np.ndarray, doppler_m_s: np.ndarray, valid_angle_deg: float
) -> tuple[float, np.ndarray]:
    """The paper's Algorithm 1: forward (boresight) speed in m/s, and the mask of used detections.

    ``theta = atan(x / y)`` (TI frame); detections behind the sensor (``y <= 0``) are never used.
    Returns ``(nan, mask)`` when no detection is in the valid angle range.
    """
    theta = np.arctan2(x_m, y_m)
    mask = (np.abs(theta) < np.deg2rad(valid_angle_deg)) & (y_m > 0)
    if not np.any(mask):
        return float("nan"), mask
    projected = doppler_m_s[mask] / np.cos(theta[mask])
    return float(-np.median(projected)), mask


def lines_of_sight(points: np.ndarray, dims: int) -> np.ndarray:
    """Unit vectors (n, dims) from the sensor to ``points`` (n, 3); the first ``dims`` components
    of the 3D unit vector (so a 2D fit assumes no vertical sensor velocity)."""
    rng = np.linalg.norm(points, axis=1, keepdims=True)
    return (points / rng)[:, :dims]


def fit_ego_velocity(units: np.ndarray, doppler_m_s: np.ndarray) -> np.ndarray:
    """Least-squares sensor velocity ``v`` (dims,) with ``doppler = -units @ v`` (static points)."""
    sol, *_ = np.linalg.lstsq(-units, doppler_m_s, rcond=None)
    return sol


def ransac_ego_velocity(
    units: np.ndarray,
    doppler_m_s: np.ndarray,
    iterations: int,
    threshold_m_s: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """RANSAC (MSAC scoring) over minimal sets of ``dims`` detections: the inlier mask (n,).

    ``iterations`` minimal sets of distinct detections are drawn from ``rng``; each is solved
    exactly, scored by ``sum(min(r^2, threshold^2))`` over every detection, and the best
    hypothesis is refined twice by least squares on its inliers (numba kernel
    :func:`_ransac_inliers`; its numpy twin is ``tests/naive_radar_velocity.py``).
    """
    n, dims = units.shape
    return _ransac_inliers(
        np.ascontiguousarray(units, dtype=np.float64),
        np.ascontiguousarray(doppler_m_s, dtype=np.float64),
        _draw_minimal_sets(rng, n, dims, iterations),
        float(threshold_m_s),
    )


def _draw_minimal_sets(rng: np.random.Generator, n: int, dims: int, iterations: int) -> np.ndarray:
    """(iterations, dims) int64 sets of ``dims`` distinct indices below ``n`` (fewer columns
    when ``n < dims``), each set the first ``dims`` of a random permutation drawn from ``rng``."""
    order = np.argsort(rng.random((iterations, n)), axis=1)
    return np.ascontiguousarray(order[:, :dims], dtype=np.int64)


@functools.lru_cache(maxsize=512)
def _minimal_sets(n: int, dims: int, iterations: int, seed: int) -> np.ndarray:
    """The (iterations, dims) minimal sets :func:`ransac_ego_velocity` draws for ``n``
    detections from ``np.random.default_rng(seed)`` (cached: read-only)."""
    idx = _draw_minimal_sets(np.random.default_rng(seed), n, dims, iterations)
    idx.flags.writeable = False
    return idx


@njit(**NJIT)
def _condition(sym: np.ndarray) -> float:
    """2-norm condition number of a symmetric positive semi-definite matrix (its largest over its
    smallest eigenvalue; inf when singular): ``np.linalg.cond`` without the SVD's overhead."""
    ev = np.linalg.eigvalsh(sym)
    if not ev[0] > 0.0:
        return np.inf
    return ev[-1] / ev[0]


@njit(**NJIT)
def _solve_small(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> float:
    """Solve ``a x = b`` (d <= 3) in place by Gaussian elimination with partial pivoting (as
    LAPACK's getrf / getrs); ``a`` and ``b`` are overwritten. Returns det(a) (0: singular, x
    untouched)."""
    d = a.shape[0]
    det = 1.0
    for c in range(d):
        p = c
        for r in range(c + 1, d):
            if abs(a[r, c]) > abs(a[p, c]):
                p = r
        if a[p, c] == 0.0:
            return 0.0
        if p != c:
            det = -det
            for j in range(d):
                a[c, j], a[p, j] = a[p, j], a[c, j]
            b[c], b[p] = b[p], b[c]
        det *= a[c, c]
        for r in range(c + 1, d):
            f = a[r, c] / a[c, c]
            for j in range(c, d):
                a[r, j] -= f * a[c, j]
            b[r] -= f * b[c]
    for r in range(d - 1, -1, -1):
        acc = b[r]
        for j in range(r + 1, d):
            acc -= a[r, j] * x[j]
        x[r] = acc / a[r, r]
    return det


@njit(**NJIT)
def _ransac_inliers(
    units: np.ndarray, doppler: np.ndarray, idx: np.ndarray, threshold: float
) -> np.ndarray:
    """MSAC over the minimal sets ``idx`` (k, d) of ``doppler = -units @ v``; the inlier mask (n,)
    of the best hypothesis after two least-squares refits on its inliers (all False when every
    minimal set is degenerate, |det| <= 1e-3, or there are fewer than d detections or fewer than
    d indices per set)."""
    n, d = units.shape
    k = idx.shape[0]
    if n < d or idx.shape[1] < d:
        return np.zeros(n, dtype=np.bool_)
    thr2 = threshold * threshold
    a = np.empty((d, d))
    rhs = np.empty(d)
    v = np.empty(d)
    best = np.zeros(d)
    best_cost = np.inf
    found = False
    for h in range(k):
        for r in range(d):
            for c in range(d):
                a[r, c] = -units[idx[h, r], c]
            rhs[r] = doppler[idx[h, r]]
        det = _solve_small(a, rhs, v)
        if not abs(det) > 1e-3:
            continue
        cost = 0.0
        for i in range(n):
            res = doppler[i]
            for c in range(d):
                res += v[c] * units[i, c]
            cost += min(res * res, thr2)
        if cost < best_cost:
            best_cost = cost
            best[:] = v
            found = True
    inliers = np.zeros(n, dtype=np.bool_)
    if not found:
        return inliers
    for refit in range(3):
        m = 0
        for i in range(n):
            res = doppler[i]
            for c in range(d):
                res += best[c] * units[i, c]
            inliers[i] = abs(res) < threshold
            m += inliers[i]
        if refit == 2 or m < d:
            break
        # least squares on the inliers: (A^T A) v = A^T doppler with A = -units[inliers]
        for r in range(d):
            rhs[r] = 0.0
            for c in range(d):
                a[r, c] = 0.0
        for i in range(n):
            if inliers[i]:
                for r in range(d):
                    rhs[r] -= units[i, r] * doppler[i]
                    for c in range(d):
                        a[r, c] += units[i, r] * units[i, c]
        if _solve_small(a, rhs, v) == 0.0:
            break
        best[:] = v
    return inliers


@dataclass(frozen=True, kw_only=True)
class RadarVelocityEstimator:
    """Configured ego-velocity estimator; call it on one frame of detections.

    Plain settings, all required (see :class:`OdometryConfig` for their meaning, units and
    values); build it with :meth:`from_config`.
    """

    radar_to_body: np.ndarray
    estimator: str
    valid_angle_deg: float
    min_detections: int
    ransac_iterations: int
    ransac_threshold_m_s: float
    min_inlier_ratio: float
    fit_3d: bool
    vertical_speed_sigma_m_s: float
    doppler_sigma_floor_m_s: float
    velocity_sigma_floor_m_s: float
    median_lateral_sigma_m_s: float
    seed: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "radar_to_body", check_extrinsic(self.radar_to_body))
        if self.estimator not in ESTIMATORS:
            raise RadarVelocityError(
                f"velocity estimator must be one of {ESTIMATORS}, got '{self.estimator}'"
            )

    @classmethod
    def from_config(
        cls, config: OdometryConfig, radar_to_body: np.ndarray
    ) -> RadarVelocityEstimator:
        """Estimator with the settings of ``config`` and the ``radar_to_body`` (4, 4) extrinsic."""
        return cls(
            radar_to_body=radar_to_body,
            estimator=config.velocity_estimator,
            valid_angle_deg=config.valid_angle_deg,
            min_detections=config.min_detections,
            ransac_iterations=config.ransac_iterations,
            ransac_threshold_m_s=config.ransac_threshold_m_s,
            min_inlier_ratio=config.min_inlier_ratio,
            fit_3d=config.velocity_fit_3d,
            vertical_speed_sigma_m_s=config.vertical_speed_sigma_m_s,
            doppler_sigma_floor_m_s=config.doppler_sigma_floor_m_s,
            velocity_sigma_floor_m_s=config.radar_velocity_sigma_m_s,
            median_lateral_sigma_m_s=config.median_lateral_sigma_m_s,
            seed=config.ransac_seed,
        )

    def __call__(
        self, detections: np.ndarray, yaw_rate_rad_s: float = 0.0
    ) -> VelocityMeasurement | None:
        """Estimate the ego-velocity of one frame (:data:`RADAR_DETECTION_DTYPE` array).

        ``yaw_rate_rad_s``: body yaw rate (CCW, bias-corrected gyro z) for the lever-arm term.
        None when the frame is empty, too sparse, degenerate or has too few inliers.
        """
        names = getattr(getattr(detections, "dtype", None), "names", None) or ()
        missing = [f for f in ("x_m", "y_m", "z_m", "doppler_m_s") if f not in names]
        if missing:
            raise RadarVelocityError(f"radar detections lack field(s) {missing}")
        n_total = int(detections.shape[0])
        if n_total == 0:
            return None
        pts = np.stack([detections["x_m"], detections["y_m"], detections["z_m"]], axis=1).astype(
            np.float64
        )
        dop = np.asarray(detections["doppler_m_s"], dtype=np.float64)
        usable = np.all(np.isfinite(pts), axis=1) & np.isfinite(dop)
        usable &= np.linalg.norm(np.where(np.isfinite(pts), pts, 0.0), axis=1) > _MIN_RANGE_M
        if not usable.all():
            log.debug("dropping %d non-finite or zero-range detections", int((~usable).sum()))
        if usable.sum() < self.min_detections:
            return None
        if self.estimator == "median":
            return self._median(pts, dop, usable, n_total, yaw_rate_rad_s)
        return self._ransac(pts, dop, usable, n_total, yaw_rate_rad_s)

    def _median(
        self, pts: np.ndarray, dop: np.ndarray, usable: np.ndarray, n_total: int, wz: float
    ) -> VelocityMeasurement | None:
        p, d = pts[usable], dop[usable]
        speed, used = median_heading_speed(p[:, 0], p[:, 1], d, self.valid_angle_deg)
        n_used = int(used.sum())
        if n_used < self.min_detections:
            return None
        theta = np.arctan2(p[:, 0], p[:, 1])
        resid = d + speed * np.cos(theta)  # Algorithm 1's model: v_d = -v_h cos(theta)
        inl = np.abs(resid) < self.ransac_threshold_m_s
        inl &= p[:, 1] > 0
        projected = d[used] / np.cos(theta[used])
        mad_sigma = 1.4826 * float(np.median(np.abs(projected + speed)))
        fwd_sigma = 1.2533 * max(mad_sigma, self.doppler_sigma_floor_m_s) / np.sqrt(n_used)
        cov_radar = np.diag([self.median_lateral_sigma_m_s**2, fwd_sigma**2, 0.0])
        return self._finish(
            np.array([0.0, speed, 0.0]), cov_radar, usable, inl, resid, n_used, n_total, wz
        )

    def _ransac(
        self, pts: np.ndarray, dop: np.ndarray, usable: np.ndarray, n_total: int, wz: float
    ) -> VelocityMeasurement | None:
        dims = 3 if self.fit_3d else 2
        u3 = lines_of_sight(pts[usable], 3)
        if dims == 3 and _condition(u3.T @ u3) > _MAX_CONDITION_3D:
            log.debug("no elevation spread in this frame: 2D fit instead of 3D")
            dims = 2
        units = np.ascontiguousarray(u3[:, :dims])
        d = dop[usable]
        # every frame draws from a generator seeded alike: the minimal sets depend on n only
        idx = _minimal_sets(d.size, dims, self.ransac_iterations, self.seed)
        inl = _ransac_inliers(units, d, idx, float(self.ransac_threshold_m_s))
        m = int(inl.sum())
        if m < max(self.min_detections, dims + 1) or m / d.size < self.min_inlier_ratio:
            return None
        a = -units[inl]
        ata = a.T @ a
        if dims == 3 and _condition(ata[:2, :2]) > _MAX_CONDITION:  # 2D: checked below
            return None
        # 3D: the prior vz ~ N(0, vertical_speed_sigma_m_s^2) in the normal equations, in units
        # of the Doppler variance (a frame with little elevation spread falls back on the prior)
        prior = np.zeros((dims, dims))
        s2 = self.doppler_sigma_floor_m_s**2
        for _ in range(2 if dims == 3 else 1):
            if dims == 3:
                prior[2, 2] = s2 / self.vertical_speed_sigma_m_s**2
            normal = ata + prior
            if _condition(normal) > _MAX_CONDITION:
                return None
            v = np.linalg.solve(normal, a.T @ d[inl])
            resid = d + units @ v
            s2 = float(np.sum(resid[inl] ** 2) / max(m - dims, 1))
            s2 = max(s2, self.doppler_sigma_floor_m_s**2)
        cov = np.zeros((3, 3))
        cov[:dims, :dims] = s2 * np.linalg.inv(normal)
        vel = np.zeros(3)
        vel[:dims] = v
        return self._finish(vel, cov, usable, inl, resid, m, n_total, wz)

    def _finish(
        self,
        vel_radar: np.ndarray,
        cov_radar: np.ndarray,
        usable: np.ndarray,
        inl: np.ndarray,
        resid: np.ndarray,
        n_used: int,
        n_total: int,
        wz: float,
    ) -> VelocityMeasurement:
        floor = self.velocity_sigma_floor_m_s**2
        fitted_z = cov_radar[2, 2] > 0.0
        rot = self.radar_to_body[:3, :3]
        fit_cov_body = (rot @ cov_radar @ rot.T)[:2, :2]
        cov_radar = cov_radar + np.diag([floor, floor, floor if fitted_z else 0.0])
        lever = self.radar_to_body[:3, 3]
        omega_x_l = np.array([-wz * lever[1], wz * lever[0], 0.0])
        vel_body = rot @ vel_radar - omega_x_l
        cov_body = (rot @ cov_radar @ rot.T)[:2, :2]
        mask = np.zeros(usable.shape[0], dtype=bool)
        mask[np.nonzero(usable)[0][inl]] = True
        n_inl = int(inl.sum())
        rms = float(np.sqrt(np.mean(resid[inl] ** 2))) if n_inl else float("nan")
        return VelocityMeasurement(
            velocity_radar_m_s=vel_radar,
            velocity_body_m_s=vel_body[:2].copy(),
            cov_body=0.5 * (cov_body + cov_body.T),
            cov_radar=cov_radar,
            inlier_ratio=n_inl / int(usable.sum()),
            residual_rms_m_s=rms,
            n_used=n_used,
            n_total=n_total,
            estimator=self.estimator,
            inliers=mask,
            fit_cov_body=0.5 * (fit_cov_body + fit_cov_body.T),
        )


def estimate_ego_velocity(
    detections: np.ndarray,
    config: OdometryConfig,
    radar_to_body: np.ndarray,
    yaw_rate_rad_s: float = 0.0,
) -> VelocityMeasurement | None:
    """One-shot convenience: :class:`RadarVelocityEstimator` from ``config``, called once."""
    return RadarVelocityEstimator.from_config(config, radar_to_body)(detections, yaw_rate_rad_s)


__all__ = [
    "ESTIMATORS",
    "RadarVelocityError",
    "RadarVelocityEstimator",
    "VelocityMeasurement",
    "check_extrinsic",
    "estimate_ego_velocity",
    "fit_ego_velocity",
    "lines_of_sight",
    "median_heading_speed",
    "ransac_ego_velocity",
]
