"""Radar-gyro odometry: a filterpy extended Kalman filter, keyframe-relative.

State (7,): ``[x, y, yaw, v_forward, v_left, gyro_z_bias, misalign]``. ``x, y, yaw`` is the body
pose *relative to the last keyframe* (in that keyframe's body frame: x forward, y left, yaw CCW);
``v_forward, v_left`` is the body-frame velocity as the radar measures it (m/s, FLU),
``gyro_z_bias`` the gyro z bias (rad/s) and ``misalign`` (rad) the yaw of the true body velocity
against the radar's: the radar-to-body mount yaw error, which rotates every velocity fix the same
way. The radar cannot see it (its estimate stays 0); its prior ``velocity_misalignment_sigma_rad``
makes the position covariance grow with the distance flown (a systematic lateral drift), which a
white velocity noise cannot (it averages out). The global pose is the last keyframe's global pose
composed with the relative pose.

Motion model, per gyro sample ``omega`` (rad/s) over ``dt`` (s) -- the paper's eq. (10) `odo_integ`
with the body velocity integrated in the keyframe frame::

    dtheta = (omega - b) dt
    p'     = p + R(yaw + m) v dt
    yaw'   = yaw + dtheta
    v'     = R(-k dtheta) v + w_a       (w_a: white acceleration, accel_noise_m_s2_sqrt_hz)
    b'     = b              + w_b       (bias random walk, gyro_bias_walk_rad_s2_sqrt_hz)
    m'     = m                          (constant mount yaw error)

``velocity_model`` sets ``k``: "body" (k = 0, the default) holds the body-frame velocity through
a turn, as a drone or a carried sensor flying along its heading does; "world" (k = 1) holds the
world velocity (the body velocity turns by ``-dtheta``), which makes the radar observe the gyro
bias -- and biases it when the platform in fact turns its velocity with its heading (measured: on
the rio bag the "world" bias went to +0.0046 rad/s against -0.0076 rad/s at rest; on simulated
seq2 without keyframes the "world" pose ended 3.5 m off, "body" 0.4 m).
with gyro white noise ``gyro_noise_rad_s_sqrt_hz`` entering through ``omega``. A gyro sample
covers the interval since the previous sample (or since the filter time, if a radar update moved
the filter past the previous sample). Radar frames update ``[v_forward, v_left]`` with the
ego-velocity estimate (:mod:`fusion_slam.graph.radar_velocity`) and its covariance, after a
Mahalanobis gate.

Keyframes (:meth:`RadarGyroEkf.take_keyframe`): the relative pose and its 3x3 covariance are
handed out and then reset to zero with zero covariance, together with their cross-covariances
with velocity, bias and misalignment. These keep their marginal covariance (they are body-frame
quantities, unchanged by the re-anchoring). Dropping the cross-covariances treats consecutive
odometry edges as independent, which is what a pose graph of BetweenFactors assumes. For the
velocity the correlation it drops is small whenever radar updates are frequent compared with
keyframes; not for the gyro bias, which the radar does not observe with the "body" velocity
model: it turns every edge the same way, so over T seconds the heading drifts by up to
``sigma_b * T``, while the sum of independent edges grows with sqrt(T). Keyframes therefore carry
:attr:`RadarGyroEkf.gyro_bias_sigma_rad_s` (``Keyframe.gyro_bias_sigma_rad_s``).

Static initialisation (``static_init_s`` > 0, 1 s by default): while the radar velocity stays
below ``static_speed_m_s`` or consistent with zero (each fit within ``mahalanobis_gate`` of
zero under the fit's own covariance) from the start, the gyro is averaged; after
``static_init_s`` of such data the bias is set to that mean (its sigma no smaller than
``static_residual_bias_sigma_rad_s``: the warm-up drift still to come), unless the mean exceeds
``static_max_rate_rad_s`` (3 x a MEMS gyro's turn-on offset: a yaw, not a bias), or the gyro
varies more than 3x its white noise, or its rate is not steady on any axis it is given: the
means of the window's gyro chunks scatter more than their own white noise allows
(:func:`rate_steadiness_chi2` above its ``static_steady_quantile`` chi-square quantile, 0.999;
hovering, the yaw wanders and gusts roll and pitch the body, by far more than this). A body that
starts in motion (every warehouse preset hovers from its first frame) keeps the prior bias.
The radar cannot see a steady yaw in place (static points keep zero Doppler): a platform that
starts yawing steadily below ``static_max_rate_rad_s`` would take that rate for a bias. With
the "body" velocity model the static window is the only source of bias information.

Prediction runs either per sample (:meth:`predict`, the filterpy path, numpy) or in chunks through
a numba kernel (``batch_predict``) whose plain numpy twin is ``tests/naive_ekf.py``.
"""

from __future__ import annotations

import logging

import numba
import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy.stats import chi2

from fusion_slam import FusionSlamError
from fusion_slam.config.odometry import OdometryConfig
from fusion_slam.graph.radar_velocity import RadarVelocityEstimator, VelocityMeasurement
from fusion_slam.graph.se2 import check_covariance, compose
from fusion_slam.types import wrap_angle

log = logging.getLogger(__name__)

DIM_X = 7
IX, IY, IYAW, IVF, IVL, IBIAS, IMIS = range(DIM_X)
_COV_FLOOR = 1e-12  # added to the diagonal of a keyframe covariance (m^2, rad^2)


def rate_steadiness_chi2(blocks: list[tuple[int, np.ndarray, np.ndarray]]) -> tuple[float, int]:
    """Between-block scatter of gyro rates against their within-block white noise (one-way
    ANOVA as a chi-square): ``blocks`` of (samples n, per-axis sums, per-axis sums of squares);
    returns the statistic summed over the axes and its degrees of freedom (0: too little data).
    A constant rate plus white noise gives chi2(dof); a rate that wanders gives more."""
    rows = [(n, s, q) for n, s, q in blocks if n >= 2]
    if len(rows) < 3:
        return 0.0, 0
    n = np.array([r[0] for r in rows], dtype=np.float64)[:, None]
    width = min(r[1].size for r in rows)
    s = np.array([r[1][-width:] for r in rows])
    q = np.array([r[2][-width:] for r in rows])
    total = n.sum()
    within = np.maximum((q - s**2 / n).sum(axis=0) / (total - n.size), 1e-30)
    means = s / n
    grand = s.sum(axis=0) / total
    stat = float(((n * (means - grand) ** 2).sum(axis=0) / within).sum())
    return stat, (n.size - 1) * width


class OdometryError(FusionSlamError):
    """Bad odometry input: NaN or missing gyro, time going backwards, a non-PD covariance."""


# -- the motion model, numpy (reference) ---------------------------------------------------------
def motion_model(
    x: np.ndarray, omega_rad_s: float, dt_s: float, coupling: float = 1.0
) -> np.ndarray:
    """Propagate the state (7,) by one gyro sample ``omega_rad_s`` over ``dt_s`` seconds.

    ``coupling`` 1: world-constant velocity (the body velocity turns by ``-dtheta``); 0: body-
    constant velocity (a coordinated turn)."""
    px, py, yaw, vf, vl, b, m = x
    dth = (omega_rad_s - b) * dt_s
    c, s = np.cos(yaw + m), np.sin(yaw + m)
    cp, sp = np.cos(coupling * dth), np.sin(coupling * dth)
    return np.array(
        [
            px + dt_s * (c * vf - s * vl),
            py + dt_s * (s * vf + c * vl),
            yaw + dth,
            cp * vf + sp * vl,
            -sp * vf + cp * vl,
            b,
            m,
        ]
    )


def motion_jacobian(
    x: np.ndarray, omega_rad_s: float, dt_s: float, coupling: float = 1.0
) -> np.ndarray:
    """d motion_model / d x, (7, 7)."""
    _, _, yaw, vf, vl, b, m = x
    dth = (omega_rad_s - b) * dt_s
    c, s = np.cos(yaw + m), np.sin(yaw + m)
    cp, sp = np.cos(coupling * dth), np.sin(coupling * dth)
    f = np.eye(DIM_X)
    f[0, 2] = dt_s * (-s * vf - c * vl)
    f[1, 2] = dt_s * (c * vf - s * vl)
    f[0, 6], f[1, 6] = f[0, 2], f[1, 2]
    f[0, 3], f[0, 4] = dt_s * c, -dt_s * s
    f[1, 3], f[1, 4] = dt_s * s, dt_s * c
    f[2, 5] = -dt_s
    f[3, 3], f[3, 4], f[4, 3], f[4, 4] = cp, sp, -sp, cp
    f[3, 5] = -coupling * dt_s * (-sp * vf + cp * vl)
    f[4, 5] = -coupling * dt_s * (-cp * vf - sp * vl)
    return f


def gyro_input_jacobian(
    x: np.ndarray, omega_rad_s: float, dt_s: float, coupling: float = 1.0
) -> np.ndarray:
    """d motion_model / d omega, (7,)."""
    _, _, _, vf, vl, b, _ = x
    dth = (omega_rad_s - b) * dt_s
    cp, sp = np.cos(coupling * dth), np.sin(coupling * dth)
    k = coupling * dt_s
    return np.array([0.0, 0.0, dt_s, k * (-sp * vf + cp * vl), k * (-cp * vf - sp * vl), 0.0, 0.0])


def process_noise(
    x: np.ndarray,
    omega_rad_s: float,
    dt_s: float,
    q_gyro: float,
    q_accel: float,
    q_bias: float,
    coupling: float = 1.0,
) -> np.ndarray:
    """Discrete process noise (7, 7) of one step; ``q_*`` are the squared noise densities
    (rad^2/s, m^2/s^3, rad^2/s^3)."""
    g = gyro_input_jacobian(x, omega_rad_s, dt_s, coupling)
    q = np.outer(g, g) * (q_gyro / dt_s)
    c, s = np.cos(x[IYAW] + x[IMIS]), np.sin(x[IYAW] + x[IMIS])
    rot = np.array([[c, -s], [s, c]])
    q[0:2, 0:2] += np.eye(2) * q_accel * dt_s**3 / 3.0
    q[0:2, 3:5] += rot * q_accel * dt_s**2 / 2.0
    q[3:5, 0:2] += rot.T * q_accel * dt_s**2 / 2.0
    q[3:5, 3:5] += np.eye(2) * q_accel * dt_s
    q[5, 5] += q_bias * dt_s
    return q


@numba.njit(cache=True, fastmath=False)
def _propagate_kernel(
    x, p, dt_s, omega_rad_s, q_gyro, q_accel, q_bias, coupling
):  # pragma: no cover
    """Numba kernel (numpy twin: ``tests/naive_ekf.py``); updates ``x`` (7,) and ``p`` (7, 7)
    in place."""
    f = np.eye(7)
    q = np.zeros((7, 7))
    g = np.zeros(7)
    for k in range(dt_s.shape[0]):
        dt = dt_s[k]
        if dt <= 0.0:
            continue
        w = omega_rad_s[k]
        yaw, vf, vl, b = x[2], x[3], x[4], x[5]
        dth = (w - b) * dt
        c, s = np.cos(yaw + x[6]), np.sin(yaw + x[6])
        cp, sp = np.cos(coupling * dth), np.sin(coupling * dth)
        dvf = coupling * (-sp * vf + cp * vl)  # d vf' / d dtheta
        dvl = coupling * (-cp * vf - sp * vl)
        f[:, :] = 0.0
        for i in range(7):
            f[i, i] = 1.0
        f[0, 2] = dt * (-s * vf - c * vl)
        f[1, 2] = dt * (c * vf - s * vl)
        f[0, 6] = f[0, 2]
        f[1, 6] = f[1, 2]
        f[0, 3] = dt * c
        f[0, 4] = -dt * s
        f[1, 3] = dt * s
        f[1, 4] = dt * c
        f[2, 5] = -dt
        f[3, 3] = cp
        f[3, 4] = sp
        f[4, 3] = -sp
        f[4, 4] = cp
        f[3, 5] = -dt * dvf
        f[4, 5] = -dt * dvl
        g[:] = 0.0
        g[2] = dt
        g[3] = dt * dvf
        g[4] = dt * dvl
        for i in range(7):
            for j in range(7):
                q[i, j] = g[i] * g[j] * (q_gyro / dt)
        qa3 = q_accel * dt**3 / 3.0
        qa2 = q_accel * dt**2 / 2.0
        q[0, 0] += qa3
        q[1, 1] += qa3
        q[0, 3] += c * qa2
        q[0, 4] += -s * qa2
        q[1, 3] += s * qa2
        q[1, 4] += c * qa2
        q[3, 0] += c * qa2
        q[4, 0] += -s * qa2
        q[3, 1] += s * qa2
        q[4, 1] += c * qa2
        q[3, 3] += q_accel * dt
        q[4, 4] += q_accel * dt
        q[5, 5] += q_bias * dt
        x0 = x[0] + dt * (c * vf - s * vl)
        x1 = x[1] + dt * (s * vf + c * vl)
        x[0] = x0
        x[1] = x1
        x[2] = yaw + dth
        x[3] = cp * vf + sp * vl
        x[4] = -sp * vf + cp * vl
        p[:, :] = f @ p @ f.T + q


def propagate_batch(
    x: np.ndarray,
    p: np.ndarray,
    dt_s: np.ndarray,
    omega_rad_s: np.ndarray,
    q_gyro: float,
    q_accel: float,
    q_bias: float,
    coupling: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Propagate (x, P) over a chunk of gyro samples with the numba kernel. Returns new arrays."""
    x = np.array(x, dtype=np.float64).reshape(DIM_X)
    p = np.array(p, dtype=np.float64)
    _propagate_kernel(
        x,
        p,
        np.ascontiguousarray(dt_s, dtype=np.float64),
        np.ascontiguousarray(omega_rad_s, dtype=np.float64),
        float(q_gyro),
        float(q_accel),
        float(q_bias),
        float(coupling),
    )
    return x, p


# -- measurement models ----------------------------------------------------------------------------
_H_VELOCITY = np.zeros((2, DIM_X))
_H_VELOCITY[0, IVF] = 1.0
_H_VELOCITY[1, IVL] = 1.0


def velocity_jacobian(x: np.ndarray) -> np.ndarray:
    """d h / d x of the body-velocity measurement, (2, 7)."""
    return _H_VELOCITY.copy()


def velocity_hx(x: np.ndarray) -> np.ndarray:
    """Predicted body-velocity measurement (2, 1): ``[v_forward, v_left]``."""
    x = np.asarray(x).reshape(DIM_X)
    return np.array([[x[IVF]], [x[IVL]]])


def angle_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a - b`` with every component wrapped to (-pi, pi] (for yaw measurements)."""
    return np.asarray(wrap_angle(np.asarray(a, float) - np.asarray(b, float))).reshape(np.shape(a))


class RadarGyroEkf(ExtendedKalmanFilter):
    """Radar-velocity + gyro EKF producing keyframe-relative odometry (see module docstring).

    ``config``: noise densities, estimator and gate; ``radar_to_body``: the 4x4 extrinsic (radar
    TI frame -> body FLU) used by the ego-velocity estimator.
    """

    def __init__(self, config: OdometryConfig, radar_to_body: np.ndarray):
        super().__init__(dim_x=DIM_X, dim_z=2)
        self.config = config
        self.estimator = RadarVelocityEstimator.from_config(config, radar_to_body)
        self._q_gyro = config.gyro_noise_rad_s_sqrt_hz**2
        self._q_accel = config.accel_noise_m_s2_sqrt_hz**2
        self._q_bias = config.gyro_bias_walk_rad_s2_sqrt_hz**2
        self._coupling = 1.0 if config.velocity_model == "world" else 0.0
        # Static initialisation: gyro mean while the radar says the body is not moving.
        self._static_pending = config.static_init_s > 0
        self._static_sum = 0.0  # integral of gyro z over the static window (rad)
        self._static_sum2 = 0.0  # sum of squared gyro samples
        self._static_n = 0
        self._static_time_s = 0.0
        # per predict_gyro call: (samples, sums, sums of squares) of the rates (z, or x, y, z)
        self._static_blocks: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.static_bias_rad_s: float | None = None  # the bias found, once applied
        self.x = np.zeros((DIM_X, 1))
        self.P = np.diag(
            [0.0, 0.0, 0.0]
            + [config.initial_velocity_sigma_m_s**2] * 2
            + [config.initial_bias_sigma_rad_s**2, config.velocity_misalignment_sigma_rad**2]
        )
        self._anchor = np.zeros(3)  # global pose of the last keyframe (first: the origin)
        self._t_us: int | None = None  # filter time
        self._t_first_radar_us: int | None = None
        self._last_gyro_t_us: int | None = None
        self._last_omega: float | None = None
        self._n_gated_in_row = 0
        self.n_updates = 0
        self.n_gated = 0
        self.n_no_estimate = 0
        self.last_velocity: VelocityMeasurement | None = None
        self.last_mahalanobis2 = float("nan")

    # -- prediction --------------------------------------------------------------------------
    def predict_x(self, u: tuple[float, float] = (0.0, 0.0)) -> None:
        """Non-linear state prediction for one gyro sample ``u = (omega_rad_s, dt_s)``."""
        omega, dt = u
        self.x = motion_model(self.x.reshape(DIM_X), omega, dt, self._coupling).reshape(DIM_X, 1)

    def predict(self, u: tuple[float, float] = (0.0, 0.0)) -> None:
        """One EKF prediction (numpy, the filterpy path): Jacobian and noise at the prior."""
        omega, dt = u
        x0 = self.x.reshape(DIM_X)
        self.F = motion_jacobian(x0, omega, dt, self._coupling)
        self.Q = process_noise(
            x0, omega, dt, self._q_gyro, self._q_accel, self._q_bias, self._coupling
        )
        self.predict_x(u)
        self.P = self.F @ self.P @ self.F.T + self.Q
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()

    def predict_gyro(
        self,
        t_us: np.ndarray,
        gyro_z_rad_s: np.ndarray,
        gyro_xy_rad_s: np.ndarray | None = None,
    ) -> None:
        """Integrate gyro samples (``t_us`` int64 increasing, ``gyro_z_rad_s`` body z, CCW).

        Each sample's rate holds over the interval since the previous sample (the first sample
        ever only sets the clock). Samples not after the filter time only refresh the held rate.
        ``gyro_xy_rad_s`` (n, 2), the body x / y rates, serve only the static initialisation: a
        body at rest does not roll or pitch either (a hovering one does, with every gust).
        """
        t = np.asarray(t_us, dtype=np.int64).reshape(-1)
        w = np.asarray(gyro_z_rad_s, dtype=np.float64).reshape(-1)
        if t.size == 0:
            raise OdometryError("predict_gyro got no gyro samples (the EKF needs gyro z)")
        if t.shape != w.shape:
            raise OdometryError(f"gyro times {t.shape} and rates {w.shape} differ in length")
        bad = np.nonzero(~np.isfinite(w))[0]
        if bad.size:
            raise OdometryError(f"gyro z is NaN/inf at t_us={int(t[bad[0]])} ({bad.size} samples)")
        if np.any(np.diff(t) < 0):
            k = int(np.nonzero(np.diff(t) < 0)[0][0])
            raise OdometryError(f"gyro time goes backwards at t_us={int(t[k + 1])}")
        if self._last_gyro_t_us is not None and t[0] < self._last_gyro_t_us:
            raise OdometryError(
                f"gyro sample at t_us={int(t[0])} is older than the last one "
                f"({self._last_gyro_t_us})"
            )
        if self._t_us is None:
            self._t_us = int(t[0])
        prev = np.concatenate([[self._t_us], t[:-1]])
        prev = np.maximum(prev, self._t_us)
        gaps = (t - prev) * 1e-6
        self._check_gap(float(gaps.max()), int(t[int(np.argmax(gaps))]))
        if self._static_pending:
            rates = w[gaps > 0, None]
            if gyro_xy_rad_s is not None:
                xy = np.asarray(gyro_xy_rad_s, dtype=np.float64)
                if xy.shape != (t.size, 2):
                    raise OdometryError(
                        f"gyro x / y rates {xy.shape} do not match {t.size} samples"
                    )
                if np.all(np.isfinite(xy)):
                    rates = np.concatenate([xy[gaps > 0], rates], axis=1)
            if rates.shape[0]:
                self._static_blocks.append(
                    (rates.shape[0], rates.sum(axis=0), (rates**2).sum(axis=0))
                )
        self._integrate(gaps, w)
        self._t_us = max(self._t_us, int(t[-1]))
        self._last_gyro_t_us = int(t[-1])
        self._last_omega = float(w[-1])

    def _check_gap(self, gap_s: float, at_us: int) -> None:
        if gap_s > self.config.max_gyro_gap_s:
            raise OdometryError(
                f"gyro gap of {gap_s:.3f} s before t_us={at_us} exceeds "
                f"odometry.max_gyro_gap_s={self.config.max_gyro_gap_s}"
            )

    def _integrate(self, dt_s: np.ndarray, omega: np.ndarray) -> None:
        if not np.any(dt_s > 0):
            return
        if self._static_pending:
            pos = dt_s > 0
            self._static_sum += float(np.sum(omega[pos] * dt_s[pos]))
            self._static_sum2 += float(np.sum(omega[pos] ** 2))
            self._static_n += int(pos.sum())
            self._static_time_s += float(np.sum(dt_s[pos]))
        if self.config.batch_predict:
            x, p = propagate_batch(
                self.x,
                self.P,
                dt_s,
                omega,
                self._q_gyro,
                self._q_accel,
                self._q_bias,
                self._coupling,
            )
            self.x, self.P = x.reshape(DIM_X, 1), p
            self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        else:
            for dt, w in zip(dt_s, omega):
                if dt > 0:
                    self.predict((float(w), float(dt)))

    def _advance_to(self, t_us: int) -> None:
        """Predict from the filter time to ``t_us`` holding the last gyro rate."""
        if self._last_omega is None:
            raise OdometryError("no gyro samples before the radar frame (the EKF needs gyro z)")
        if t_us <= self._t_us:
            if t_us < self._t_us:
                log.debug("radar frame %d is %d us behind the filter", t_us, self._t_us - t_us)
            return
        gap = (t_us - self._t_us) * 1e-6
        self._check_gap(gap, t_us)
        self._integrate(np.array([gap]), np.array([self._last_omega]))
        self._t_us = t_us

    # -- radar update ------------------------------------------------------------------------
    def update_radar(self, t_us: int, detections: np.ndarray) -> VelocityMeasurement | None:
        """Estimate the ego-velocity of one radar frame, predict up to ``t_us``, update.

        Returns the measurement used, or None when the frame gave no estimate (empty, sparse,
        too few inliers) or the Mahalanobis gate rejected it (``last_velocity`` keeps the raw
        estimate). A radar frame before any gyro sample is an error only once it is more than
        ``max_gyro_gap_s`` after the first radar frame (the gyro stream may start slightly late).
        """
        t_us = int(t_us)
        if self._last_omega is None:
            if self._t_first_radar_us is None:
                self._t_first_radar_us = t_us
            if (t_us - self._t_first_radar_us) * 1e-6 > self.config.max_gyro_gap_s:
                raise OdometryError(
                    "no gyro samples received: the radar-gyro EKF needs gyro z "
                    f"(radar frames for {(t_us - self._t_first_radar_us) * 1e-6:.2f} s)"
                )
            yaw_rate = 0.0
        else:
            self._advance_to(t_us)
            yaw_rate = self._last_omega - float(self.x[IBIAS, 0])
        m = self.estimator(detections, yaw_rate_rad_s=yaw_rate)
        self.last_velocity = m
        if m is None:
            self.n_no_estimate += 1
            return None
        if self._static_pending:
            self._static_step(m)
        return m if self.update_velocity(m.velocity_body_m_s, m.cov_body) else None

    def _static_step(self, m: VelocityMeasurement) -> None:
        """Static initialisation: while the radar sees no motion, average the gyro; after
        ``static_init_s`` set the bias to that mean (if plausible). Motion first: give up."""
        c = self.config
        # moving: a frame faster than static_speed_m_s *and* inconsistent with zero under the
        # fit's own covariance (its Doppler residuals, without the fusion floor): a sparse,
        # noisy frame of a body at rest is not, a hovering sway of a few cm/s is
        v = np.asarray(m.velocity_body_m_s, dtype=np.float64)
        nees = float(v @ np.linalg.lstsq(m.fit_cov_body, v, rcond=None)[0])
        if float(np.hypot(*v)) > c.static_speed_m_s and nees > c.mahalanobis_gate:
            self._static_pending = False
            log.info("moving before %.2f s of static data: no static bias init", c.static_init_s)
            return
        if self._static_time_s < c.static_init_s:
            return
        self._static_pending = False
        mean = self._static_sum / self._static_time_s
        if abs(mean) > c.static_max_rate_rad_s:
            log.info("static window gyro mean %.4f rad/s: turning, not a bias", mean)
            return
        # A resting gyro shows white noise only: std ~ density * sqrt(rate).
        n = max(self._static_n, 1)
        std = float(np.sqrt(max(self._static_sum2 / n - mean**2, 0.0)))
        expected = c.gyro_noise_rad_s_sqrt_hz * np.sqrt(n / self._static_time_s)
        if std > 3.0 * expected:
            log.info("static window gyro std %.4f > 3 x noise %.4f: moving", std, expected)
            return
        # A resting gyro's rate is steady: its block means scatter as its own white noise says
        # (a slow yaw wander or a gust's roll passes the std test, not this one)
        stat, dof = rate_steadiness_chi2(self._static_blocks)
        if dof and stat > float(chi2.ppf(c.static_steady_quantile, dof)):
            log.info("static window gyro rate unsteady (chi2 %.0f, %d dof): moving", stat, dof)
            return
        var = c.gyro_noise_rad_s_sqrt_hz**2 / self._static_time_s
        var += (c.gyro_bias_walk_rad_s2_sqrt_hz**2) * self._static_time_s
        var = max(var, c.static_residual_bias_sigma_rad_s**2)  # the warm-up drift to come
        self.x[IBIAS, 0] = mean
        self.P[IBIAS, :] = 0.0
        self.P[:, IBIAS] = 0.0
        self.P[IBIAS, IBIAS] = var
        self.static_bias_rad_s = mean
        log.info("static init: gyro z bias %.5f rad/s over %.2f s", mean, self._static_time_s)

    def update_velocity(self, velocity_body_m_s: np.ndarray, cov: np.ndarray) -> bool:
        """EKF update with a body-frame velocity ``[v_forward, v_left]`` (m/s) and covariance
        (2, 2). Returns False when the Mahalanobis gate rejects it (after
        ``max_consecutive_gated`` rejections in a row the measurement is accepted anyway, so the
        filter recovers from a wrong velocity)."""
        r = check_covariance(cov, "radar velocity covariance", OdometryError)
        z = np.asarray(velocity_body_m_s, dtype=np.float64).reshape(2, 1)
        if not np.all(np.isfinite(z)):
            raise OdometryError("radar velocity contains NaN")
        h = velocity_jacobian(self.x)
        y = z - velocity_hx(self.x)
        s = h @ self.P @ h.T + r
        d2 = float((y.T @ np.linalg.solve(s, y)).item())
        self.last_mahalanobis2 = d2
        if d2 > self.config.mahalanobis_gate:
            self._n_gated_in_row += 1
            if self._n_gated_in_row <= self.config.max_consecutive_gated:
                self.n_gated += 1
                log.debug("radar velocity gated: d2=%.1f", d2)
                return False
            log.info("accepting radar velocity after %d gated frames", self._n_gated_in_row - 1)
        self._n_gated_in_row = 0
        self.update(z, velocity_jacobian, velocity_hx, R=r)
        self.P = 0.5 * (self.P + self.P.T)
        self.n_updates += 1
        return True

    # -- outputs -----------------------------------------------------------------------------
    @property
    def t_us(self) -> int | None:
        """Filter time (µs), None before the first sample."""
        return self._t_us

    @property
    def velocity_body_m_s(self) -> np.ndarray:
        """Current body velocity ``[v_forward, v_left]`` (m/s)."""
        return self.x[IVF : IVL + 1, 0].copy()

    @property
    def gyro_bias_rad_s(self) -> float:
        """Current gyro z bias estimate (rad/s)."""
        return float(self.x[IBIAS, 0])

    @property
    def gyro_bias_sigma_rad_s(self) -> float:
        """Current gyro z bias sigma (rad/s), from the filter covariance."""
        return float(np.sqrt(max(self.P[IBIAS, IBIAS], 0.0)))

    @property
    def pose_xyyaw(self) -> np.ndarray:
        """Global pose (3,) = last keyframe's global pose (+) the relative pose (yaw wrapped)."""
        return compose(self._anchor, self.x[0:3, 0])

    def delta_since_keyframe(self, t_us: int | None = None) -> np.ndarray:
        """Pose (3,) since the last keyframe, in its body frame (yaw wrapped); no reset.

        With ``t_us`` the filter is first predicted up to that time (holding the last gyro rate),
        so the delta refers to ``t_us`` rather than to the last gyro sample."""
        if t_us is not None and self._last_omega is not None:
            self._advance_to(int(t_us))
        d = self.x[0:3, 0].copy()
        d[2] = wrap_angle(d[2])
        return d

    def take_keyframe(self, t_us: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Hand out the pose since the last keyframe and its covariance, then re-anchor.

        ``t_us``: predict up to this time first (the keyframe's own time), see
        :meth:`delta_since_keyframe`.

        Returns ``delta_xyyaw`` (3,) in the previous keyframe's body frame and ``cov`` (3, 3) in
        SE(2) local coordinates at the delta (GTSAM Pose2 / g2o EDGE_SE2 convention: the
        translation part expressed in the *new* keyframe's frame). The relative pose and its
        (cross-)covariance are then reset to zero (see the module docstring).
        """
        delta = self.delta_since_keyframe(t_us)
        cov_xy = self.P[0:3, 0:3].copy()
        c, s = np.cos(delta[2]), np.sin(delta[2])
        j = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        cov = j @ cov_xy @ j.T
        cov = 0.5 * (cov + cov.T) + np.eye(3) * _COV_FLOOR
        if not np.all(np.isfinite(cov)) or np.linalg.eigvalsh(cov).min() <= 0:
            raise OdometryError("EKF keyframe covariance is not positive definite")
        self._anchor = compose(self._anchor, delta)
        self.x[0:3, 0] = 0.0
        self.P[0:3, :] = 0.0
        self.P[:, 0:3] = 0.0
        return delta, cov


__all__ = [
    "DIM_X",
    "OdometryError",
    "RadarGyroEkf",
    "angle_residual",
    "check_covariance",
    "compose",
    "gyro_input_jacobian",
    "motion_jacobian",
    "motion_model",
    "process_noise",
    "propagate_batch",
    "velocity_hx",
    "velocity_jacobian",
]
