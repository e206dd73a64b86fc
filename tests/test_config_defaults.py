"""Defaults live only in the config: the paper's Table I values, and components without
defaults of their own."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from fusion_slam.config import (
    FrontendConfig,
    GraphConfig,
    OdometryConfig,
    RatSlamConfig,
    SlamConfig,
)
from fusion_slam.frontends.proposals import ReencodingProposer
from fusion_slam.frontends.rgb import IntensityProfileMatcher
from fusion_slam.frontends.rgb_frontend import GrayFrameSampler
from fusion_slam.graph.correlative import correlative_search
from fusion_slam.graph.loop_verify import IcpLoopVerifier
from fusion_slam.graph.obstacle_map import ObstacleMap
from fusion_slam.graph.place_reuse import PlaceReuse
from fusion_slam.graph.pose_graph import GtsamBackend
from fusion_slam.graph.radar_velocity import RadarVelocityEstimator
from fusion_slam.graph.ratslam.backend import RatSlamBackend
from fusion_slam.graph.ratslam.experience_map import ExperienceMap
from fusion_slam.graph.ratslam.local_view import CosineMatcher, ShiftedProfileMatcher
from fusion_slam.graph.ratslam.pose_cells import PoseCellNetwork, ViewCellInjector, gaussian_kernel


def test_frontend_defaults_are_the_papers_table_i() -> None:
    """Table I (SNN-STDP parameters) of the paper, ensemble by ensemble."""
    f = SlamConfig().frontend
    assert (f.dvs_rows, f.dvs_cols) == (65, 86)  # N_{+,-}
    assert (f.radar_width, f.radar_height) == (15, 30)  # N_r
    for ensemble in (f.dvs, f.radar):
        assert ensemble.n_coding == 64  # M
        assert ensemble.eta_c == 1.0
        assert (ensemble.a_p, ensemble.a_n) == (1.0, 0.8)
        assert (ensemble.tau_p_s, ensemble.tau_n_s) == (0.0208, 0.008)
    assert (f.dvs.threshold, f.radar.threshold) == (0.3, 0.03)  # mu_{+,-}, mu_r
    assert (f.dvs.tau_m_s, f.radar.tau_m_s) == (0.017, 0.17)  # tau_m^{+,-}, tau_m^r
    assert f.radar.eta_d == 3e-4  # eta_d
    # (ours, documented in frontends/snn.py) the DVS ensembles learn 10x slower than Table I
    assert math.isclose(f.dvs.eta_d, 0.1 * 3e-4)
    # (ours) re-encoding of stored places: on by default (benchmarks/code_drift.py), off in the
    # paper preset
    assert f.reencode_drift == 0.0
    assert FrontendConfig(preset="paper", reencode_drift=0.05).reencode_drift == 0.0


# every setting of these components is a required argument: the values are the config's
NO_DEFAULTS = [
    (IcpLoopVerifier.__init__, {"self"}),
    (correlative_search, {"src_xy", "dst_xy", "seed_xyyaw"}),
    (RadarVelocityEstimator.__init__, {"self"}),
    (PlaceReuse.__init__, {"self"}),
    (GtsamBackend.__init__, {"self", "verifier"}),  # verifier: an injected strategy
    (RatSlamBackend.__init__, {"self", "theta", "view_kind", "matcher"}),
    (ExperienceMap.__init__, {"self"}),
    (CosineMatcher.__init__, {"self"}),
    (ShiftedProfileMatcher.__init__, {"self"}),
    (PoseCellNetwork.__init__, {"self"}),
    (ViewCellInjector.__init__, {"self"}),
    (ObstacleMap.__init__, {"self"}),
    (IntensityProfileMatcher.__init__, {"self", "profile_fn"}),  # profile_fn: a strategy
    (GrayFrameSampler.__init__, {"self"}),
    (ReencodingProposer.__init__, {"self", "encoder"}),  # encoder: the front-end
]


@pytest.mark.parametrize(("function", "not_settings"), NO_DEFAULTS)
def test_components_hold_no_defaults_of_their_own(function, not_settings) -> None:
    params = inspect.signature(function).parameters
    with_default = [
        name
        for name, p in params.items()
        if name not in not_settings and p.default is not inspect.Parameter.empty
    ]
    assert with_default == [], f"{function.__qualname__} has defaults for {with_default}"
    settings = [n for n in params if n not in not_settings]
    assert settings, function.__qualname__


def test_verifier_from_config_takes_every_loop_setting() -> None:
    """The values that used to disagree (voxel, search window, ambiguity, heading factors) are
    the config's."""
    graph = GraphConfig()
    loop = graph.loop
    v = IcpLoopVerifier.from_config(graph)
    assert v.voxel_m == loop.icp_voxel_m == 0.1
    assert v.search_window_m == loop.search_window_m == 4.5
    assert v.max_ambiguity == loop.max_ambiguity == 0.9
    assert v.heading_only is True and graph.heading.sigma_rad > 0
    assert v.search_yaw_rad == pytest.approx(math.radians(loop.search_yaw_deg))
    assert v.max_correction_rad == pytest.approx(math.radians(loop.max_correction_deg))
    assert (v.max_distance_m, v.min_fitness, v.max_rmse_m) == (
        loop.icp_max_distance_m,
        loop.icp_min_fitness,
        loop.icp_max_rmse_m,
    )


def test_place_reuse_turn_cap_is_a_config_field() -> None:
    graph = GraphConfig()
    reuse = PlaceReuse(graph)
    assert reuse.verifier.max_correction_rad == pytest.approx(
        math.radians(graph.reuse.max_correction_cap_deg)
    )
    assert reuse.verifier.max_correction_m == graph.loop.min_gate_m


def test_radar_velocity_estimator_from_config_takes_every_setting() -> None:
    config = OdometryConfig()
    est = RadarVelocityEstimator.from_config(config, np.eye(4))
    assert (est.estimator, est.valid_angle_deg, est.ransac_iterations, est.fit_3d) == (
        config.velocity_estimator,
        config.valid_angle_deg,
        config.ransac_iterations,
        config.velocity_fit_3d,
    )
    assert est.velocity_sigma_floor_m_s == config.radar_velocity_sigma_m_s
    assert est.seed == config.ransac_seed


def test_ratslam_components_from_config_take_every_setting() -> None:
    """The pose cells (OpenRatSLAM's 21 x 1 m grid used to be the default), the view matchers,
    the injector (energy 0.15 used to be the default) and the experience map."""
    c = RatSlamConfig()
    net = PoseCellNetwork.from_config(c)
    assert (net.dim_xy, net.dim_th, net.cell_size_m, net.global_inhib, net.cells_to_avg) == (
        c.pc_dim_xy,
        c.pc_dim_th,
        c.pc_cell_x_size_m,
        c.pc_global_inhib,
        c.pc_cells_to_avg,
    )
    np.testing.assert_array_equal(net._w_excite, gaussian_kernel(c.pc_w_e_dim, c.pc_w_e_var))
    np.testing.assert_array_equal(net._w_inhib, gaussian_kernel(c.pc_w_i_dim, c.pc_w_i_var))
    assert PoseCellNetwork.from_config(c, dim_xy=30).dim_xy == 30  # an override wins
    inj = ViewCellInjector.from_config(c)
    assert (inj.inject_energy, inj.active_decay, inj.restore, inj.recent_guard) == (
        c.pc_vt_inject_energy,
        c.vt_active_decay,
        c.pc_vt_restore,
        c.pc_vt_recent_guard,
    )
    em = ExperienceMap.from_config(c)
    assert (em.correction, em.loops) == (c.exp_correction, c.exp_loops)
    assert CosineMatcher.from_config(c).threshold == c.vt_match_threshold
    p = ShiftedProfileMatcher.from_config(c)
    assert (p.threshold, p.shift, p.step, p.rows) == (
        c.vt_profile_threshold,
        c.vt_shift_match,
        c.vt_step_match,
        c.template_y_size,
    )


def test_ratslam_backend_builds_its_parts_from_its_config() -> None:
    c = RatSlamConfig(pc_dim_xy=41, exp_loops=7, pc_vt_inject_energy=0.1, vt_match_threshold=0.7)
    backend = RatSlamBackend(c)
    assert backend.pose_cells.dim_xy == 41
    assert backend.experiences.loops == 7
    assert backend.injector.inject_energy == 0.1
    assert backend.view_cells.matcher.threshold == 0.7
    assert RatSlamBackend(c, theta=0.4).view_cells.matcher.threshold == 0.4
    profile = RatSlamBackend(c, view_kind="profile").view_cells.matcher
    assert (profile.threshold, profile.rows) == (c.vt_profile_threshold, c.template_y_size)


def test_obstacle_map_from_config_takes_every_map_setting() -> None:
    """The values that used to disagree (outliers off, looser std ratio, tighter tolerances)."""
    config = GraphConfig().map
    m = ObstacleMap.from_config(config)
    assert (
        m.voxel_m,
        m.outlier_neighbours,
        m.outlier_std_ratio,
        m.pose_tolerance_m,
        m.pose_tolerance_rad,
    ) == (
        config.voxel_m,
        config.outlier_neighbours,
        config.outlier_std_ratio,
        config.pose_tolerance_m,
        config.pose_tolerance_rad,
    )
    assert ObstacleMap.from_config(config, voxel_m=0.2).voxel_m == 0.2
