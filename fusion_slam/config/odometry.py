"""Odometry configuration: radar ego-velocity estimator and the radar-gyro EKF."""

from __future__ import annotations

from dataclasses import dataclass

from fusion_slam.config._base import ConfigError, require_in_range, require_positive

VELOCITY_ESTIMATORS = ("median", "ransac")
VELOCITY_MODELS = ("world", "body")


@dataclass(frozen=True)
class OdometryConfig:
    """Radar velocity estimation (Algorithm 1 or RANSAC LSQ) and EKF noise, in SI units."""

    velocity_estimator: str = "ransac"  # "median" (paper, Algorithm 1) or "ransac"
    valid_angle_deg: float = 60.0  # theta_v (median estimator)
    min_detections: int = 5
    ransac_iterations: int = 60
    ransac_threshold_m_s: float = 0.15  # Doppler inlier threshold
    min_inlier_ratio: float = 0.5
    ransac_seed: int = 0  # RANSAC draws are reproducible
    # fit (vx, vy, vz) instead of (vx, vy) with vz = 0: drones climb and sway, carried sensors
    # bounce; frames without elevation spread fall back on the 2D fit
    velocity_fit_3d: bool = True
    # 3D fit: prior sigma of the sensor's vertical speed (m/s; a drone's climb rate, a carried
    # sensor's step bounce), which keeps frames with little elevation spread well posed
    vertical_speed_sigma_m_s: float = 0.5
    doppler_sigma_floor_m_s: float = 0.03  # floor on the per-detection Doppler sigma
    median_lateral_sigma_m_s: float = 0.5  # median estimator: lateral pseudo-measurement sigma
    gyro_noise_rad_s_sqrt_hz: float = 1.7e-4
    gyro_bias_walk_rad_s2_sqrt_hz: float = 2e-5
    accel_noise_m_s2_sqrt_hz: float = 0.5  # body-velocity random walk driving the EKF
    radar_velocity_sigma_m_s: float = 0.05  # added in quadrature to each fitted velocity axis
    mahalanobis_gate: float = 13.8  # chi2(2 dof) 0.999
    initial_bias_sigma_rad_s: float = 0.01
    initial_velocity_sigma_m_s: float = 1.0
    # Prior sigma of the radar-to-body mount yaw (rad): the yaw error of every radar velocity
    # fix, unobservable by the radar and the gyro, so the position covariance grows with the
    # distance flown (0 = a perfect extrinsic, the EKF of the paper).
    velocity_misalignment_sigma_rad: float = 0.0
    max_gyro_gap_s: float = 0.5  # a longer gap between gyro samples is an error
    max_consecutive_gated: int = 10  # after this many gated radar frames in a row, accept
    batch_predict: bool = True  # integrate gyro chunks with the numba kernel
    # "body": body velocity constant between updates (coordinated turn, the default); "world":
    # world velocity constant (the body velocity turns with -dyaw; observes the gyro bias, but
    # biases it when the velocity really follows the heading -- see graph/ekf.py).
    velocity_model: str = "body"
    # Gyro-bias initialisation from the first static_init_s of radar-static data (0 = off;
    # declines by itself when the body moves, hovers or turns from the start, see graph/ekf.py):
    # a MEMS gyro's turn-on offset (+-1 deg/s typical) is only measurable at rest.
    static_init_s: float = 1.0
    static_speed_m_s: float = 0.05  # radar speed below which the body counts as static
    # a static-window gyro mean above this is a yaw, not a bias: 3 x the +-1 deg/s typical
    # zero-rate offset of consumer MEMS gyros (Bosch BMI088 datasheet), 3 deg/s
    static_max_rate_rad_s: float = 0.0524
    # bias sigma left after a static initialisation: the window measures the turn-on offset,
    # not the warm-up drift still to come, which the radar cannot observe either: TCO x heating,
    # 0.015-0.05 deg/s/K (BMI088, ICM-20948 datasheets) x ~10 K = 0.15-0.5 deg/s; 0.29 deg/s
    static_residual_bias_sigma_rad_s: float = 0.005
    # chi-square quantile of the static window's rate-steadiness test (graph/ekf.py): above it
    # the gyro rate wanders (a hover), below it the window is white noise about a bias
    static_steady_quantile: float = 0.999

    def __post_init__(self) -> None:
        if self.velocity_estimator not in VELOCITY_ESTIMATORS:
            raise ConfigError(
                f"odometry.velocity_estimator must be one of {VELOCITY_ESTIMATORS}, "
                f"got '{self.velocity_estimator}'"
            )
        if self.velocity_model not in VELOCITY_MODELS:
            raise ConfigError(
                f"odometry.velocity_model must be one of {VELOCITY_MODELS}, "
                f"got '{self.velocity_model}'"
            )
        if self.velocity_misalignment_sigma_rad < 0:
            raise ConfigError(
                "odometry.velocity_misalignment_sigma_rad must be >= 0, "
                f"got {self.velocity_misalignment_sigma_rad}"
            )
        if self.static_init_s < 0:
            raise ConfigError(f"odometry.static_init_s must be >= 0, got {self.static_init_s}")
        require_positive(
            "odometry",
            valid_angle_deg=self.valid_angle_deg,
            min_detections=self.min_detections,
            ransac_iterations=self.ransac_iterations,
            ransac_threshold_m_s=self.ransac_threshold_m_s,
            doppler_sigma_floor_m_s=self.doppler_sigma_floor_m_s,
            median_lateral_sigma_m_s=self.median_lateral_sigma_m_s,
            gyro_noise_rad_s_sqrt_hz=self.gyro_noise_rad_s_sqrt_hz,
            gyro_bias_walk_rad_s2_sqrt_hz=self.gyro_bias_walk_rad_s2_sqrt_hz,
            accel_noise_m_s2_sqrt_hz=self.accel_noise_m_s2_sqrt_hz,
            radar_velocity_sigma_m_s=self.radar_velocity_sigma_m_s,
            mahalanobis_gate=self.mahalanobis_gate,
            initial_bias_sigma_rad_s=self.initial_bias_sigma_rad_s,
            initial_velocity_sigma_m_s=self.initial_velocity_sigma_m_s,
            max_gyro_gap_s=self.max_gyro_gap_s,
            static_speed_m_s=self.static_speed_m_s,
            static_max_rate_rad_s=self.static_max_rate_rad_s,
            static_residual_bias_sigma_rad_s=self.static_residual_bias_sigma_rad_s,
            vertical_speed_sigma_m_s=self.vertical_speed_sigma_m_s,
        )
        require_in_range(
            "odometry",
            "static_steady_quantile",
            self.static_steady_quantile,
            0.0,
            1.0,
            low_open=True,
            high_open=True,
        )
        if not 0.0 <= self.min_inlier_ratio <= 1.0:
            raise ConfigError(
                f"odometry.min_inlier_ratio must be in [0, 1], got {self.min_inlier_ratio}"
            )
