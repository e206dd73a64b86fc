"""Back-end configuration: experience creation, GTSAM pose graph, loop verification, map."""

from __future__ import annotations

from dataclasses import dataclass

from fusion_slam.config._base import ConfigError, require_positive

ROBUST_KERNELS = ("dcs", "geman_mcclure", "gnc_tls", "cauchy", "huber", "none")


@dataclass(frozen=True)
class GraphConfig:
    """Experience-graph (GTSAM) back-end settings, SI units."""

    node_distance_m: float = 0.3  # new experience after moving this far ...
    node_angle_deg: float = 15.0  # ... or turning this much (never faster than the code rate)
    prior_sigma_xy_m: float = 1e-3
    prior_sigma_yaw_rad: float = 1e-3
    # Loop closures enter with this kernel; "gnc_tls": DCS in iSAM2, GNC-TLS in finish().
    # Measured on M3500 + 100 false closures: none/huber/cauchy 15-39 m off, dcs/gm/gnc 1.18 m.
    # DCS Phi (whitened chi^2 scale): with Phi = 1 a *true* closure arriving after 1.5-3 m of
    # drift (15-30 sigma at loop_sigma_xy_m = 0.1) is switched off and never pulls the graph in
    # (measured on the synthetic double loop of tests/test_graph_pose_graph.py); Phi = 10 closes
    # those and still stays within 0.05 m of the clean M3500 solution with 100 false closures.
    robust_kernel: str = "dcs"
    robust_kernel_param: float = 10.0
    loop_sigma_xy_m: float = 0.1
    loop_sigma_yaw_rad: float = 0.05
    icp_max_distance_m: float = 0.5
    icp_min_fitness: float = 0.5
    icp_max_rmse_m: float = 0.15
    icp_min_inliers: int = 40
    icp_max_iterations: int = 50
    icp_coarse_factor: float = 4.0  # coarse ICP pass at this x icp_max_distance_m (1 = off)
    icp_voxel_m: float = 0.1  # voxel-downsample submaps before ICP (0 = off); on seq2 0.1
    # cut the per-node p99 (ICP included) from 266 to 49 ms at equal or better accuracy
    submap_radius_nodes: int = 5  # local submap = node +- this many neighbours
    max_correction_m: float = 3.0  # reject a closure whose ICP pose jumps further than this
    max_correction_deg: float = 30.0  # ... or turns further than this from the seed
    loop_gate_sigmas: float = 2.0  # ... or further than this x the relative position sigma
    loop_min_gate_m: float = 0.5  # (never below this gate)
    # a closure joins the same place: registered nodes <= this apart (the evaluation counts an
    # accepted closure false beyond 1 m of ground truth; registration errors reach 0.2 m)
    loop_max_separation_m: float = 0.7
    # correlative search (graph/correlative.py) before ICP: +- window (0 = off), +- yaw, grid;
    # a closure is rejected when a place >= loop_max_separation_m away scores more than
    # loop_max_ambiguity x the best (aliased aisles one rack pitch apart)
    loop_search_window_m: float = 4.5
    loop_search_yaw_deg: float = 15.0
    loop_search_yaw_step_deg: float = 2.0  # (3 deg: seq2 RTF 10.6 -> 12.1, but coarser ambiguity)
    loop_search_resolution_m: float = 0.2
    loop_max_ambiguity: float = 0.9
    loop_ambiguity_separation_m: float = 1.0  # "another place": this far from the best pose
    # after a closure (heading factor), the next this-many nodes get no other (verification
    # skipped): on a repeated route consecutive closures add little and every factor adds
    # iSAM2 fill-in (memory and time on long flights); 1 = every node may close
    loop_spacing_nodes: int = 3
    # heading constraints: a good registration whose *place* is rejected (ambiguous, outside the
    # gate) still measures the relative heading -- aliased aisles are parallel. It enters as a
    # yaw-only factor with this sigma (0 = off). seq2 fusion MAE_L 1.25 -> 0.12 m (58 factors,
    # yaw error vs ground truth median 1.0 deg, p90 3.4 deg: the robust kernel takes the tail)
    heading_sigma_rad: float = 0.03
    # keyframe re-use on revisits (graph/place_reuse.py, a reduced pose graph): while localised
    # (a closure or re-use within the last reuse_track_nodes new nodes), a keyframe within
    # reuse_radius_m / reuse_angle_deg of a node >= reuse_min_age_s old is ICP-registered to it
    # (correction within 3 sigma of the tracked pose, at least reuse_max_correction_m / _deg)
    # and makes no new node: graph, map points and codes grow with the area flown instead of
    # the flight time (0 = off: every keyframe is a place). seq1 flown 28 times (30 min): 318
    # places for 4090 keyframes, peak 485 MB against 473 MB for 2 laps; with every keyframe
    # 754 MB (pipeline_speed.py, 1ff6376). Fusion MAE_L on seq1 / seq2 / seq3 0.030 / 0.119 /
    # 0.112 m (with plain concatenation, fusion_dvs_weight 1: 0.024 / 0.108 / 0.134 m; with
    # every keyframe too: 0.024 / 0.125 / 0.119 m)
    reuse_radius_m: float = 0.5
    # re-use starts only after this many consecutive keyframes registered to old places; each
    # of them becomes a new place with the registration as a loop closure (what the graph of
    # every keyframe would hold). Re-using from the first registration ties the new trajectory
    # to the old one at one keyframe only: fusion MAE_L (re-use 0.5 m, seeds 0 / 1) seq2 0.144 /
    # 0.150 m and seq3 0.164 / 0.153 m with 0, 0.108 / 0.128 and 0.134 / 0.141 m with 10
    # (0.125 / 0.104 and 0.119 / 0.142 m without re-use)
    reuse_confirmations: int = 10
    reuse_angle_deg: float = 20.0
    reuse_min_age_s: float = 120.0
    reuse_track_nodes: int = 10
    reuse_max_correction_m: float = 0.3
    reuse_max_correction_deg: float = 5.0
    reuse_icp_max_distance_m: float = 0.3  # localised: a tighter correspondence distance
    isam2_relinearize_threshold: float = 0.01
    isam2_relinearize_skip: int = 1
    isam2_extra_updates: int = 1  # extra iSAM2 update() calls after an accepted closure
    lm_max_iterations: int = 100  # finish(): batch Levenberg-Marquardt
    map_voxel_m: float = 0.05
    # re-project a node's points only when it moved more than this (a tenth of the voxel):
    # relaxation keeps nudging thousands of nodes by fractions of a millimetre
    map_pose_tolerance_m: float = 0.005
    map_pose_tolerance_rad: float = 5e-4
    map_outlier_neighbours: int = 20  # statistical outlier removal (0 = off): seq1 obstacle
    # MAE_M 0.39 -> 0.18 m (clutter, people and multipath ghosts are sparse)
    map_outlier_std_ratio: float = 1.0

    def __post_init__(self) -> None:
        if self.robust_kernel not in ROBUST_KERNELS:
            raise ConfigError(
                f"graph.robust_kernel must be one of {ROBUST_KERNELS}, got '{self.robust_kernel}'"
            )
        require_positive(
            "graph",
            node_distance_m=self.node_distance_m,
            node_angle_deg=self.node_angle_deg,
            prior_sigma_xy_m=self.prior_sigma_xy_m,
            prior_sigma_yaw_rad=self.prior_sigma_yaw_rad,
            robust_kernel_param=self.robust_kernel_param,
            loop_sigma_xy_m=self.loop_sigma_xy_m,
            loop_sigma_yaw_rad=self.loop_sigma_yaw_rad,
            icp_max_distance_m=self.icp_max_distance_m,
            icp_max_iterations=self.icp_max_iterations,
            icp_coarse_factor=self.icp_coarse_factor,
            max_correction_m=self.max_correction_m,
            max_correction_deg=self.max_correction_deg,
            isam2_relinearize_threshold=self.isam2_relinearize_threshold,
            isam2_relinearize_skip=self.isam2_relinearize_skip,
            lm_max_iterations=self.lm_max_iterations,
            map_voxel_m=self.map_voxel_m,
            map_outlier_std_ratio=self.map_outlier_std_ratio,
            loop_search_resolution_m=self.loop_search_resolution_m,
            loop_search_yaw_step_deg=self.loop_search_yaw_step_deg,
            loop_ambiguity_separation_m=self.loop_ambiguity_separation_m,
            reuse_angle_deg=self.reuse_angle_deg,
            reuse_max_correction_m=self.reuse_max_correction_m,
            reuse_max_correction_deg=self.reuse_max_correction_deg,
            reuse_icp_max_distance_m=self.reuse_icp_max_distance_m,
        )
        for name in (
            "loop_search_window_m",
            "loop_search_yaw_deg",
            "heading_sigma_rad",
            "reuse_radius_m",
            "reuse_min_age_s",
            "reuse_track_nodes",
            "reuse_confirmations",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(f"graph.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 < self.loop_max_ambiguity <= 1.0:
            raise ConfigError(
                f"graph.loop_max_ambiguity must be in (0, 1], got {self.loop_max_ambiguity}"
            )
        if self.loop_spacing_nodes < 1:
            raise ConfigError(
                f"graph.loop_spacing_nodes must be >= 1, got {self.loop_spacing_nodes}"
            )
        for name in ("icp_min_inliers", "submap_radius_nodes", "map_outlier_neighbours"):
            if getattr(self, name) < 0:
                raise ConfigError(f"graph.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.icp_min_fitness <= 1.0:
            raise ConfigError(
                f"graph.icp_min_fitness must be in [0, 1], got {self.icp_min_fitness}"
            )
