"""Radar-gyro EKF: Jacobians, numba/numpy twins, keyframes, consistency (NEES), bad input."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from naive_ekf import propagate_numpy
from scipy.stats import chi2

from fusion_slam.config import ConfigError, OdometryConfig
from fusion_slam.graph.ekf import (
    OdometryError,
    RadarGyroEkf,
    angle_residual,
    compose,
    gyro_input_jacobian,
    motion_jacobian,
    motion_model,
    process_noise,
    propagate_batch,
    velocity_hx,
    velocity_jacobian,
)
from fusion_slam.types import RADAR_DETECTION_DTYPE, RADAR_TO_BODY_FORWARD, wrap_angle

# Noise of the synthetic world, declared once in physical units; the filter is told the same.
GYRO_HZ = 200.0
RADAR_HZ = 10.0
GYRO_NOISE = 1.7e-4  # rad/s/sqrt(Hz)
BIAS_WALK = 2e-5  # rad/s^2/sqrt(Hz)
ACCEL_NOISE = 0.3  # m/s^2/sqrt(Hz)
DOPPLER_NOISE = 0.05  # m/s
CONFIG = OdometryConfig(
    gyro_noise_rad_s_sqrt_hz=GYRO_NOISE,
    gyro_bias_walk_rad_s2_sqrt_hz=BIAS_WALK,
    accel_noise_m_s2_sqrt_hz=ACCEL_NOISE,
    radar_velocity_sigma_m_s=1e-4,  # no inflation: the fitted covariance is honest here
    doppler_sigma_floor_m_s=1e-4,
    initial_velocity_sigma_m_s=0.5,
    static_init_s=0.0,  # the flights start moving; static initialisation has its own test
    velocity_model="world",  # simulate() flies a world-constant velocity + white acceleration
)


def numerical_jacobian(fun, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    x = np.asarray(x, float)
    cols = []
    for k in range(x.size):
        d = np.zeros_like(x)
        d[k] = eps
        cols.append((np.asarray(fun(x + d)) - np.asarray(fun(x - d))).ravel() / (2 * eps))
    return np.stack(cols, axis=1)


def simulate(seed: int, duration_s: float, config: OdometryConfig = CONFIG):
    """Planar truth (``config.velocity_model``: world- or body-constant velocity + white
    acceleration), noisy biased gyro z, radar frames of static points with Doppler noise.
    Returns a dict of arrays."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / GYRO_HZ
    n = int(duration_s * GYRO_HZ) + 1
    t_us = (np.arange(n) * dt * 1e6).astype(np.int64) + 1_000_000
    phase = rng.uniform(0, 2 * np.pi)
    omega = 0.4 * np.sin(0.3 * np.arange(n) * dt + phase) + 0.1
    bias0 = rng.normal(0, config.initial_bias_sigma_rad_s)
    bias = bias0 + np.concatenate([[0], np.cumsum(rng.normal(0, BIAS_WALK * np.sqrt(dt), n - 1))])
    gyro = omega + bias + rng.normal(0, GYRO_NOISE / np.sqrt(dt), n)
    pose = np.zeros((n, 3))
    v_body0 = rng.normal(0, config.initial_velocity_sigma_m_s, 2)
    v_world = np.zeros((n, 2))
    v_world[0] = v_body0
    body = config.velocity_model == "body"
    for k in range(1, n):
        pose[k, :2] = pose[k - 1, :2] + v_world[k - 1] * dt
        pose[k, 2] = pose[k - 1, 2] + omega[k] * dt
        v_world[k] = v_world[k - 1] + rng.normal(0, ACCEL_NOISE / np.sqrt(dt), 2) * dt
        if body:  # the velocity turns with the heading (a coordinated turn)
            dth = omega[k] * dt
            c, s = np.cos(dth), np.sin(dth)
            v_world[k] = [
                c * v_world[k, 0] - s * v_world[k, 1],
                s * v_world[k, 0] + c * v_world[k, 1],
            ]
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    v_body = np.stack(
        [c * v_world[:, 0] + s * v_world[:, 1], -s * v_world[:, 0] + c * v_world[:, 1]], 1
    )
    step = int(GYRO_HZ / RADAR_HZ)
    radar_idx = np.arange(step, n, step)
    frames = []
    for k in radar_idx:
        m = 40
        d = np.zeros(m, RADAR_DETECTION_DTYPE)
        d["x_m"] = rng.uniform(-5, 5, m)
        d["y_m"] = rng.uniform(0.5, 9, m)
        p = np.stack([d["x_m"], d["y_m"]], 1).astype(float)
        u = p / np.linalg.norm(p, axis=1, keepdims=True)
        v_radar = np.array([-v_body[k, 1], v_body[k, 0]])  # TI: x right, y forward
        d["doppler_m_s"] = -(u @ v_radar) + rng.normal(0, DOPPLER_NOISE, m)
        frames.append((int(t_us[k]), d))
    pose[:, 2] = wrap_angle(pose[:, 2])
    return {
        "t_us": t_us, "gyro": gyro, "pose": pose, "v_body": v_body, "bias": bias,
        "radar_idx": radar_idx, "frames": frames,
    }  # fmt: skip


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose b in a's frame."""
    c, s = np.cos(a[2]), np.sin(a[2])
    d = b[:2] - a[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], wrap_angle(b[2] - a[2])])


def run_filter(sim, config=CONFIG, keyframe_every: int = 10):
    """Feed the simulation like the SLAM step function; NEES at every keyframe."""
    ekf = RadarGyroEkf(config, RADAR_TO_BODY_FORWARD)
    t = sim["t_us"]
    g0 = 0
    last_kf = 0  # truth index of the last keyframe (the filter starts at sample 0)
    nees_delta, nees_vel = [], []
    for j, (t_r, det) in enumerate(sim["frames"]):
        g1 = int(np.searchsorted(t, t_r, side="left"))
        ekf.predict_gyro(t[g0:g1], sim["gyro"][g0:g1])
        g0 = g1
        ekf.update_radar(t_r, det)
        k = sim["radar_idx"][j]
        e = np.r_[ekf.velocity_body_m_s - sim["v_body"][k], ekf.gyro_bias_rad_s - sim["bias"][k]]
        nees_vel.append(e @ np.linalg.solve(ekf.P[3:6, 3:6], e))
        if (j + 1) % keyframe_every == 0:
            delta, cov = ekf.take_keyframe()
            truth = relative(sim["pose"][last_kf], sim["pose"][k])
            err = delta - truth
            err[2] = wrap_angle(err[2])
            c, s = np.cos(delta[2]), np.sin(delta[2])
            err_local = np.array([c * err[0] + s * err[1], -s * err[0] + c * err[1], err[2]])
            nees_delta.append(err_local @ np.linalg.solve(cov, err_local))
            last_kf = k
    return ekf, np.array(nees_delta), np.array(nees_vel)


# -- Jacobians and twins ------------------------------------------------------------------------
STATE = np.array([0.3, -0.2, 0.7, 1.3, -0.4, 0.02, 0.015])


@pytest.mark.parametrize("coupling", [1.0, 0.0])
@pytest.mark.parametrize(("omega", "dt"), [(0.5, 0.005), (-2.0, 0.05), (0.0, 0.001)])
def test_motion_jacobian_matches_numerical_derivative(omega, dt, coupling):
    num = numerical_jacobian(lambda x: motion_model(x, omega, dt, coupling), STATE)
    np.testing.assert_allclose(motion_jacobian(STATE, omega, dt, coupling), num, atol=1e-8)
    num_u = numerical_jacobian(lambda w: motion_model(STATE, w[0], dt, coupling), np.array([omega]))
    np.testing.assert_allclose(
        gyro_input_jacobian(STATE, omega, dt, coupling), num_u[:, 0], atol=1e-8
    )


def test_velocity_jacobian_matches_numerical_derivative():
    num = numerical_jacobian(lambda x: velocity_hx(x), STATE)
    np.testing.assert_allclose(velocity_jacobian(STATE), num, atol=1e-9)


def test_process_noise_is_symmetric_psd():
    q = process_noise(STATE, 0.4, 0.01, 1e-6, 0.25, 1e-9)
    np.testing.assert_allclose(q, q.T)
    assert np.linalg.eigvalsh(q).min() > -1e-15


@pytest.mark.parametrize("coupling", [1.0, 0.0])
def test_numba_kernel_matches_numpy_twin(coupling):
    rng = np.random.default_rng(0)
    dt = np.full(300, 0.005)
    dt[7] = 0.0  # a repeated timestamp is skipped
    w = rng.normal(0, 0.5, 300)
    p0 = np.diag([0.0, 0.0, 0.0, 0.2, 0.2, 1e-4, 4e-4])
    xa, pa = propagate_numpy(STATE, p0, dt, w, 1e-7, 0.25, 4e-10, coupling)
    xb, pb = propagate_batch(STATE, p0, dt, w, 1e-7, 0.25, 4e-10, coupling)
    np.testing.assert_allclose(xa, xb, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pa, pb, rtol=1e-10, atol=1e-14)


def test_batch_and_per_sample_filters_agree():
    sim = simulate(1, 3.0)
    a, *_ = run_filter(sim, CONFIG)
    b, *_ = run_filter(sim, dataclasses.replace(CONFIG, batch_predict=False))
    np.testing.assert_allclose(a.pose_xyyaw, b.pose_xyyaw, atol=1e-10)
    np.testing.assert_allclose(a.P, b.P, atol=1e-12)


def test_angle_residual_wraps():
    assert angle_residual(np.array([[3.1]]), np.array([[-3.1]]))[0, 0] == pytest.approx(
        6.2 - 2 * np.pi
    )


# -- behaviour ----------------------------------------------------------------------------------
def test_straight_flight_integrates_forward():
    ekf = RadarGyroEkf(CONFIG, RADAR_TO_BODY_FORWARD)
    ekf.x[3, 0] = 2.0  # 2 m/s forward
    ekf.predict_gyro(np.arange(0, 1_000_001, 5000), np.zeros(201))
    np.testing.assert_allclose(ekf.pose_xyyaw, [2.0, 0.0, 0.0], atol=1e-9)
    # A quarter turn at constant world velocity: the body velocity rotates the other way.
    ekf = RadarGyroEkf(CONFIG, RADAR_TO_BODY_FORWARD)
    ekf.x[3, 0] = 1.0
    ekf.predict_gyro(np.arange(0, 1_000_001, 1000), np.full(1001, np.pi / 2))
    assert ekf.pose_xyyaw[2] == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(ekf.pose_xyyaw[:2], [1.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(ekf.velocity_body_m_s, [0.0, -1.0], atol=1e-3)


def test_keyframe_at_a_time_predicts_up_to_it():
    ekf = RadarGyroEkf(CONFIG, RADAR_TO_BODY_FORWARD)
    ekf.x[3, 0] = 2.0
    ekf.predict_gyro(np.arange(0, 99_001, 1000), np.zeros(100))
    assert ekf.delta_since_keyframe()[0] == pytest.approx(0.198)
    assert ekf.delta_since_keyframe(100_000)[0] == pytest.approx(0.2)
    delta, _ = ekf.take_keyframe(100_000)
    assert delta[0] == pytest.approx(0.2) and ekf.t_us == 100_000


def test_the_bias_sigma_survives_keyframes_and_is_what_the_edges_lose():
    """The gyro-bias sigma is the filter's and a keyframe does not reset it; the heading drift it
    causes over a span is sigma_b * T, which the sum of independent edge variances underrates."""
    ekf = RadarGyroEkf(CONFIG, RADAR_TO_BODY_FORWARD)
    assert ekf.gyro_bias_sigma_rad_s == pytest.approx(CONFIG.initial_bias_sigma_rad_s)
    yaw_var_sum = 0.0
    for k in range(20):  # 20 keyframes, 1 s apart, no radar: the bias is never observed
        t0 = k * 1_000_000
        ekf.predict_gyro(np.arange(t0, t0 + 1_000_001, 5000), np.zeros(201))
        _, cov = ekf.take_keyframe(t0 + 1_000_000)
        yaw_var_sum += cov[2, 2]
    sigma_b = ekf.gyro_bias_sigma_rad_s
    assert sigma_b >= CONFIG.initial_bias_sigma_rad_s
    assert math.sqrt(yaw_var_sum) < 0.5 * sigma_b * 20.0  # edges: ~sqrt(20) x one edge's


def test_keyframes_compose_to_the_global_pose():
    sim = simulate(2, 6.0)
    ekf = RadarGyroEkf(CONFIG, RADAR_TO_BODY_FORWARD)
    t = sim["t_us"]
    g0, chain = 0, np.zeros(3)
    for j, (t_r, det) in enumerate(sim["frames"]):
        g1 = int(np.searchsorted(t, t_r))
        ekf.predict_gyro(t[g0:g1], sim["gyro"][g0:g1])
        g0 = g1
        ekf.update_radar(t_r, det)
        if j % 7 == 3:
            peek = ekf.delta_since_keyframe()
            before = ekf.pose_xyyaw
            delta, cov = ekf.take_keyframe()
            np.testing.assert_array_equal(peek, delta)
            np.testing.assert_allclose(ekf.pose_xyyaw, before, atol=1e-12)
            assert np.all(ekf.delta_since_keyframe() == 0)
            assert np.all(ekf.P[0:3] == 0) and np.all(ekf.P[:, 0:3] == 0)
            assert np.linalg.eigvalsh(cov).min() > 0
            chain = compose(chain, delta)
    chain = compose(chain, ekf.delta_since_keyframe())
    np.testing.assert_allclose(chain, ekf.pose_xyyaw, atol=1e-9)


@pytest.mark.parametrize("model", ["world", "body"])
def test_nees_within_chi_square_bounds(model):
    """Monte Carlo over 100 independent 2 s flights: the second keyframe delta (3 dof) and the
    final velocity + bias (3 dof) have average NEES inside the two-sided 99 % chi-square bounds.
    (Keyframes of one flight share the barely observable bias error, so they are not independent
    samples; independent flights are.)"""
    n_runs = 100
    config = dataclasses.replace(CONFIG, velocity_model=model)
    deltas, states = [], []
    for seed in range(n_runs):
        _, nd, nv = run_filter(simulate(100 + seed, 2.0, config), config)
        deltas.append(nd[-1])
        states.append(nv[-1])
    lo, hi = (chi2.ppf(q, 3 * n_runs) / n_runs for q in (0.005, 0.995))
    print(
        f"{model}: NEES keyframe {np.mean(deltas):.2f} velocity+bias {np.mean(states):.2f} "
        f"(bounds {lo:.2f}-{hi:.2f}, {n_runs} runs)"
    )
    assert lo < np.mean(deltas) < hi
    assert lo < np.mean(states) < hi


def test_static_initialisation_finds_the_gyro_bias():
    """1.5 s at rest with a biased gyro, then a straight flight: the bias comes from the rest."""
    rng = np.random.default_rng(5)
    cfg = dataclasses.replace(CONFIG, static_init_s=1.0)
    ekf = RadarGyroEkf(cfg, RADAR_TO_BODY_FORWARD)
    bias = 0.0075
    t = np.arange(0, 3_000_001, 5000)
    gyro = bias + rng.normal(0, GYRO_NOISE / np.sqrt(0.005), t.size)
    g0 = 0
    for t_r in range(100_000, 3_000_001, 100_000):
        g1 = int(np.searchsorted(t, t_r))
        ekf.predict_gyro(t[g0:g1], gyro[g0:g1])
        g0 = g1
        speed = 0.0 if t_r < 1_500_000 else 1.0
        d = np.zeros(40, RADAR_DETECTION_DTYPE)
        d["x_m"], d["y_m"] = rng.uniform(-5, 5, 40), rng.uniform(0.5, 9, 40)
        u = np.stack([d["x_m"], d["y_m"]], 1) / np.hypot(d["x_m"], d["y_m"])[:, None]
        d["doppler_m_s"] = -u[:, 1] * speed + rng.normal(0, 0.02, 40)
        ekf.update_radar(t_r, d)
    assert ekf.static_bias_rad_s == pytest.approx(bias, abs=5e-4)
    assert ekf.gyro_bias_rad_s == pytest.approx(bias, abs=5e-4)
    assert abs(ekf.pose_xyyaw[2]) < 0.01  # without the bias: 0.0075 rad/s * 3 s = 0.0225
    # At rest with a sparse, noisy radar (8 detections, 0.06 m/s Doppler noise: single fits
    # above static_speed_m_s, but consistent with zero): still initialised.
    ekf3 = RadarGyroEkf(cfg, RADAR_TO_BODY_FORWARD)
    g0, fast = 0, 0
    for t_r in range(100_000, 1_500_001, 100_000):
        g1 = int(np.searchsorted(t, t_r))
        ekf3.predict_gyro(t[g0:g1], gyro[g0:g1])
        g0 = g1
        sparse = np.zeros(8, RADAR_DETECTION_DTYPE)
        sparse["x_m"], sparse["y_m"] = rng.uniform(-5, 5, 8), rng.uniform(0.5, 9, 8)
        sparse["doppler_m_s"] = rng.normal(0, 0.06, 8)
        ekf3.update_radar(t_r, sparse)
        m = ekf3.last_velocity
        fast += m is not None and np.hypot(*m.velocity_body_m_s) > cfg.static_speed_m_s
    assert fast > 0  # the old speed-only test would have given up
    assert ekf3.static_bias_rad_s == pytest.approx(bias, abs=1e-3)
    # Moving from the start: no static initialisation.
    ekf2 = RadarGyroEkf(cfg, RADAR_TO_BODY_FORWARD)
    ekf2.predict_gyro(t[:20], gyro[:20])
    d["doppler_m_s"] = -u[:, 1]
    ekf2.update_radar(int(t[20]), d)
    assert ekf2.static_bias_rad_s is None and not ekf2._static_pending


def test_static_initialisation_refuses_a_gusty_hover():
    """Hovering: the radar sees no speed and the yaw rate is steady (inside the bias range),
    but gusts roll and pitch the body, which the gyro's x / y rates show: no bias is taken;
    the same yaw data without the x / y rates passes (they are what decides)."""
    rng = np.random.default_rng(7)
    cfg = dataclasses.replace(CONFIG, static_init_s=1.0)
    t = np.arange(0, 2_000_001, 1000)
    noise = GYRO_NOISE / np.sqrt(0.001)
    gyro_z = 0.015 + rng.normal(0, noise, t.size)
    gust = 0.03 * np.sin(2 * np.pi * 0.8 * t * 1e-6)[:, None] * np.array([1.0, -0.7])
    gyro_xy = gust + rng.normal(0, noise, (t.size, 2))
    d = np.zeros(40, RADAR_DETECTION_DTYPE)
    d["x_m"], d["y_m"] = rng.uniform(-5, 5, 40), rng.uniform(0.5, 9, 40)
    d["doppler_m_s"] = rng.normal(0, 0.01, 40)
    found = {}
    for with_xy in (True, False):
        ekf = RadarGyroEkf(cfg, RADAR_TO_BODY_FORWARD)
        g0 = 0
        for t_r in range(100_000, 2_000_001, 100_000):
            g1 = int(np.searchsorted(t, t_r))
            ekf.predict_gyro(t[g0:g1], gyro_z[g0:g1], gyro_xy[g0:g1] if with_xy else None)
            g0 = g1
            ekf.update_radar(t_r, d)
        found[with_xy] = ekf.static_bias_rad_s
    assert found[True] is None
    assert found[False] == pytest.approx(0.015, abs=1e-3)


@pytest.mark.parametrize("kind", ["slow_yaw", "wobble"])
def test_static_initialisation_refuses_a_turning_hover(kind):
    """Radar-static but yawing in place (which the radar cannot see) faster than any gyro
    bias (``static_max_rate_rad_s``), or wobbling: no bias is taken."""
    rng = np.random.default_rng(6)
    cfg = dataclasses.replace(CONFIG, static_init_s=1.0)
    ekf = RadarGyroEkf(cfg, RADAR_TO_BODY_FORWARD)
    t = np.arange(0, 2_000_001, 1000)
    yaw_rate = (
        np.full(t.size, 1.5 * cfg.static_max_rate_rad_s)
        if kind == "slow_yaw"
        else 0.01 + 0.05 * np.sin(2 * np.pi * 1.5 * t * 1e-6)
    )
    gyro = yaw_rate + rng.normal(0, GYRO_NOISE / np.sqrt(0.001), t.size)
    d = np.zeros(40, RADAR_DETECTION_DTYPE)
    d["x_m"], d["y_m"] = rng.uniform(-5, 5, 40), rng.uniform(0.5, 9, 40)
    d["doppler_m_s"] = rng.normal(0, 0.01, 40)
    g0 = 0
    for t_r in range(100_000, 2_000_001, 100_000):
        g1 = int(np.searchsorted(t, t_r))
        ekf.predict_gyro(t[g0:g1], gyro[g0:g1])
        g0 = g1
        ekf.update_radar(t_r, d)
    assert ekf.static_bias_rad_s is None and not ekf._static_pending


def test_body_velocity_model_keeps_body_velocity_through_a_turn():
    cfg = dataclasses.replace(CONFIG, velocity_model="body")
    ekf = RadarGyroEkf(cfg, RADAR_TO_BODY_FORWARD)
    ekf.x[3, 0] = 1.0
    ekf.predict_gyro(np.arange(0, 1_000_001, 1000), np.full(1001, np.pi / 2))
    np.testing.assert_allclose(ekf.velocity_body_m_s, [1.0, 0.0], atol=1e-12)
    # A quarter circle of radius 2/pi: ends at (2/pi, 2/pi).
    np.testing.assert_allclose(ekf.pose_xyyaw[:2], [2 / np.pi, 2 / np.pi], atol=2e-3)


def test_mahalanobis_gate_rejects_outlier_then_recovers():
    ekf = RadarGyroEkf(dataclasses.replace(CONFIG, max_consecutive_gated=2), RADAR_TO_BODY_FORWARD)
    ekf.predict_gyro(np.array([0, 5000]), np.zeros(2))
    cov = np.eye(2) * 0.01
    assert ekf.update_velocity(np.array([0.5, 0.0]), cov)
    assert not ekf.update_velocity(np.array([30.0, 0.0]), cov)
    assert ekf.n_gated == 1
    assert not ekf.update_velocity(np.array([30.0, 0.0]), cov)
    assert ekf.update_velocity(np.array([30.0, 0.0]), cov)  # third in a row: accepted


def test_radar_before_gyro_is_tolerated_briefly():
    sim = simulate(3, 1.0)
    ekf = RadarGyroEkf(CONFIG, RADAR_TO_BODY_FORWARD)
    t_r, det = sim["frames"][0]
    assert ekf.update_radar(t_r, det) is not None
    with pytest.raises(OdometryError, match="no gyro samples"):
        ekf.update_radar(t_r + 2_000_000, det)


# -- bad input ----------------------------------------------------------------------------------
def test_bad_gyro_input_is_a_clear_error():
    ekf = RadarGyroEkf(CONFIG, RADAR_TO_BODY_FORWARD)
    with pytest.raises(OdometryError, match="no gyro samples"):
        ekf.predict_gyro(np.zeros(0, np.int64), np.zeros(0))
    with pytest.raises(OdometryError, match="NaN"):
        ekf.predict_gyro(np.array([0, 5000]), np.array([0.0, np.nan]))
    with pytest.raises(OdometryError, match="backwards"):
        ekf.predict_gyro(np.array([5000, 0]), np.zeros(2))
    with pytest.raises(OdometryError, match="differ in length"):
        ekf.predict_gyro(np.array([0, 5000]), np.zeros(3))
    ekf.predict_gyro(np.array([0, 5000]), np.zeros(2))
    with pytest.raises(OdometryError, match="gap"):
        ekf.predict_gyro(np.array([5_000_000]), np.zeros(1))
    with pytest.raises(OdometryError, match="older"):
        ekf.predict_gyro(np.array([1000]), np.zeros(1))


def test_non_pd_or_nan_covariance_is_a_clear_error():
    ekf = RadarGyroEkf(CONFIG, RADAR_TO_BODY_FORWARD)
    ekf.predict_gyro(np.array([0, 5000]), np.zeros(2))
    with pytest.raises(OdometryError, match="not positive definite"):
        ekf.update_velocity(np.zeros(2), np.diag([1.0, -1.0]))
    with pytest.raises(OdometryError, match="NaN"):
        ekf.update_velocity(np.zeros(2), np.array([[np.nan, 0], [0, 1.0]]))
    with pytest.raises(OdometryError, match="symmetric"):
        ekf.update_velocity(np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]]))


# -- NEES over 60 s horizons on a simulated flight with sparse radar -----------------------------
def _window_nees(streams, frames, config) -> dict:
    """Pose NEES (3 dof) of filter copies re-anchored every 10 s and scored 60 s later against
    the ground truth: ``benchmarks/radar_velocity.py --sim``'s own scoring."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from radar_velocity import score_odometry

    return score_odometry(streams, config, frames)


@pytest.fixture(scope="module")
def sparse_hall():
    """The open hall (MEMS gyro with turn-on bias and warm-up drift), lawnmower, tuning seed 0,
    120 s, with 88 % of the radar detections dropped: most frames cannot give a velocity."""
    from fusion_slam.sim.config import world_config
    from fusion_slam.sim.simulate import simulate_radar_imu

    streams = simulate_radar_imu(world_config("hall", "lawnmower", seed=0, duration_s=120.0))
    rng = np.random.default_rng(0)
    frames = [(t, d[rng.random(d.size) < 0.12]) for t, d in streams.radar_frames]
    return streams, frames


@pytest.mark.slow
def test_nees_over_60_s_stays_in_chi2_bounds_with_sparse_radar(sparse_hall):
    streams, frames = sparse_hall
    score = _window_nees(streams, frames, OdometryConfig())
    low, high = score["nees_low"], score["nees_high"]
    assert score["nees_windows"] >= 5
    assert score["no_velocity_share"] > 0.4  # the radar really is sparse
    assert low <= score["nees_mean"] <= high, (score["nees_mean"], low, high)
    # Without the covariance growth (no acceleration noise, a gyro bias taken as known) the
    # same filter is overconfident on the same data.
    frozen = OdometryConfig(
        accel_noise_m_s2_sqrt_hz=0.01, initial_bias_sigma_rad_s=1e-4,
        gyro_bias_walk_rad_s2_sqrt_hz=1e-6,
    )  # fmt: skip
    nees_frozen = _window_nees(streams, frames, frozen)["nees_mean"]
    assert nees_frozen > high, nees_frozen


@pytest.mark.parametrize("sigma_rad", [0.0, 0.02])
def test_mount_misalignment_grows_lateral_sigma_with_distance(sigma_rad):
    """Straight at 1 m/s with precise radar fixes for 30 s: a mount yaw prior sigma makes the
    lateral position sigma grow as sigma x distance (30 m); without it the fixes keep it small.
    The state estimate is the same either way (the radar cannot see the misalignment)."""
    config = dataclasses.replace(
        CONFIG,
        velocity_misalignment_sigma_rad=sigma_rad,
        velocity_model="body",
        initial_bias_sigma_rad_s=1e-6,  # a known gyro bias: the heading stays certain
        gyro_bias_walk_rad_s2_sqrt_hz=1e-9,
    )
    ekf = RadarGyroEkf(config, RADAR_TO_BODY_FORWARD)
    cov = np.eye(2) * 0.01**2
    for k in range(300):
        t0 = k * 100_000
        ekf.predict_gyro(np.array([t0, t0 + 50_000]), np.zeros(2))
        ekf.update_velocity(np.array([1.0, 0.0]), cov)
    lateral_sigma_m = float(np.sqrt(ekf.P[1, 1]))
    assert ekf.delta_since_keyframe()[0] == pytest.approx(30.0, abs=0.2)
    assert abs(ekf.delta_since_keyframe()[1]) < 1e-9
    if sigma_rad > 0:
        assert lateral_sigma_m == pytest.approx(sigma_rad * 30.0, rel=0.1)
    else:
        assert lateral_sigma_m < 0.1 * 0.02 * 30.0


def _blocks(rates: np.ndarray, per_block: int) -> list:
    """(n, sums, sums of squares) of consecutive blocks of ``rates`` (n, axes)."""
    out = []
    for k in range(0, rates.shape[0] - per_block + 1, per_block):
        b = rates[k : k + per_block]
        out.append((per_block, b.sum(axis=0), (b**2).sum(axis=0)))
    return out


def test_rate_steadiness_chi2_is_chi2_at_rest_and_large_for_a_wander():
    from scipy.stats import chi2

    from fusion_slam.graph.ekf import rate_steadiness_chi2

    rng = np.random.default_rng(3)
    n = 1000
    t_s = np.arange(n) * 1e-3
    stats = []
    for _ in range(200):  # at rest: constant bias + white noise, 20 chunks of 50 samples
        rates = 0.01 + rng.normal(0, 0.005, (n, 3))
        stat, dof = rate_steadiness_chi2(_blocks(rates, 50))
        stats.append(stat)
    assert dof == 19 * 3
    assert np.mean(stats) == pytest.approx(dof, rel=0.1)  # chi2(dof) has mean dof
    assert np.mean(np.array(stats) > chi2.ppf(0.999, dof)) < 0.01
    # a yaw rate wandering by 0.01 rad/s over the second (hover yaw jitter), same noise
    wander = 0.01 * np.sin(2 * np.pi * 0.7 * t_s)[:, None]
    stat, dof = rate_steadiness_chi2(_blocks(0.01 + wander + rng.normal(0, 0.005, (n, 3)), 50))
    assert stat > 5 * chi2.ppf(0.999, dof)
    assert rate_steadiness_chi2(_blocks(rng.normal(0, 1, (100, 1)), 50)) == (0.0, 0)


def test_static_steady_quantile_must_be_a_probability():
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ConfigError, match="static_steady_quantile"):
            OdometryConfig(static_steady_quantile=bad)
