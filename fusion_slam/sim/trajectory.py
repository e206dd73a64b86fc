"""Drone flight paths: smooth routes through the aisles with a speed profile, sway and hover.

A :class:`Trajectory` is a cubic spline through knots (default 100 Hz) of the body pose in the
world frame (x, y, z in metres; yaw CCW from +x, unwrapped; roll and pitch, Z-Y-X Euler angles of
the FLU body); :meth:`Trajectory.evaluate` gives positions, velocities, accelerations, attitude and
Euler rates at any time. The drone faces its direction of travel (plus a small yaw jitter), sways
sideways a few centimetres and wanders slowly in altitude.

Attitude (:func:`with_attitude`): a quadrotor points its thrust along ``a + k v + g z`` (world
acceleration, linear rotor drag ``k``, gravity), so it pitches nose-down to accelerate or to
cruise against drag and rolls into turns; the attitude loop follows with a lag. Gusts (downwash
reflected by the racks, air handling) add a random tilt the position loop then corrects, and a
constant hover trim (thrust axis vs IMU) adds a fixed tilt. The ground truth stays planar
(x, y, yaw); the radar and the IMU see the full attitude, the camera renderer keeps the camera
level (it casts one ray per pixel column, so it cannot roll).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d

from fusion_slam.sim.config import SimConfigError, TrajectoryConfig
from fusion_slam.sim.world import World
from fusion_slam.types import wrap_angle

log = logging.getLogger(__name__)

_DS_M = 0.05  # arc-length resolution of the planned path
MIN_CLEARANCE_M = 0.6
GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class TrajectoryState:
    """Body state at times ``t_s`` (n,): world-frame position, velocity, acceleration (m, m/s,
    m/s^2), yaw (rad, wrapped to (-pi, pi]) and yaw rate (rad/s, CCW), roll and pitch (rad,
    Z-Y-X Euler angles: positive pitch = nose down, positive roll = right side down) and their
    rates. The body frame is FLU (x forward, y left, z up)."""

    t_s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    vz: np.ndarray
    yaw_rate: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    az: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    roll_rate: np.ndarray
    pitch_rate: np.ndarray

    def rotation(self) -> np.ndarray:
        """Body -> world rotations (n, 3, 3), ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
        return euler_to_matrix(self.roll, self.pitch, self.yaw)

    def body_rates(self) -> np.ndarray:
        """Angular velocity (n, 3) in the body frame (rad/s, what a gyro measures): from the
        Euler rates, ``p = droll - dyaw sin(pitch)``, ``q = dpitch cos(roll) + dyaw cos(pitch)
        sin(roll)``, ``r = dyaw cos(pitch) cos(roll) - dpitch sin(roll)``."""
        cr, sr = np.cos(self.roll), np.sin(self.roll)
        cp, sp = np.cos(self.pitch), np.sin(self.pitch)
        w, dr, dp = self.yaw_rate, self.roll_rate, self.pitch_rate
        return np.stack([dr - w * sp, dp * cr + w * cp * sr, w * cp * cr - dp * sr], axis=1)

    def _to_body(self, vx: np.ndarray, vy: np.ndarray, vz: np.ndarray) -> np.ndarray:
        if not (self.roll.any() or self.pitch.any()):  # level: a yaw rotation only
            c, s = np.cos(self.yaw), np.sin(self.yaw)
            return np.stack([c * vx + s * vy, -s * vx + c * vy, vz], axis=1)
        return np.einsum("nji,nj->ni", self.rotation(), np.stack([vx, vy, vz], axis=1))

    def body_velocity(self) -> np.ndarray:
        """Velocity (n, 3) in the body frame (FLU: forward, left, up)."""
        return self._to_body(self.vx, self.vy, self.vz)

    def body_acceleration(self) -> np.ndarray:
        """Acceleration (n, 3) of the body origin, expressed in the body frame (FLU)."""
        return self._to_body(self.ax, self.ay, self.az)

    def specific_force(self) -> np.ndarray:
        """What an accelerometer at the body origin measures (n, 3): ``R^T (a + g z)``."""
        return self._to_body(self.ax, self.ay, self.az + GRAVITY_M_S2)


def euler_to_matrix(roll, pitch, yaw) -> np.ndarray:
    """Rotations (n, 3, 3) ``Rz(yaw) Ry(pitch) Rx(roll)`` of arrays of Z-Y-X Euler angles."""
    roll, pitch, yaw = (np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (roll, pitch, yaw))
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    r = np.empty(np.broadcast(roll, pitch, yaw).shape + (3, 3))
    r[..., 0, 0] = cy * cp
    r[..., 0, 1] = cy * sp * sr - sy * cr
    r[..., 0, 2] = cy * sp * cr + sy * sr
    r[..., 1, 0] = sy * cp
    r[..., 1, 1] = sy * sp * sr + cy * cr
    r[..., 1, 2] = sy * sp * cr - cy * sr
    r[..., 2, 0] = -sp
    r[..., 2, 1] = cp * sr
    r[..., 2, 2] = cp * cr
    return r


class Trajectory:
    """Cubic-spline trajectory through pose knots ``t_s`` (sorted, from 0), x, y, z, yaw and
    optionally roll, pitch (level when omitted). ``knots`` (n, 6): x, y, z, yaw, roll, pitch."""

    def __init__(
        self,
        t_s: np.ndarray,
        x: np.ndarray,
        y: np.ndarray,
        z: np.ndarray,
        yaw: np.ndarray,
        roll: np.ndarray | None = None,
        pitch: np.ndarray | None = None,
    ):
        t_s = np.asarray(t_s, dtype=np.float64)
        if t_s.size < 4 or np.any(np.diff(t_s) <= 0):
            raise SimConfigError("trajectory: needs at least 4 strictly increasing timestamps")
        self.t_s = t_s
        zero = np.zeros(t_s.size)
        self.knots = np.stack(
            [
                x,
                y,
                z,
                np.unwrap(np.asarray(yaw, dtype=np.float64)),
                zero if roll is None else roll,
                zero if pitch is None else pitch,
            ],
            axis=1,
        )
        self.level = roll is None and pitch is None
        if not np.all(np.isfinite(self.knots)):
            raise SimConfigError("trajectory: positions or yaw are not finite")
        self._spline = CubicSpline(t_s, self.knots, axis=0, bc_type="natural")
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def evaluate(self, t_s: np.ndarray | float) -> TrajectoryState:
        """State at ``t_s`` (clamped to the trajectory's time span)."""
        t = np.clip(np.atleast_1d(np.asarray(t_s, dtype=np.float64)), self.t_s[0], self.t_s[-1])
        p, v, a = self._spline(t), self._d1(t), self._d2(t)
        if self.level:  # exactly zero (the spline of zeros is zero anyway)
            p[:, 4:], v[:, 4:] = 0.0, 0.0
        return TrajectoryState(
            t_s=t,
            x=p[:, 0],
            y=p[:, 1],
            z=p[:, 2],
            yaw=np.asarray(wrap_angle(p[:, 3])),
            vx=v[:, 0],
            vy=v[:, 1],
            vz=v[:, 2],
            yaw_rate=v[:, 3],
            ax=a[:, 0],
            ay=a[:, 1],
            az=a[:, 2],
            roll=p[:, 4],
            pitch=p[:, 5],
            roll_rate=v[:, 4],
            pitch_rate=v[:, 5],
        )

    def truncated(self, duration_s: float) -> Trajectory:
        """The first ``duration_s`` seconds (the whole trajectory if it is shorter)."""
        if duration_s >= self.duration_s:
            return self
        step = float(np.median(np.diff(self.t_s)))
        t = np.arange(0.0, duration_s + 0.5 * step, step)
        t = t[t <= duration_s]
        if t[-1] < duration_s:
            t = np.append(t, duration_s)
        p = self._spline(t)
        if self.level:
            return Trajectory(t, p[:, 0], p[:, 1], p[:, 2], p[:, 3])
        return Trajectory(t, p[:, 0], p[:, 1], p[:, 2], p[:, 3], p[:, 4], p[:, 5])

    def positions(self) -> np.ndarray:
        """Knot positions (n, 2)."""
        return self.knots[:, :2].copy()


# -- routes ------------------------------------------------------------------------------------
def _loop(world: World, laps: int) -> list[tuple[float, float]]:
    ax, ay = world.aisle_x, world.aisle_y
    west, east, south, north = ax[0], ax[1], ay[0], ay[-1]
    start = ((west + east) / 2, south)
    pts = [start]
    for _ in range(laps):
        pts += [(east, south), (east, north), (west, north), (west, south)]
    pts.append(start)
    return pts


def _tour(world: World) -> list[tuple[float, float]]:
    ax, ay = world.aisle_x, world.aisle_y
    n_blocks, last = len(ax) - 1, len(ay) - 1
    node = lambda i, j: (float(ax[i]), float(ay[j]))  # noqa: E731
    pts = [((ax[0] + ax[1]) / 2, ay[0]), node(1, 0)]
    side, j = 1, 0
    for k in range(n_blocks):
        order = list(range(last + 1)) if k % 2 == 0 else list(range(last, -1, -1))
        if k == 0:
            order = order[1:]
        elif side != k:  # we ended on the west side of block k-1: cross it again
            pts.append(node(k, j))
            side = k
        for j in order:
            pts.append(node(side, j))
            side = k + 1 if side == k else k
            pts.append(node(side, j))
        if side == k and k + 1 < n_blocks:
            pts.append(node(k + 1, j))
            side = k + 1
    # revisits: the middle aisle end to end, the south-west aisle, the first cross-aisle and
    # the north-west aisle
    mid = last // 2
    pts += [node(side, mid), node(0, mid), node(0, 0), node(1, 0), node(1, last), node(0, last)]
    return _dedupe(pts)


def tour_waypoints(world: World) -> list[tuple[float, float]]:
    """Corner points of the aisle tour (seq2's route) over ``world``'s lanes."""
    return _tour(world)


def _dedupe(pts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out = [pts[0]]
    for p in pts[1:]:
        if np.hypot(p[0] - out[-1][0], p[1] - out[-1][1]) > 1e-6:
            out.append(p)
    return out


def route_waypoints(world: World, route: str, laps: int = 2) -> np.ndarray:
    """Corner points (n, 2) of a preset route along the aisle centre lines of ``world``."""
    if world.aisle_x.size < 2 or world.aisle_y.size < 2:
        raise SimConfigError(f"trajectory.route '{route}' needs a warehouse world with aisles")
    if route == "seq1":
        pts = _loop(world, laps)
    elif route == "seq2":
        pts = _tour(world)
    elif route == "seq3":
        pts = _loop(world, laps) + _tour(world)[1:]
    else:
        raise SimConfigError(f"trajectory.route '{route}' is not a preset route")
    return np.asarray(_dedupe(pts), dtype=np.float64)


# -- planning ----------------------------------------------------------------------------------
def _densify(waypoints: np.ndarray, ds: float) -> np.ndarray:
    out = [waypoints[:1]]
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / ds)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out)


def _resample_by_arc_length(pts: np.ndarray, ds: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    grid = np.arange(0.0, s[-1], ds)
    return np.stack([np.interp(grid, s, pts[:, 0]), np.interp(grid, s, pts[:, 1])], axis=1)


def smooth_noise(rng: np.random.Generator, n: int, correlation: float) -> np.ndarray:
    """Zero-mean, unit-std Gaussian-filtered noise of ``n`` samples, correlation in samples."""
    pad = int(4 * correlation) + 1
    x = gaussian_filter1d(rng.standard_normal(n + 2 * pad), max(correlation, 0.5))[pad : pad + n]
    return x / max(float(x.std()), 1e-12)


def _speed_profile(
    kappa: np.ndarray, cfg: TrajectoryConfig, rng: np.random.Generator
) -> np.ndarray:
    n = kappa.size
    cruise = 0.5 + 0.5 * np.tanh(smooth_noise(rng, n, 8.0 / _DS_M))
    v = cfg.speed_min_m_s + (cfg.speed_max_m_s - cfg.speed_min_m_s) * cruise
    k = np.maximum(np.abs(kappa), 1e-6)
    turn = np.minimum(np.sqrt(cfg.max_lateral_accel_m_s2 / k), cfg.max_yaw_rate_rad_s / k)
    v = np.minimum(v, np.maximum(turn, cfg.min_turn_speed_m_s))
    v = np.minimum(v, cfg.max_yaw_rate_rad_s / k)  # the yaw-rate limit is hard
    v[0] = v[-1] = 0.0
    a2 = 2.0 * cfg.max_accel_m_s2 * _DS_M
    for i in range(1, n):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + a2))
    for i in range(n - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + a2))
    return v


def plan_trajectory(
    waypoints: np.ndarray, cfg: TrajectoryConfig, rng: np.random.Generator
) -> Trajectory:
    """Smooth flight through ``waypoints`` (n, 2): corners rounded by Gaussian smoothing, speed
    limited by lateral acceleration, yaw rate and acceleration, hover at both ends, lateral and
    vertical sway, yaw jitter."""
    dense = _densify(np.asarray(waypoints, dtype=np.float64), _DS_M)
    sigma = cfg.corner_smoothing_m / _DS_M
    if np.allclose(dense[0], dense[-1]):  # a closed loop (seq1) stays closed: smooth it round
        path = gaussian_filter1d(dense[:-1], sigma, axis=0, mode="wrap")
        path = np.vstack([path, path[:1]])
    else:  # (end points would move ~0.4 sigma inwards along the path)
        path = gaussian_filter1d(dense, sigma, axis=0, mode="nearest")
    path = _resample_by_arc_length(path, _DS_M)
    d = np.gradient(path, axis=0)
    heading = gaussian_filter1d(np.unwrap(np.arctan2(d[:, 1], d[:, 0])), 2.0, mode="nearest")
    kappa = np.gradient(heading) / _DS_M
    v = _speed_profile(kappa, cfg, rng)
    dt = _DS_M / np.maximum(0.5 * (v[1:] + v[:-1]), 1e-3)
    t_path = np.concatenate([[0.0], np.cumsum(dt)])
    s_path = np.arange(path.shape[0]) * _DS_M
    step = 1.0 / cfg.sample_rate_hz
    t_move = np.arange(0.0, t_path[-1], step)
    s = np.interp(t_move, t_path, s_path)
    hover = np.arange(0.0, cfg.hover_s, step)
    s = np.concatenate([np.zeros(hover.size), s, np.full(hover.size + 1, s_path[-1])])
    t = np.arange(s.size) * step
    x = np.interp(s, s_path, path[:, 0])
    y = np.interp(s, s_path, path[:, 1])
    yaw = np.interp(s, s_path, heading)
    yaw = gaussian_filter1d(yaw, 0.2 * cfg.sample_rate_hz, mode="nearest")
    rate = cfg.sample_rate_hz
    # sway: smooth noise of std ~ sway_amplitude_m, softly limited to twice that
    lateral = 2 * cfg.sway_amplitude_m * np.tanh(0.5 * smooth_noise(rng, t.size, 0.8 * rate))
    along = 0.8 * cfg.sway_amplitude_m * np.tanh(0.5 * smooth_noise(rng, t.size, 1.0 * rate))
    x = x + along * np.cos(yaw) - lateral * np.sin(yaw)
    y = y + along * np.sin(yaw) + lateral * np.cos(yaw)
    yaw = yaw + np.deg2rad(cfg.yaw_jitter_deg) * smooth_noise(rng, t.size, 0.6 * rate)
    z = altitude_profile(cfg, rng, t.size)
    traj = Trajectory(t, x, y, z, yaw)
    log.info("trajectory: %.1f m in %.1f s", s_path[-1], traj.duration_s)
    return traj


def altitude_profile(cfg: TrajectoryConfig, rng: np.random.Generator, n: int) -> np.ndarray:
    """Altitude (n,) at the knot rate: ``altitude_m`` + fast sway + a slow wander softly limited
    to 2.5 x ``altitude_wander_m``."""
    rate = cfg.sample_rate_hz
    z = cfg.altitude_m + cfg.altitude_sway_m * smooth_noise(rng, n, 1.5 * rate)
    if cfg.altitude_wander_m > 0:
        wander = smooth_noise(rng, n, cfg.altitude_wander_s * rate)
        z = z + 2.5 * cfg.altitude_wander_m * np.tanh(wander / 2.5)
    return z


def with_attitude(traj: Trajectory, cfg: TrajectoryConfig, rng: np.random.Generator) -> Trajectory:
    """``traj`` with the roll and pitch of a quadrotor flying it (see the module docstring);
    ``traj`` itself when ``cfg`` asks for level flight."""
    if not cfg.tilt_from_acceleration and cfg.gust_tilt_deg == 0 and cfg.trim_tilt_deg == 0:
        return traj
    t = traj.t_s
    n = t.size
    step = float(np.median(np.diff(t)))
    st = traj.evaluate(t)
    yaw = traj.knots[:, 3]
    roll, pitch = np.zeros(n), np.zeros(n)
    if cfg.tilt_from_acceleration:
        # thrust per unit mass; the spline's acceleration is smoothed by the attitude loop lag
        acc = np.stack([st.ax, st.ay, st.az], axis=1)
        acc = gaussian_filter1d(acc, max(cfg.tilt_lag_s / step, 0.5), axis=0, mode="nearest")
        k = cfg.rotor_drag_1_s
        tx, ty = acc[:, 0] + k * st.vx, acc[:, 1] + k * st.vy
        tz = acc[:, 2] + k * st.vz + GRAVITY_M_S2
        c, s = np.cos(yaw), np.sin(yaw)
        fwd, left = c * tx + s * ty, -s * tx + c * ty
        # R e_z = Rz(yaw) (cos(roll) sin(pitch), -sin(roll), cos(roll) cos(pitch)) ~ thrust
        pitch = np.arctan2(fwd, tz)
        roll = np.arctan2(-left, np.hypot(fwd, tz))
    trim = np.deg2rad(cfg.trim_tilt_deg) * rng.standard_normal(2)
    corr = cfg.gust_correlation_s / step
    gust = np.deg2rad(cfg.gust_tilt_deg)
    roll = roll + trim[0] + gust * smooth_noise(rng, n, corr)
    pitch = pitch + trim[1] + gust * smooth_noise(rng, n, corr)
    k = traj.knots
    return Trajectory(t, k[:, 0], k[:, 1], k[:, 2], k[:, 3], roll, pitch)


def with_rest(traj: Trajectory, rest_s: float) -> Trajectory:
    """``traj`` delayed by ``rest_s`` seconds at rest at its first pose (the platform on its
    landing gear or held still before the flight: no motion, attitude constant); ``traj``
    itself when ``rest_s`` is 0."""
    if rest_s <= 0:
        return traj
    step = float(np.median(np.diff(traj.t_s)))
    n = max(int(round(rest_s / step)), 1)
    t = np.concatenate([np.arange(n) * step, traj.t_s + n * step])
    k = np.vstack([np.repeat(traj.knots[:1], n, axis=0), traj.knots])
    if traj.level:
        return Trajectory(t, k[:, 0], k[:, 1], k[:, 2], k[:, 3])
    return Trajectory(t, k[:, 0], k[:, 1], k[:, 2], k[:, 3], k[:, 4], k[:, 5])


def check_clearance(
    traj: Trajectory, world: World, min_clearance_m: float = MIN_CLEARANCE_M
) -> float:
    """Raise :class:`SimConfigError` if the path comes closer than ``min_clearance_m`` to an
    obstacle; return the smallest clearance (m)."""
    clearance = float(world.clearance_m(traj.positions()).min())
    if clearance < min_clearance_m:
        raise SimConfigError(
            f"trajectory passes {clearance:.2f} m from an obstacle (minimum {min_clearance_m} m):"
            " check world.racks_m / world.pillars_m or the route"
        )
    return clearance
