"""Quadrotor attitude and gyro error sources of the simulator: tilt follows acceleration and drag,
the gyro measures body rates (not the world yaw rate) when tilted, the accelerometer the rotated
specific force; bias instability and warm-up drift; with every new source off, the old level
flight and the old IMU come back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from fusion_slam.sim import build_scene, preset_config
from fusion_slam.sim.config import ImuConfig, TrajectoryConfig
from fusion_slam.sim.imu import GRAVITY_M_S2, ImuSensor
from fusion_slam.sim.trajectory import Trajectory, euler_to_matrix, with_attitude, with_rest

STILL_AIR = dict(gust_tilt_deg=0.0, trim_tilt_deg=0.0)


def _straight_accelerating(a_m_s2: float, duration_s: float = 20.0) -> Trajectory:
    t = np.arange(0.0, duration_s, 0.01)
    return Trajectory(t, 0.5 * a_m_s2 * t**2, np.zeros(t.size), np.full(t.size, 1.4), t * 0)


def _circle(radius_m: float, speed_m_s: float, duration_s: float = 30.0) -> Trajectory:
    t = np.arange(0.0, duration_s, 0.01)
    w = speed_m_s / radius_m
    x, y = radius_m * np.sin(w * t), radius_m * (1 - np.cos(w * t))  # CCW, heading w t
    return Trajectory(t, x, y, np.full(t.size, 1.4), w * t)


def test_tilt_follows_acceleration_and_drag():
    rng = np.random.default_rng(0)
    # accelerating forward (no drag): nose down by atan(a / g)
    cfg = TrajectoryConfig(rotor_drag_1_s=0.0, **STILL_AIR)
    st = with_attitude(_straight_accelerating(0.4), cfg, rng).evaluate(np.arange(2.0, 18.0, 0.5))
    np.testing.assert_allclose(st.pitch, np.arctan(0.4 / GRAVITY_M_S2), atol=1e-4)
    np.testing.assert_allclose(st.roll, 0.0, atol=1e-6)
    # rotor drag: cruising at v needs a nose-down pitch atan(k v / g)
    t = np.arange(0.0, 20.0, 0.01)
    cruise = Trajectory(t, 1.0 * t, 0 * t, np.full(t.size, 1.4), 0 * t)
    drag = TrajectoryConfig(rotor_drag_1_s=0.3, **STILL_AIR)
    st = with_attitude(cruise, drag, rng).evaluate(np.arange(2.0, 18.0, 0.5))
    np.testing.assert_allclose(st.pitch, np.arctan(0.3 / GRAVITY_M_S2), atol=1e-4)
    # a CCW turn banks left (left side down: negative roll) by atan(v^2 / (R g))
    st = with_attitude(_circle(3.0, 1.0), cfg, rng).evaluate(np.arange(5.0, 25.0, 0.5))
    np.testing.assert_allclose(st.roll, -np.arctan(1.0 / (3.0 * GRAVITY_M_S2)), atol=2e-3)
    np.testing.assert_allclose(st.pitch, 0.0, atol=2e-3)
    # ... and the thrust axis (body z) is along a + g z: the specific force has no x, y part
    np.testing.assert_allclose(st.specific_force()[:, :2], 0.0, atol=5e-3)


def test_seq1_attitude_is_a_quadrotor_s():
    scene = build_scene(preset_config("seq1", seed=0))
    st = scene.trajectory.evaluate(np.arange(0.0, scene.duration_s, 0.01))
    tilt = np.degrees(np.hypot(st.roll, st.pitch))
    assert 1.0 < np.median(tilt) < 5.0 and tilt.max() < 12.0
    # pitch follows the forward acceleration and drag, roll the lateral acceleration (the
    # attitude loop lags by ~0.1 s; gusts and trim come on top)
    c, s = np.cos(st.yaw), np.sin(st.yaw)
    acc_fwd = gaussian_filter1d(c * st.ax + s * st.ay, 10)
    acc_left = gaussian_filter1d(-s * st.ax + c * st.ay, 10)
    speed = np.hypot(st.vx, st.vy)
    thrust_pitch = np.arctan((acc_fwd + 0.3 * speed) / GRAVITY_M_S2)
    assert np.corrcoef(thrust_pitch, st.pitch)[0, 1] > 0.5
    assert np.corrcoef(-np.arctan(acc_left / GRAVITY_M_S2), st.roll)[0, 1] > 0.5
    # rates are those of a small quadrotor hovering and cruising: a few deg/s
    rates = np.degrees(st.body_rates()[:, :2])
    assert 0.5 < np.sqrt(np.mean(rates**2)) < 10.0


def test_euler_rates_are_the_body_angular_velocity():
    scene = build_scene(preset_config("seq2", seed=3, duration_s=30.0))
    t = np.arange(1.0, 29.0, 0.37)
    h = 1e-5
    st, after = scene.trajectory.evaluate(t), scene.trajectory.evaluate(t + h)
    r0, r1 = st.rotation(), after.rotation()
    ref = Rotation.from_euler("ZYX", np.stack([st.yaw, st.pitch, st.roll], 1)).as_matrix()
    np.testing.assert_allclose(r0, ref, atol=1e-12)
    # R^T dR/dt = [omega]x
    skew = np.einsum("nji,njk->nik", r0, (r1 - r0) / h)
    omega = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)
    np.testing.assert_allclose(st.body_rates(), omega, atol=1e-4)
    np.testing.assert_allclose(euler_to_matrix(0.1, 0.2, 0.3)[0], Rotation.from_euler(
        "ZYX", [0.3, 0.2, 0.1]).as_matrix(), atol=1e-12)  # fmt: skip


def test_tilted_gyro_is_not_the_yaw_rate_but_noise_free_exact():
    scene = build_scene(preset_config("seq1", seed=0, duration_s=40.0))
    imu = ImuSensor(ImuConfig().noise_free(), np.random.default_rng(0))
    t = np.arange(0.0, 40.0, 1e-3)
    gyro, accel = imu.sample(scene.trajectory, t)
    st = scene.trajectory.evaluate(t)
    np.testing.assert_allclose(gyro, st.body_rates(), atol=1e-12)
    # the body z gyro differs from the world yaw rate by -dpitch sin(roll) and the cosines
    assert np.abs(gyro[:, 2] - st.yaw_rate).max() > 1e-3
    assert np.abs(gyro[:, :2]).max() > 0.02  # roll / pitch rates and the tilted yaw rate
    # the accelerometer sees gravity rotated into the tilted body: norm |a + g z|
    f = np.stack([st.ax, st.ay, st.az + GRAVITY_M_S2], axis=1)
    np.testing.assert_allclose(np.linalg.norm(accel, axis=1), np.linalg.norm(f, axis=1))
    np.testing.assert_allclose(accel[:, 0], np.einsum("ni,ni->n", st.rotation()[:, :, 0], f))


def test_level_flight_is_the_old_model():
    cfg = preset_config("seq1", seed=0, duration_s=30.0)
    level = dataclasses.replace(cfg, trajectory=cfg.trajectory.level())
    a, b = build_scene(cfg), build_scene(level)
    # the attitude and the altitude wander are drawn after the path: x, y, yaw are the same
    np.testing.assert_array_equal(
        a.trajectory.knots[:, [0, 1, 3]], b.trajectory.knots[:, [0, 1, 3]]
    )
    t = np.arange(0.0, 30.0, 0.01)
    st = b.trajectory.evaluate(t)
    assert not np.any(st.roll) and not np.any(st.pitch)
    assert np.abs(st.z - cfg.trajectory.altitude_m).max() < 4 * cfg.trajectory.altitude_sway_m
    np.testing.assert_array_equal(st.body_rates()[:, 2], st.yaw_rate)
    np.testing.assert_array_equal(st.body_rates()[:, :2], 0.0)
    c, s = np.cos(st.yaw), np.sin(st.yaw)
    np.testing.assert_allclose(st.body_velocity()[:, 0], c * st.vx + s * st.vy, atol=1e-12)
    # noise-free level IMU: gyro = (0, 0, yaw rate), accel = level acceleration + g
    imu = ImuSensor(cfg.imu.noise_free(), np.random.default_rng(1))
    gyro, accel = imu.sample(b.trajectory, t)
    np.testing.assert_array_equal(gyro[:, 2], st.yaw_rate)
    np.testing.assert_array_equal(gyro[:, :2], 0.0)
    np.testing.assert_allclose(accel[:, 2], st.az + GRAVITY_M_S2)
    # the tilted flight: z wanders slowly by ~altitude_wander_m
    za = a.trajectory.evaluate(t).z
    assert np.ptp(za) > np.ptp(st.z)


def test_new_imu_terms_off_reproduce_the_old_noise():
    """With the bias instability and warm-up off, the draws are those of the older model."""
    cfg = ImuConfig(gyro_bias_gm_sigma=0.0, gyro_warmup_drift=0.0)
    scene = build_scene(preset_config("seq1", seed=0, duration_s=5.0))
    t = np.arange(0.0, 2.0, 1e-3)
    rng = np.random.default_rng(7)
    imu = ImuSensor(cfg, np.random.default_rng(7))
    gyro, _ = imu.sample(scene.trajectory, t)
    # the older model by hand: bias, accel bias, vibration, scale, then walk and white noise
    bias = cfg.gyro_bias_sigma * rng.standard_normal(3)
    rng.standard_normal(3), rng.standard_normal((3, 3)), rng.uniform(0, 1, (3, 3))
    scale = 1.0 + cfg.gyro_scale_error * rng.choice([-1.0, 1.0], 3)
    walk = bias + np.cumsum(
        cfg.gyro_bias_walk * np.sqrt(1e-3) * rng.standard_normal((t.size, 3)), 0
    )
    white = cfg.gyro_noise_density * np.sqrt(1e3) * rng.standard_normal((t.size, 3))
    expected = scene.trajectory.evaluate(t).body_rates() * scale + walk + white
    np.testing.assert_allclose(gyro, expected, atol=1e-12)
    np.testing.assert_array_equal(imu.initial_gyro_bias, bias)


def test_gyro_bias_instability_is_gauss_markov():
    cfg = dataclasses.replace(
        ImuConfig().noise_free(), rate_hz=100.0, gyro_bias_gm_sigma=0.01, gyro_bias_gm_tau_s=2.0
    )
    imu = ImuSensor(cfg, np.random.default_rng(3))
    level = Trajectory(np.arange(0.0, 2001.0), *np.zeros((4, 2001)))
    t = np.arange(0.0, 2000.0, 0.01)
    parts = [imu.sample(level, chunk)[0] for chunk in np.array_split(t, 7)]  # state carries on
    b = np.concatenate(parts)
    # continuous across chunks: no step larger than ~6 sigma of the AR(1) innovation (1e-3)
    assert np.abs(np.diff(b, axis=0)).max() < 0.006
    assert b.std(axis=0) == pytest.approx([0.01] * 3, rel=0.15)
    lag = 200  # one correlation time
    rho = [np.corrcoef(b[:-lag, k], b[lag:, k])[0, 1] for k in range(3)]
    np.testing.assert_allclose(rho, np.exp(-1.0), atol=0.1)


def test_gyro_warm_up_drift():
    cfg = dataclasses.replace(
        ImuConfig().noise_free(),
        gyro_warmup_drift=0.002,
        gyro_warmup_tau_s=100.0,
        gyro_power_on_s=50.0,
    )
    imu = ImuSensor(cfg, np.random.default_rng(4))
    level = Trajectory(np.arange(0.0, 301.0), *np.zeros((4, 301)))
    t = np.arange(0.0, 300.0, 0.5)
    gyro, _ = imu.sample(level, t)
    expected = imu.warmup_drift * (1 - np.exp(-(t[:, None] + 50.0) / 100.0))
    np.testing.assert_allclose(gyro, expected, atol=1e-15)
    assert np.all(np.abs(imu.warmup_drift) > 0)
    assert np.all(np.diff(np.abs(gyro), axis=0) > 0)  # it keeps moving the same way
    np.testing.assert_allclose(imu.initial_gyro_bias, expected[0])


def test_rest_start_is_still_then_flies_the_same_path():
    """``with_rest``: ``rest_s`` of no motion at the first pose (a drone on its landing gear),
    then the flight unchanged, delayed by ``rest_s``."""
    flight = with_attitude(
        _circle(3.0, 1.0), TrajectoryConfig(**STILL_AIR), np.random.default_rng(0)
    )
    rested = with_rest(flight, 2.0)
    still = rested.evaluate(np.arange(0.0, 1.9, 0.05))
    for name in ("vx", "vy", "vz"):
        np.testing.assert_allclose(getattr(still, name), 0.0, atol=1e-6)  # spline ringing
    np.testing.assert_allclose(still.yaw, flight.evaluate(0.0).yaw[0], atol=1e-12)
    later = np.arange(3.0, 25.0, 0.5)
    np.testing.assert_allclose(rested.evaluate(later + 2.0).x, flight.evaluate(later).x, atol=1e-9)
    assert rested.duration_s == pytest.approx(flight.duration_s + 2.0)
    assert with_rest(flight, 0.0) is flight


def test_mems_worlds_start_at_rest_and_the_presets_do_not():
    from fusion_slam.sim.config import REALISM_REST_S, world_config

    assert world_config("office", "loop", seed=0).trajectory.rest_s == REALISM_REST_S > 0
    assert preset_config("seq1").trajectory.rest_s == 0.0
