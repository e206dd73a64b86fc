"""Back-end configuration in small sections: keyframes, loop verification, heading factors,
keyframe re-use, iSAM2 and the obstacle map. SI units; angles in degrees where the name says
``_deg``. How the values were chosen (measurements, commits) is in docs/tuning.md.

YAML: ``graph:`` holds one mapping per section (``graph.loop.icp_voxel_m``). The flat keys of
the earlier single-section layout (``graph.icp_voxel_m``) are still read, each mapped to its new
place with one logged warning (:data:`LEGACY_KEYS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from fusion_slam import resources
from fusion_slam.config._base import (
    ConfigError,
    require_in_range,
    require_non_negative,
    require_positive,
)

ROBUST_KERNELS = ("dcs", "geman_mcclure", "gnc_tls", "cauchy", "huber", "none")


SEARCH_EXTENT_M = 25.0  # largest half-extent of a radar submap the search rasterises (m)


@dataclass(frozen=True)
class KeyframeConfig:
    """When the odometry since the last keyframe makes a new one (never faster than the code
    rate)."""

    distance_m: float = 0.3  # travelled distance (m) that makes a keyframe ...
    angle_deg: float = 15.0  # ... or turned angle (deg)

    def __post_init__(self) -> None:
        require_positive("graph.keyframe", distance_m=self.distance_m, angle_deg=self.angle_deg)


@dataclass(frozen=True)
class LoopConfig:
    """Loop-closure factors and the geometric verification of proposals
    (``fusion_slam.graph.loop_verify``, ``fusion_slam.graph.correlative``)."""

    sigma_xy_m: float = 0.1  # position sigma of a loop-closure factor (m)
    sigma_yaw_rad: float = 0.05  # heading sigma of a loop-closure factor (rad)
    # m-estimator of loop and heading factors; "gnc_tls": DCS in iSAM2, GNC-TLS in finish()
    robust_kernel: str = "dcs"
    robust_kernel_param: float = 10.0  # kernel scale (DCS Phi: whitened chi^2 units)
    icp_max_distance_m: float = 0.5  # ICP correspondence distance (m)
    icp_min_fitness: float = 0.5  # inliers / source points, in [0, 1]
    icp_max_rmse_m: float = 0.15  # inlier RMSE (m)
    icp_min_inliers: int = 40  # inlier correspondences (also points needed on either side)
    icp_max_iterations: int = 50
    icp_coarse_factor: float = 4.0  # coarse ICP pass at this x icp_max_distance_m (1 = off)
    icp_voxel_m: float = 0.1  # voxel-downsample submaps before ICP (m, 0 = off)
    submap_radius_nodes: int = 5  # a node's local submap: the node +- this many neighbours
    max_correction_m: float = 3.0  # largest move of the query from its seed (m) ...
    max_correction_deg: float = 30.0  # ... or turn from the seed (deg)
    gate_sigmas: float = 2.0  # correction gate: this x the relative position sigma ...
    min_gate_m: float = 0.5  # ... never below this (m)
    max_separation_m: float = 0.7  # registered nodes further apart are not the same place (m)
    # correlative search before ICP: +- window (m, 0 = off), +- yaw (deg), yaw step (deg), grid (m)
    search_window_m: float = 4.5
    search_yaw_deg: float = 15.0
    search_yaw_step_deg: float = 2.0
    search_resolution_m: float = 0.2
    max_ambiguity: float = 0.9  # reject when another place scores above this x the best, (0, 1]
    ambiguity_separation_m: float = 1.0  # "another place": this far from the best pose (m)
    # an ambiguous registration whose near-best poses spread along a ridge (corridor, trail of
    # floor clutter) with at most this sigma across it (m) also fixes the position across the
    # ridge in its heading factor (``fusion_slam.graph.loop_verify``; 0 = heading only)
    ridge_max_sigma_m: float = 0.35
    spacing_nodes: int = 3  # keyframes after a closure that are not verified (1 = every one)
    # proximity proposals (the back-end's own, besides the front-end's): every this many
    # keyframes (0 = off), the nearest place that can be the same place under the current
    # uncertainty (within max_separation_m + the correction gate), seen at most
    # proximity_max_yaw_deg apart (the radar views overlap) and proximity_min_gap_s earlier
    proximity_every_nodes: int = 3
    proximity_max_yaw_deg: float = 45.0
    proximity_min_gap_s: float = 10.0

    def __post_init__(self) -> None:
        if self.robust_kernel not in ROBUST_KERNELS:
            raise ConfigError(
                f"graph.loop.robust_kernel must be one of {ROBUST_KERNELS}, "
                f"got '{self.robust_kernel}'"
            )
        where = "graph.loop"
        require_positive(
            where,
            sigma_xy_m=self.sigma_xy_m,
            sigma_yaw_rad=self.sigma_yaw_rad,
            robust_kernel_param=self.robust_kernel_param,
            icp_max_distance_m=self.icp_max_distance_m,
            icp_max_iterations=self.icp_max_iterations,
            icp_coarse_factor=self.icp_coarse_factor,
            max_correction_m=self.max_correction_m,
            max_correction_deg=self.max_correction_deg,
            search_resolution_m=self.search_resolution_m,
            search_yaw_step_deg=self.search_yaw_step_deg,
            ambiguity_separation_m=self.ambiguity_separation_m,
            proximity_max_yaw_deg=self.proximity_max_yaw_deg,
        )
        require_non_negative(
            where,
            proximity_every_nodes=self.proximity_every_nodes,
            proximity_min_gap_s=self.proximity_min_gap_s,
            ridge_max_sigma_m=self.ridge_max_sigma_m,
            search_window_m=self.search_window_m,
            search_yaw_deg=self.search_yaw_deg,
            icp_min_inliers=self.icp_min_inliers,
            submap_radius_nodes=self.submap_radius_nodes,
        )
        require_in_range(where, "max_ambiguity", self.max_ambiguity, 0.0, 1.0, low_open=True)
        require_in_range(where, "icp_min_fitness", self.icp_min_fitness, 0.0, 1.0)
        if self.spacing_nodes < 1:
            raise ConfigError(f"{where}.spacing_nodes must be >= 1, got {self.spacing_nodes}")
        self._check_search_memory()

    def search_memory_bytes(self) -> int:
        """Bytes of one correlative search (``fusion_slam.graph.correlative``): the likelihood
        field and its FFT over a submap of at most ``SEARCH_EXTENT_M`` plus the window on either
        side (three float64 grids), and the kept score window of every yaw hypothesis."""
        cells_side = 2.0 * (SEARCH_EXTENT_M + self.search_window_m) / self.search_resolution_m
        window_side = 2.0 * self.search_window_m / self.search_resolution_m + 1.0
        n_yaws = 2 * math.floor(self.search_yaw_deg / self.search_yaw_step_deg) + 1
        return int(8 * (3 * cells_side**2 + n_yaws * window_side**2))

    def _check_search_memory(self) -> None:
        """Refuse a search grid that would not fit (the rule of ``fusion_slam.resources``)."""
        need = self.search_memory_bytes()
        shortfall = resources.memory_shortfall(need)
        if shortfall is not None:
            raise ConfigError(
                f"graph.loop.search_resolution_m = {self.search_resolution_m:g} m with "
                f"search_window_m = {self.search_window_m:g} m and search_yaw_step_deg = "
                f"{self.search_yaw_step_deg:g} needs about {need / resources.GIB:.1f} GiB per "
                f"correlative search, {shortfall}"
            )


@dataclass(frozen=True)
class HeadingConfig:
    """Yaw-only factors from registrations whose place is rejected (ambiguous, outside the gate)
    but whose relative heading is reliable (aliased aisles are parallel)."""

    sigma_rad: float = 0.03  # heading sigma of the factor (rad, 0 = no heading factors)
    # pairwise consistency (fusion_slam.graph.heading_consistency): a heading factor enters only
    # once this many informative, consistent others (or verified closures) support it; 0 = off
    consistency_support: int = 0
    consistency_quantile: float = 0.99  # chi-square (1 dof) probability of the pair test
    consistency_pool: int = 64  # newest candidates kept for pairing (a bound on work)

    def __post_init__(self) -> None:
        require_non_negative(
            "graph.heading",
            sigma_rad=self.sigma_rad,
            consistency_support=self.consistency_support,
        )
        require_positive("graph.heading", consistency_pool=self.consistency_pool)
        require_in_range(
            "graph.heading",
            "consistency_quantile",
            self.consistency_quantile,
            0.0,
            1.0,
            low_open=True,
            high_open=True,
        )


@dataclass(frozen=True)
class ReuseConfig:
    """Keyframe re-use on revisits (``fusion_slam.graph.place_reuse``, a reduced pose graph)."""

    radius_m: float = 0.5  # re-use a place within this distance of the estimate (m, 0 = off)
    angle_deg: float = 20.0  # ... and this heading difference (deg)
    min_age_s: float = 120.0  # ... that is at least this old (s)
    confirmations: int = 10  # consecutive registrations to old places before re-use starts
    track_nodes: int = 10  # localised while a closure or re-use is at most this many places old
    max_correction_m: float = 0.3  # registration may correct at least this much (m) ...
    max_correction_deg: float = 5.0  # ... and turn at least this much (deg; more: 3 sigma)
    max_correction_cap_deg: float = 10.0  # never turn a keyframe further than this (deg)
    icp_max_distance_m: float = 0.3  # ICP correspondence distance while localised (m)

    def __post_init__(self) -> None:
        where = "graph.reuse"
        require_positive(
            where,
            angle_deg=self.angle_deg,
            max_correction_m=self.max_correction_m,
            max_correction_deg=self.max_correction_deg,
            max_correction_cap_deg=self.max_correction_cap_deg,
            icp_max_distance_m=self.icp_max_distance_m,
        )
        require_non_negative(
            where,
            radius_m=self.radius_m,
            min_age_s=self.min_age_s,
            track_nodes=self.track_nodes,
            confirmations=self.confirmations,
        )


@dataclass(frozen=True)
class Isam2Config:
    """The first node's prior, incremental iSAM2 updates and the final batch pass."""

    prior_sigma_xy_m: float = 1e-3  # position sigma of the prior on node 0 (m)
    prior_sigma_yaw_rad: float = 1e-3  # heading sigma of that prior (rad)
    relinearize_threshold: float = 0.01  # iSAM2 relinearisation threshold (tangent-space units)
    relinearize_skip: int = 1  # relinearise every this many updates
    extra_updates: int = 1  # extra iSAM2 update() calls after an accepted closure
    lm_max_iterations: int = 100  # finish(): batch Levenberg-Marquardt iterations

    def __post_init__(self) -> None:
        require_positive(
            "graph.isam2",
            prior_sigma_xy_m=self.prior_sigma_xy_m,
            prior_sigma_yaw_rad=self.prior_sigma_yaw_rad,
            relinearize_threshold=self.relinearize_threshold,
            relinearize_skip=self.relinearize_skip,
            lm_max_iterations=self.lm_max_iterations,
        )


@dataclass(frozen=True)
class MapConfig:
    """The obstacle map (``fusion_slam.graph.obstacle_map``)."""

    voxel_m: float = 0.05  # voxel size of the exported cloud (m)
    pose_tolerance_m: float = 0.005  # re-project a node's points only when it moved this far (m)
    pose_tolerance_rad: float = 5e-4  # ... or turned this far (rad)
    outlier_neighbours: int = 20  # statistical outlier removal: neighbours (0 = off)
    outlier_std_ratio: float = 1.0  # ... and the distance threshold in standard deviations

    def __post_init__(self) -> None:
        require_positive(
            "graph.map", voxel_m=self.voxel_m, outlier_std_ratio=self.outlier_std_ratio
        )
        require_non_negative("graph.map", outlier_neighbours=self.outlier_neighbours)


def _legacy_keys() -> dict[str, tuple[str, str]]:
    """Flat key of the single-section GraphConfig -> (section, field)."""
    keys = {
        "node_distance_m": ("keyframe", "distance_m"),
        "node_angle_deg": ("keyframe", "angle_deg"),
        "prior_sigma_xy_m": ("isam2", "prior_sigma_xy_m"),
        "prior_sigma_yaw_rad": ("isam2", "prior_sigma_yaw_rad"),
        "isam2_relinearize_threshold": ("isam2", "relinearize_threshold"),
        "isam2_relinearize_skip": ("isam2", "relinearize_skip"),
        "isam2_extra_updates": ("isam2", "extra_updates"),
        "lm_max_iterations": ("isam2", "lm_max_iterations"),
        "heading_sigma_rad": ("heading", "sigma_rad"),
        "robust_kernel": ("loop", "robust_kernel"),
        "robust_kernel_param": ("loop", "robust_kernel_param"),
        "submap_radius_nodes": ("loop", "submap_radius_nodes"),
        "max_correction_m": ("loop", "max_correction_m"),
        "max_correction_deg": ("loop", "max_correction_deg"),
    }
    for name in (
        "icp_max_distance_m",
        "icp_min_fitness",
        "icp_max_rmse_m",
        "icp_min_inliers",
        "icp_max_iterations",
        "icp_coarse_factor",
        "icp_voxel_m",
    ):
        keys[name] = ("loop", name)
    for name in (
        "sigma_xy_m",
        "sigma_yaw_rad",
        "gate_sigmas",
        "min_gate_m",
        "max_separation_m",
        "search_window_m",
        "search_yaw_deg",
        "search_yaw_step_deg",
        "search_resolution_m",
        "max_ambiguity",
        "ambiguity_separation_m",
        "spacing_nodes",
    ):
        keys[f"loop_{name}"] = ("loop", name)
    for name in (
        "radius_m",
        "confirmations",
        "angle_deg",
        "min_age_s",
        "track_nodes",
        "max_correction_m",
        "max_correction_deg",
        "icp_max_distance_m",
    ):
        keys[f"reuse_{name}"] = ("reuse", name)
    for name in (
        "voxel_m",
        "pose_tolerance_m",
        "pose_tolerance_rad",
        "outlier_neighbours",
        "outlier_std_ratio",
    ):
        keys[f"map_{name}"] = ("map", name)
    return keys


@dataclass(frozen=True)
class GraphConfig:
    """Experience-graph (GTSAM) back-end settings, one section per subsystem."""

    keyframe: KeyframeConfig = field(default_factory=KeyframeConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    heading: HeadingConfig = field(default_factory=HeadingConfig)
    reuse: ReuseConfig = field(default_factory=ReuseConfig)
    isam2: Isam2Config = field(default_factory=Isam2Config)
    map: MapConfig = field(default_factory=MapConfig)

    # old flat key (the single-section layout) -> (section, field); read with a warning
    LEGACY_KEYS: ClassVar[dict[str, tuple[str, str]]] = _legacy_keys()


LEGACY_KEYS = GraphConfig.LEGACY_KEYS

__all__ = [
    "GraphConfig",
    "HeadingConfig",
    "Isam2Config",
    "KeyframeConfig",
    "LEGACY_KEYS",
    "LoopConfig",
    "MapConfig",
    "ROBUST_KERNELS",
    "ReuseConfig",
]
