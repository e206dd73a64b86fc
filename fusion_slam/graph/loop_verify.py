"""Geometric verification of loop-closure proposals: registration of local radar submaps.

A proposal "node ``query`` looks like node ``match``" is checked by registering the query's local
submap (its radar points and those of its +- ``loop.submap_radius_nodes`` neighbours, moved into the
query's frame with the current pose estimate) onto the match's submap: a correlative search
(``fusion_slam.graph.correlative``) around the current relative estimate finds the best pose and
the best pose a place away (the ambiguity: aliased aisles), then Open3D point-to-point ICP on the
z = 0 plane refines it (without the search: ICP from the estimate, a coarse then a fine pass).
Accepted only when the place is unambiguous (``max_ambiguity``), with enough
inliers, a high enough fitness (inliers / source points), a small inlier RMSE, and a correction
to the seed within a gate (``loop.max_correction_m``, narrowed by the caller to what the current
pose uncertainty allows), and registered poses no further apart than ``max_separation_m`` (a
loop closure joins two visits of the *same place*: overlapping radar submaps of nodes metres
apart are consistent but are not a revisit). The measured relative pose (the query's pose in
the match's frame) comes from the registration, projected onto SE(2).

A good registration whose place is rejected (ambiguous, outside the gate, too far apart) is
still a measurement of the *relative heading* -- the places it confuses are parallel aisles -- and
is returned ``heading_only`` for a yaw-only factor (``GraphConfig.heading.sigma_rad``).

Every searched registration reports its position covariance: the spread of the search's near-best
poses (``fusion_slam.graph.correlative``) plus ``loop.sigma_xy_m`` squared (ICP's own noise).
An ambiguous place whose near-best poses lie along a ridge -- a corridor, the trail of floor
clutter the flight left -- is determined across the ridge and not along it (how far along, the
search window truncates: along-ridge errors reach 6 m in an office corridor). With a sigma
across at most ``ridge_max_sigma_m``, a correction inside the gate across the ridge, and no
more than ``max_separation_m`` apart across it, its heading factor is a *ridge* factor: it also
fixes the position across the ridge with that sigma, the position along it stays free. It is
still not a closure (the two places may lie metres apart along the corridor).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fusion_slam.config.graph import GraphConfig
from fusion_slam.graph.correlative import CorrelativeError, correlative_search
from fusion_slam.types import wrap_angle

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VerificationResult:
    """Verdict of one proposal. ``relative_xyyaw``: query pose in the match frame (from ICP when
    registration ran, else the seed); ``correction_m`` / ``correction_rad``: ICP minus seed."""

    accepted: bool
    reason: str
    relative_xyyaw: np.ndarray
    fitness: float = float("nan")
    rmse_m: float = float("nan")
    n_inliers: int = 0
    correction_m: float = float("nan")
    correction_rad: float = float("nan")
    ambiguity: float = float("nan")  # correlative search: second-best / best place score
    heading_only: bool = False  # rejected as a place, but the relative heading is reliable
    ridge: bool = False  # heading_only, and the position across the ridge is fixed too
    covariance_xy: np.ndarray | None = None  # (2, 2) position covariance, match frame (m^2)
    yaw_spread_rad: float = float("nan")  # correlative search: near-best rotations' spread

    def axes(self) -> tuple[float, float, float]:
        """(sigma across, sigma along (m), along-axis direction in the match frame (rad)) of
        ``covariance_xy``; NaNs without one."""
        if self.covariance_xy is None:
            return (float("nan"),) * 3
        return ridge_axes(self.covariance_xy)


def ridge_axes(cov_xy: np.ndarray) -> tuple[float, float, float]:
    """(sigma across, sigma along (m), direction of the along axis (rad, in (-pi/2, pi/2]))
    of a (2, 2) position covariance: the square roots of its eigenvalues."""
    values, vectors = np.linalg.eigh(np.asarray(cov_xy, dtype=np.float64))
    along = vectors[:, 1]
    yaw = float(np.arctan2(along[1], along[0]))
    if yaw <= -np.pi / 2 or yaw > np.pi / 2:
        yaw = float(wrap_angle(yaw + np.pi))
    lo, hi = np.sqrt(np.maximum(values, 0.0))
    return float(lo), float(hi), yaw


def pose_matrix(pose_xyyaw: np.ndarray) -> np.ndarray:
    """(x, y, yaw) -> 4x4 homogeneous transform (rotation about z)."""
    c, s = np.cos(pose_xyyaw[2]), np.sin(pose_xyyaw[2])
    t = np.eye(4)
    t[:2, :2] = [[c, -s], [s, c]]
    t[:2, 3] = pose_xyyaw[:2]
    return t


def matrix_pose(t: np.ndarray) -> np.ndarray:
    """4x4 transform -> (x, y, yaw), projecting the rotation onto yaw."""
    return np.array([t[0, 3], t[1, 3], np.arctan2(t[1, 0], t[0, 0])])


def relative_pose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose ``b`` expressed in the frame of pose ``a`` (both (x, y, yaw))."""
    c, s = np.cos(a[2]), np.sin(a[2])
    d = np.asarray(b[:2]) - np.asarray(a[:2])
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], wrap_angle(b[2] - a[2])])


def transform_points(points_xy: np.ndarray, pose_xyyaw: np.ndarray) -> np.ndarray:
    """Points (k, 2) in the frame at ``pose_xyyaw`` -> the parent frame (eq. (11)
    `wallrottrans`)."""
    c, s = np.cos(pose_xyyaw[2]), np.sin(pose_xyyaw[2])
    return points_xy @ np.array([[c, s], [-s, c]]) + np.asarray(pose_xyyaw[:2])


def submap(
    center: int, poses: np.ndarray, points: Sequence[np.ndarray], radius_nodes: int
) -> np.ndarray:
    """Radar points of nodes ``center +- radius_nodes`` in ``center``'s frame, (k, 2)."""
    lo, hi = max(0, center - radius_nodes), min(len(points), center + radius_nodes + 1)
    parts = []
    for k in range(lo, hi):
        if points[k].shape[0]:
            parts.append(transform_points(points[k], relative_pose(poses[center], poses[k])))
    return np.concatenate(parts) if parts else np.zeros((0, 2))


class IcpLoopVerifier:
    """ICP verification of proposals (Open3D point-to-point, planar); settings in SI units, all
    required (their values live in :class:`~fusion_slam.config.graph.LoopConfig`: build it with
    :meth:`from_config`)."""

    def __init__(
        self,
        *,
        max_distance_m: float,
        min_fitness: float,
        max_rmse_m: float,
        min_inliers: int,
        submap_radius_nodes: int,
        max_correction_m: float,
        max_correction_deg: float,
        max_iterations: int,
        coarse_factor: float,
        voxel_m: float,
        max_separation_m: float,
        search_window_m: float,
        search_yaw_deg: float,
        search_yaw_step_deg: float,
        search_resolution_m: float,
        max_ambiguity: float,
        ambiguity_separation_m: float,
        heading_only: bool,
        sigma_xy_m: float,
        ridge_max_sigma_m: float,
    ):
        self.max_distance_m = max_distance_m
        self.min_fitness = min_fitness
        self.max_rmse_m = max_rmse_m
        self.min_inliers = min_inliers
        self.submap_radius_nodes = submap_radius_nodes
        self.max_correction_m = max_correction_m
        self.max_correction_rad = np.deg2rad(max_correction_deg)
        self.max_iterations = max_iterations
        self.coarse_factor = coarse_factor
        self.voxel_m = voxel_m
        self.max_separation_m = max_separation_m
        self.search_window_m = search_window_m
        self.search_yaw_rad = np.deg2rad(search_yaw_deg)
        self.search_yaw_step_rad = np.deg2rad(search_yaw_step_deg)
        self.search_resolution_m = search_resolution_m
        self.max_ambiguity = max_ambiguity
        self.ambiguity_separation_m = ambiguity_separation_m
        self.heading_only = heading_only
        self.sigma_xy_m = sigma_xy_m
        self.ridge_max_sigma_m = ridge_max_sigma_m

    @classmethod
    def from_config(cls, config: GraphConfig, **overrides) -> IcpLoopVerifier:
        """Verifier with the ``icp_*`` / submap / correction settings of ``config``; keyword
        ``overrides`` replace single settings (constructor names)."""
        settings = dict(
            max_distance_m=config.loop.icp_max_distance_m,
            min_fitness=config.loop.icp_min_fitness,
            max_rmse_m=config.loop.icp_max_rmse_m,
            min_inliers=config.loop.icp_min_inliers,
            submap_radius_nodes=config.loop.submap_radius_nodes,
            max_correction_m=config.loop.max_correction_m,
            max_correction_deg=config.loop.max_correction_deg,
            max_iterations=config.loop.icp_max_iterations,
            coarse_factor=config.loop.icp_coarse_factor,
            voxel_m=config.loop.icp_voxel_m,
            max_separation_m=config.loop.max_separation_m,
            search_window_m=config.loop.search_window_m,
            search_yaw_deg=config.loop.search_yaw_deg,
            search_yaw_step_deg=config.loop.search_yaw_step_deg,
            search_resolution_m=config.loop.search_resolution_m,
            max_ambiguity=config.loop.max_ambiguity,
            ambiguity_separation_m=config.loop.ambiguity_separation_m,
            heading_only=config.heading.sigma_rad > 0,
            sigma_xy_m=config.loop.sigma_xy_m,
            ridge_max_sigma_m=config.loop.ridge_max_sigma_m,
        )
        return cls(**{**settings, **overrides})

    def verify(
        self,
        query: int,
        match: int,
        poses: np.ndarray,
        points: Sequence[np.ndarray],
        correction_gate_m: float | None = None,
    ) -> VerificationResult:
        """Verify "``query`` revisits ``match``" with current ``poses`` (n, 3) and per-node local
        radar points ``points[k]`` (k_i, 2). ``correction_gate_m``: the largest ICP correction
        the current uncertainty allows (the fixed ``max_correction_m`` caps it)."""
        seed = relative_pose(poses[match], poses[query])
        src = submap(query, poses, points, self.submap_radius_nodes)
        dst = submap(match, poses, points, self.submap_radius_nodes)
        return self.register(src, dst, seed, correction_gate_m)

    def register(
        self,
        src_xy: np.ndarray,
        dst_xy: np.ndarray,
        seed: np.ndarray,
        correction_gate_m: float | None = None,
        correction_gate_rad: float | None = None,
    ) -> VerificationResult:
        """Register source points (query frame) onto target points (match frame) from ``seed``
        (query pose in the match frame); the correction gates narrow ``max_correction_m`` /
        ``_deg``. A correlative search runs first when ``search_window_m`` > 0 (else a
        coarse ICP pass at ``coarse_factor`` x the distance), then fine ICP. A registration that
        is good but whose *place* is ambiguous or outside the gate is returned ``heading_only``
        (when ``heading_only`` is on): its rotation is still a measurement of the relative
        heading, since the places it confuses are parallel. Fewer than ``min_inliers`` points
        on either side: rejected before registration."""
        import open3d as o3d

        if min(src_xy.shape[0], dst_xy.shape[0]) < self.min_inliers:
            reason = f"too few points ({src_xy.shape[0]} / {dst_xy.shape[0]})"
            return VerificationResult(False, reason, np.asarray(seed))

        reg = o3d.pipelines.registration
        src, dst = _cloud(src_xy, self.voxel_m), _cloud(dst_xy, self.voxel_m)
        estimation = reg.TransformationEstimationPointToPoint()
        criteria = reg.ICPConvergenceCriteria(max_iteration=self.max_iterations)
        init = pose_matrix(seed)
        ambiguity = float("nan")
        yaw_spread = float("nan")
        cov_xy = None
        if self.search_window_m > 0:
            try:
                found = correlative_search(
                    src_xy,
                    dst_xy,
                    seed,
                    window_m=self.search_window_m,
                    yaw_window_rad=self.search_yaw_rad,
                    yaw_step_rad=self.search_yaw_step_rad,
                    resolution_m=self.search_resolution_m,
                    sigma_m=self.search_resolution_m,
                    separation_m=self.ambiguity_separation_m,
                    near_ratio=self.max_ambiguity,
                )
            except CorrelativeError as exc:
                return VerificationResult(False, f"search: {exc}", seed)
            ambiguity = found.ambiguity
            yaw_spread = found.yaw_spread_rad
            cov_xy = found.spread_cov_xy + np.eye(2) * self.sigma_xy_m**2
            init = pose_matrix(found.best_xyyaw)
        else:
            coarse = min(self.coarse_factor * self.max_distance_m, max(self.max_correction_m, 1e-3))
            if coarse > self.max_distance_m:
                init = reg.registration_icp(src, dst, coarse, init, estimation, criteria)
                init = pose_matrix(matrix_pose(np.asarray(init.transformation)))
        res = reg.registration_icp(src, dst, self.max_distance_m, init, estimation, criteria)
        rel = matrix_pose(np.asarray(res.transformation))
        corr = relative_pose(seed, rel)
        n_inl = len(res.correspondence_set)
        gate_m, gate_rad = self.max_correction_m, self.max_correction_rad
        if correction_gate_m is not None:
            gate_m = min(gate_m, correction_gate_m)
        if correction_gate_rad is not None:
            gate_rad = min(gate_rad, correction_gate_rad)
        out = dict(
            relative_xyyaw=rel,
            fitness=float(res.fitness),
            rmse_m=float(res.inlier_rmse),
            n_inliers=n_inl,
            correction_m=float(np.hypot(corr[0], corr[1])),
            correction_rad=float(abs(corr[2])),
            ambiguity=ambiguity,
            covariance_xy=cov_xy,
            yaw_spread_rad=yaw_spread,
        )
        if n_inl < self.min_inliers:
            return VerificationResult(False, f"inliers {n_inl} < {self.min_inliers}", **out)
        if res.fitness < self.min_fitness:
            return VerificationResult(
                False, f"fitness {res.fitness:.2f} < {self.min_fitness}", **out
            )
        if res.inlier_rmse > self.max_rmse_m:
            return VerificationResult(
                False, f"rmse {res.inlier_rmse:.3f} m > {self.max_rmse_m}", **out
            )
        if out["correction_rad"] > gate_rad:
            deg = np.rad2deg(out["correction_rad"])
            return VerificationResult(False, f"correction {deg:.1f} deg too large", **out)
        if ambiguity > self.max_ambiguity:  # False for NaN (no search)
            reason = f"ambiguous place: {ambiguity:.2f}"
            axes = ridge_axes(cov_xy) if cov_xy is not None else None
            if self.heading_only and self._on_ridge(rel, seed, axes, gate_m):
                reason = f"ridge, {axes[0]:.2f} m across ({reason})"
                return VerificationResult(False, reason, heading_only=True, ridge=True, **out)
        elif out["correction_m"] > gate_m:
            reason = f"correction {out['correction_m']:.2f} m > gate {gate_m:.2f} m"
        elif np.hypot(rel[0], rel[1]) > self.max_separation_m:
            reason = f"not the same place: {np.hypot(rel[0], rel[1]):.2f} m apart"
        else:
            ok = "icp ok" if np.isnan(ambiguity) else f"icp ok, ambiguity {ambiguity:.2f}"
            return VerificationResult(True, ok, **out)
        if self.heading_only:
            return VerificationResult(False, f"heading only ({reason})", heading_only=True, **out)
        return VerificationResult(False, reason, **out)

    def _on_ridge(
        self,
        rel: np.ndarray,
        seed: np.ndarray,
        axes: tuple[float, float, float] | None,
        gate_m: float,
    ) -> bool:
        """True when an ambiguous registration ``rel`` from ``seed`` (both in the match frame),
        whose near-best spread has the :func:`ridge_axes` ``axes``, fixes the position across
        its ridge (module docstring)."""
        if self.ridge_max_sigma_m <= 0 or axes is None:
            return False
        across_m, _, yaw = axes
        if across_m > self.ridge_max_sigma_m:
            return False
        normal = np.array([-np.sin(yaw), np.cos(yaw)])  # across the ridge, match frame
        moved = np.asarray(rel[:2]) - np.asarray(seed[:2])  # the correction, match frame
        return bool(
            abs(moved @ normal) <= gate_m and abs(rel[:2] @ normal) <= self.max_separation_m
        )


def _cloud(points_xy: np.ndarray, voxel_m: float):
    import open3d as o3d

    xyz = np.zeros((points_xy.shape[0], 3))
    xyz[:, :2] = points_xy
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    return pc.voxel_down_sample(voxel_m) if voxel_m > 0 else pc


__all__ = [
    "IcpLoopVerifier",
    "VerificationResult",
    "matrix_pose",
    "pose_matrix",
    "relative_pose",
    "submap",
    "transform_points",
]
