"""Radar ego-velocity: Algorithm 1 (median) and the RANSAC least-squares fit."""

from __future__ import annotations

import numpy as np
import pytest
from naive_radar_velocity import ransac_inliers_numpy

from fusion_slam import FusionSlamError
from fusion_slam.config import ConfigError, OdometryConfig
from fusion_slam.graph.radar_velocity import (
    RadarVelocityEstimator,
    _condition,
    _ransac_inliers,
    _solve_small,
    check_extrinsic,
    median_heading_speed,
    ransac_ego_velocity,
)
from fusion_slam.types import RADAR_DETECTION_DTYPE, RADAR_TO_BODY_FORWARD, empty_detections


def static_scene(
    v_radar: np.ndarray,
    n: int = 60,
    noise: float = 0.02,
    n_outliers: int = 0,
    seed: int = 0,
    z_spread: float = 0.0,
) -> np.ndarray:
    """Detections of static points seen by a radar moving with ``v_radar`` (TI frame, m/s)."""
    rng = np.random.default_rng(seed)
    d = np.zeros(n, RADAR_DETECTION_DTYPE)
    d["x_m"] = rng.uniform(-5, 5, n)
    d["y_m"] = rng.uniform(0.5, 9, n)
    d["z_m"] = rng.uniform(-z_spread, z_spread, n)
    p = np.stack([d["x_m"], d["y_m"], d["z_m"]], axis=1).astype(float)
    u = p / np.linalg.norm(p, axis=1, keepdims=True)
    d["doppler_m_s"] = -(u @ np.asarray(v_radar, float)) + rng.normal(0, noise, n)
    if n_outliers:
        d["doppler_m_s"][:n_outliers] = rng.uniform(-4, 4, n_outliers)
    return d


def estimator(**kw) -> RadarVelocityEstimator:
    extrinsic = kw.pop("radar_to_body", RADAR_TO_BODY_FORWARD)
    return RadarVelocityEstimator.from_config(OdometryConfig(**kw), extrinsic)


@pytest.mark.parametrize("dims", [2, 3])
def test_ransac_kernel_matches_numpy_twin(dims):
    """The numba MSAC kernel and its numpy twin return the same inlier mask on 1,000 frames of
    5-80 detections with 0-60 % outliers, in 2D and 3D, including degenerate minimal sets."""
    rng = np.random.default_rng(dims)
    differing = 0
    for trial in range(1000):
        n = int(rng.integers(5, 81))
        pts = rng.normal(size=(n, 3)) * [4.0, 4.0, 1.0] + [0.0, 5.0, 0.0]
        if trial % 50 == 0:
            pts[:, 2] = 0.0  # no elevation spread: 3D minimal sets are degenerate
        units = (pts / np.linalg.norm(pts, axis=1, keepdims=True))[:, :dims]
        v = rng.normal(size=dims)
        dop = -(units @ v) + rng.normal(0, 0.03, n)
        n_out = int(rng.integers(0, int(0.6 * n) + 1))
        dop[:n_out] = rng.uniform(-4, 4, n_out)
        idx = np.argsort(rng.random((60, n)), axis=1)[:, :dims]
        got = _ransac_inliers(units, dop, idx, 0.15)
        want = ransac_inliers_numpy(units, dop, idx, 0.15)
        assert got.dtype == np.bool_ and got.shape == (n,)
        differing += int(not np.array_equal(got, want))
    # a detection exactly at the threshold may flip between lstsq and the normal equations
    assert differing <= 2


def test_ransac_with_fewer_detections_than_unknowns_finds_no_inliers():
    rng = np.random.default_rng(0)
    for dims in (2, 3):
        units = rng.normal(size=(dims - 1, dims))
        inl = ransac_ego_velocity(units, np.zeros(dims - 1), 60, 0.15, rng)
        assert inl.shape == (dims - 1,) and not inl.any()


def test_small_linear_algebra_kernels_match_numpy():
    """``_condition`` is ``np.linalg.cond`` of a symmetric PSD matrix (inf when singular);
    ``_solve_small`` is ``np.linalg.solve`` and its return value ``np.linalg.det``."""
    rng = np.random.default_rng(7)
    for dims in (2, 3):
        for _ in range(200):
            a = rng.normal(size=(dims + 3, dims)) * rng.uniform(0.01, 10, dims)
            sym = a.T @ a
            assert _condition(sym) == pytest.approx(np.linalg.cond(sym), rel=1e-8)
            m, b = rng.normal(size=(dims, dims)), rng.normal(size=dims)
            x = np.empty(dims)
            det = _solve_small(m.copy(), b.copy(), x)
            assert det == pytest.approx(np.linalg.det(m), rel=1e-9)
            np.testing.assert_allclose(x, np.linalg.solve(m, b), rtol=1e-8, atol=1e-10)
        assert _condition(np.zeros((dims, dims))) == np.inf
        assert _solve_small(np.zeros((dims, dims)), np.ones(dims), np.empty(dims)) == 0.0


def test_median_sign_forward_flight_gives_positive_speed():
    # Flying forward at 2 m/s: a static point dead ahead approaches, Doppler -2 m/s.
    x = np.array([0.0, 1.0, -1.0, 5.0])
    y = np.array([3.0, 3.0, 3.0, 1.0])  # the last one is at 79 deg: outside +-60 deg
    theta = np.arctan2(x, y)
    dop = -2.0 * np.cos(theta)
    dop[-1] = 10.0
    speed, used = median_heading_speed(x, y, dop, OdometryConfig().valid_angle_deg)
    assert speed == pytest.approx(2.0)
    assert used.tolist() == [True, True, True, False]


def test_median_ignores_points_behind():
    angle = OdometryConfig().valid_angle_deg
    speed, used = median_heading_speed(np.array([0.1]), np.array([-3.0]), np.array([1.0]), angle)
    assert np.isnan(speed) and not used.any()


@pytest.mark.parametrize("name", ["median", "ransac"])
def test_forward_flight_both_estimators(name):
    m = estimator(velocity_estimator=name)(static_scene([0.0, 1.5, 0.0], n_outliers=6))
    assert m is not None
    assert m.estimator == name
    assert m.velocity_body_m_s[0] == pytest.approx(1.5, abs=0.05)
    assert m.velocity_radar_m_s[1] == pytest.approx(1.5, abs=0.05)
    assert m.cov_body.shape == (2, 2)
    assert np.all(np.linalg.eigvalsh(m.cov_body) > 0)


def test_ransac_recovers_lateral_velocity_and_rejects_outliers():
    d = static_scene([0.4, 1.2, 0.0], n=80, noise=0.03, n_outliers=16, seed=3)
    m = estimator()(d)
    # Radar x right +0.4 -> body y (left) -0.4.
    np.testing.assert_allclose(m.velocity_body_m_s, [1.2, -0.4], atol=0.03)
    assert 0.75 <= m.inlier_ratio <= 0.85
    assert not m.inliers[:16].all()
    assert m.residual_rms_m_s == pytest.approx(0.03, abs=0.015)
    assert m.n_used == int(m.inliers.sum())


def test_ransac_covariance_is_calibrated():
    """Over many frames the fitted error matches its covariance (NEES ~ 2)."""
    v = np.array([0.3, 1.0, 0.0])
    nees = []
    est = estimator(radar_velocity_sigma_m_s=1e-6, doppler_sigma_floor_m_s=1e-6)
    for seed in range(200):
        m = est(static_scene(v, n=40, noise=0.05, seed=seed))
        e = m.velocity_radar_m_s[:2] - v[:2]
        nees.append(e @ np.linalg.solve(m.cov_radar[:2, :2], e))
    assert 1.6 < np.mean(nees) < 2.5


def test_3d_fit_handles_vertical_velocity():
    d = static_scene([0.0, 1.0, 0.5], n=80, noise=0.01, z_spread=3.0, seed=5)
    m = estimator(velocity_fit_3d=True)(d)
    np.testing.assert_allclose(m.velocity_radar_m_s, [0.0, 1.0, 0.5], atol=0.03)


def floor_ring(v_radar: np.ndarray, seed: int, n: int = 25) -> np.ndarray:
    """Detections on the floor ahead (elevation ~ -14 deg at every range) in a 40 deg wide
    sector: the lines of sight barely tell a climb from a forward speed."""
    rng = np.random.default_rng(seed)
    d = np.zeros(n, RADAR_DETECTION_DTYPE)
    azimuth, rng_m = np.deg2rad(rng.uniform(-20, 20, n)), rng.uniform(2, 8, n)
    d["x_m"], d["y_m"] = rng_m * np.sin(azimuth), rng_m * np.cos(azimuth)
    d["z_m"] = -0.25 * rng_m + rng.normal(0, 0.05, n)
    p = np.stack([d["x_m"], d["y_m"], d["z_m"]], axis=1).astype(float)
    u = p / np.linalg.norm(p, axis=1, keepdims=True)
    d["doppler_m_s"] = -(u @ v_radar) + rng.normal(0, 0.05, n)
    return d


def test_3d_fit_vertical_prior_holds_weak_elevation_frames():
    """Floor returns at one elevation: vz and the forward speed are confounded, and an
    unregularised 3D fit's horizontal velocity swings with the noise; the vertical-speed prior
    halves its error."""
    v = np.array([0.3, 1.0, 0.0])
    tight = estimator(velocity_fit_3d=True, vertical_speed_sigma_m_s=0.5)
    loose = estimator(velocity_fit_3d=True, vertical_speed_sigma_m_s=1e6)
    err_prior, err_loose = [], []
    for seed in range(40):
        d = floor_ring(v, seed)
        a, b = tight(d), loose(d)
        err_prior.append(np.linalg.norm(a.velocity_radar_m_s[:2] - v[:2]))
        err_loose.append(np.linalg.norm(b.velocity_radar_m_s[:2] - v[:2]))
        assert a.cov_radar[2, 2] <= 0.5**2 + 0.05**2  # never wider than the prior (+ floor)
    assert np.median(err_prior) < 0.6 * np.median(err_loose)


def test_vertical_speed_sigma_must_be_positive():
    with pytest.raises(ConfigError, match="vertical_speed_sigma_m_s"):
        OdometryConfig(vertical_speed_sigma_m_s=0.0)


def test_3d_fit_falls_back_to_2d_without_elevation():
    d = static_scene([0.2, 1.0, 0.0], n=40, noise=0.01)  # every z = 0
    m = estimator(velocity_fit_3d=True)(d)
    assert m is not None
    np.testing.assert_allclose(m.velocity_radar_m_s, [0.2, 1.0, 0.0], atol=0.03)
    assert m.cov_radar[2, 2] == 0.0


def test_lever_arm_removed_with_yaw_rate():
    # Radar 0.5 m ahead of the body origin, body spinning at 1 rad/s CCW, not translating:
    # the radar moves left at 0.5 m/s (radar x = -0.5) and the body velocity must come out 0.
    t = RADAR_TO_BODY_FORWARD.copy()
    t[0, 3] = 0.5
    d = static_scene([-0.5, 0.0, 0.0], noise=0.005)
    m = estimator(radar_to_body=t)(d, yaw_rate_rad_s=1.0)
    np.testing.assert_allclose(m.velocity_body_m_s, [0.0, 0.0], atol=0.02)
    m0 = estimator(radar_to_body=t)(d, yaw_rate_rad_s=0.0)
    assert m0.velocity_body_m_s[1] == pytest.approx(0.5, abs=0.02)


@pytest.mark.parametrize("name", ["median", "ransac"])
def test_empty_sparse_and_nan_frames_give_none(name):
    est = estimator(velocity_estimator=name)
    assert est(empty_detections()) is None
    assert est(static_scene([0, 1, 0], n=3)) is None
    d = static_scene([0, 1, 0], n=10)
    d["doppler_m_s"][:8] = np.nan
    assert est(d) is None


def test_all_moving_frame_gives_none():
    rng = np.random.default_rng(0)
    d = static_scene([0, 1, 0], n=40)
    d["doppler_m_s"] = rng.uniform(-5, 5, 40)
    assert estimator()(d) is None


def test_degenerate_geometry_gives_none():
    d = static_scene([0.3, 1.0, 0.0], n=20)
    d["x_m"] = 0.0  # every line of sight along the boresight: lateral speed unobservable
    assert estimator()(d) is None


def test_input_not_mutated_and_deterministic():
    d = static_scene([0.2, 1.0, 0.0], n_outliers=10)
    before = d.copy()
    a, b = estimator()(d), estimator()(d)
    np.testing.assert_array_equal(d, before)
    np.testing.assert_array_equal(a.velocity_radar_m_s, b.velocity_radar_m_s)


def test_bad_inputs_are_clear_errors():
    with pytest.raises(FusionSlamError, match="4x4"):
        check_extrinsic(np.eye(3))
    with pytest.raises(FusionSlamError, match="rotation"):
        check_extrinsic(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(FusionSlamError, match="doppler_m_s"):
        estimator()(np.zeros(3, dtype=[("x_m", "f4"), ("y_m", "f4"), ("z_m", "f4")]))
    with pytest.raises(ConfigError, match="velocity_estimator"):
        OdometryConfig(velocity_estimator="mean")
