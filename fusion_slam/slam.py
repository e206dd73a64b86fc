"""The SLAM algorithm: one step function over time-ordered sensor chunks, with state and no I/O.

Per chunk (:class:`fusion_slam.types.SensorChunk`):

1. the front-end turns events and radar frames into place codes at 10 Hz;
2. gyro samples drive the EKF prediction, radar frames its velocity update, in time order;
3. radar detections are moved into the body frame and collected for the next keyframe;
4. at every code sample the back-end decides whether the motion since the last keyframe makes
   a new node; a new node gets its odometry delta, covariance, code and radar points;
5. the node's code is matched against past nodes' codes (loop-closure *proposals*, the
   front-end's only output to the back-end), which the back-end verifies or rejects;
6. the obstacle map re-projects the nodes the back-end moved.

The state is inspectable between steps (``node_poses``, ``odometry``, ``closure_log``); the
pipeline (``fusion_slam.pipeline``) handles reading, progress and outputs. Every step also hands
out what it logged (:class:`StepResult`: dense odometry poses, verdicts, re-use rows). With
``keep_history=False`` the algorithm keeps none of these logs, so that its memory does not grow
with the flight time: the pipeline streams them to disk.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from fusion_slam import FusionSlamError
from fusion_slam.arguments import require_bool, require_instance, require_int
from fusion_slam.buffers import grown
from fusion_slam.config import BackendKind, Modality, ProposerKind, SlamConfig
from fusion_slam.frontends.windows import body_points_xy
from fusion_slam.graph.backend import Backend
from fusion_slam.graph.loop_verify import transform_points
from fusion_slam.types import (
    PLACE_REUSE_DTYPE,
    POSE2_DTYPE,
    ClosureDecision,
    Keyframe,
    SensorChunk,
    SequenceMeta,
)

log = logging.getLogger(__name__)


class SlamError(FusionSlamError):
    """The sequence cannot be processed with the requested configuration."""


def make_backend(config: SlamConfig) -> Backend:
    """The back-end named by ``config.backend``, built from its own config section."""
    if config.backend is BackendKind.GTSAM:
        from fusion_slam.graph.pose_graph import GtsamBackend

        return GtsamBackend(config.graph)
    from fusion_slam.graph.ratslam.backend import RatSlamBackend

    if config.modality.is_frame_based:
        from fusion_slam.frontends.rgb_frontend import ratslam_view_options

        return RatSlamBackend(
            config.ratslam, **ratslam_view_options(config.modality, config.baselines)
        )
    if config.modality is Modality.LATENT:
        return RatSlamBackend(config.ratslam, theta=config.baselines.theta_latent)
    snn = config.proposer.kind is ProposerKind.SNN
    theta = config.frontend.theta(config.modality) if snn else config.proposer.theta
    return RatSlamBackend(config.ratslam, theta=theta)


def _make_frontend_and_proposer(config: SlamConfig, meta: SequenceMeta, radar_period_us: int):
    """(front-end, proposer) of the modality: SNN codes, gray frames for rgb / orb, or the
    baseline descriptor of ``config.proposer.kind``."""
    fc = config.frontend
    if config.proposer.kind is not ProposerKind.SNN:
        if config.modality.is_frame_based or config.modality is Modality.LATENT:
            raise SlamError(
                f"proposer.kind '{config.proposer.kind}' needs modality fusion/dvs/radar"
            )
        from fusion_slam.frontends.baselines import make_baseline

        return make_baseline(
            config.proposer,
            fc,
            config.modality,
            sensor_width=meta.sensor_width,
            sensor_height=meta.sensor_height,
            radar_frame_period_us=radar_period_us,
            radar_to_body=np.asarray(meta.radar_to_body, dtype=np.float64),
        )
    if config.modality.is_frame_based:
        from fusion_slam.frontends.rgb_frontend import GrayFrameSampler, make_rgb_proposer

        proposer = make_rgb_proposer(
            config.modality, config.baselines, fc.exclude_recent_s, fc.top_k
        )
        return GrayFrameSampler(fc.code_rate_hz), proposer
    if config.modality is Modality.LATENT:
        from fusion_slam.frontends.latent import make_latent_frontend_and_proposer

        b = config.baselines
        return make_latent_frontend_and_proposer(
            b.latent_weights,
            fc.code_rate_hz,
            b.theta_latent,
            fc.exclude_recent_s,
            fc.top_k,
            fc.sequence_length,
            fc.sequence_slopes,
        )
    from fusion_slam.frontends.frontend import make_frontend
    from fusion_slam.frontends.proposals import LoopProposer

    frontend = make_frontend(
        fc, config.modality, meta.sensor_width, meta.sensor_height, radar_period_us
    )
    common = {
        "theta": fc.theta(config.modality),
        "exclude_recent_s": fc.exclude_recent_s,
        "top_k": fc.top_k,
        "sequence_length": fc.sequence_length,
        "sequence_slopes": fc.sequence_slopes,
    }
    if fc.reencode_drift > 0:
        from fusion_slam.frontends.proposals import ReencodingProposer

        proposer = ReencodingProposer(encoder=frontend, reencode_drift=fc.reencode_drift, **common)
    else:
        proposer = LoopProposer(**common)
    return frontend, proposer


def check_streams(config: SlamConfig, meta: SequenceMeta, counts: dict[str, int]) -> None:
    """Raise :class:`SlamError` naming the first stream the run needs but the sequence lacks."""
    needs = ("gyro",) + Modality(config.modality).streams
    names = {
        "gyro": "gyro (IMU)",
        "events": "DVS events",
        "radar": "radar frames",
        "frames": "gray camera frames",
    }
    for stream in needs:
        if counts.get(stream, 0) == 0:
            raise SlamError(
                f"modality '{config.modality}' needs {names[stream]}, but the sequence has none"
            )
    if "radar" in needs and counts.get("radar_detections", 1) == 0:
        raise SlamError(
            f"every one of the sequence's {counts['radar']} radar frames is empty: no radar "
            "velocity, map or place codes"
        )
    if "events" in needs and (meta.sensor_width <= 0 or meta.sensor_height <= 0):
        raise SlamError("the sequence has events but no sensor size")


def _inverse_transform_points(points_xy: np.ndarray, pose_xyyaw: np.ndarray) -> np.ndarray:
    """Points in the parent frame -> the frame at ``pose_xyyaw``."""
    c, s = np.cos(pose_xyyaw[2]), np.sin(pose_xyyaw[2])
    rot = np.array([[c, -s], [s, c]])
    return (points_xy - pose_xyyaw[:2]) @ rot


def _no_rows(dtype: np.dtype) -> np.ndarray:
    return np.zeros(0, dtype=dtype)


@dataclass
class StepResult:
    """What one step added: new node ids, the verdicts on proposals made in this step, the dense
    EKF poses of its radar frames (:data:`POSE2_DTYPE`) and the keyframes it registered to old
    places (:data:`PLACE_REUSE_DTYPE`; gtsam back-end)."""

    new_nodes: list[int] = field(default_factory=list)
    decisions: list[ClosureDecision] = field(default_factory=list)
    odometry: np.ndarray = field(default_factory=lambda: _no_rows(POSE2_DTYPE))
    reuses: np.ndarray = field(default_factory=lambda: _no_rows(PLACE_REUSE_DTYPE))


class Slam:
    """DVS + radar + gyro SLAM: front-end codes, EKF odometry, a back-end and the obstacle map."""

    def __init__(
        self,
        config: SlamConfig,
        meta: SequenceMeta,
        radar_frame_period_us: int,
        keep_history: bool = True,
    ):
        from fusion_slam.graph.ekf import RadarGyroEkf
        from fusion_slam.graph.obstacle_map import ObstacleMap

        require_instance("config", config, SlamConfig)
        require_instance("meta", meta, SequenceMeta)
        require_int("radar_frame_period_us", radar_frame_period_us)
        require_bool("keep_history", keep_history)
        self.config = config
        self.meta = meta
        self.radar_to_body = np.asarray(meta.radar_to_body, dtype=np.float64)
        self.frontend, self.proposer = _make_frontend_and_proposer(
            config, meta, radar_frame_period_us
        )
        self._view = None
        if config.modality.is_frame_based:
            from functools import partial

            from fusion_slam.frontends.rgb_frontend import backend_view

            self._view = partial(backend_view, config.modality)
        self.ekf = RadarGyroEkf(config.odometry, self.radar_to_body)
        self.backend = make_backend(config)
        self.obstacle_map = ObstacleMap.from_config(config.graph.map)
        self._pending_points: list[np.ndarray] = []  # in the last keyframe's frame
        self._pending_meta: list[tuple[int, np.ndarray]] = []  # (t_us, Doppler m/s) per frame
        self.keep_history = bool(keep_history)
        self._odometry = np.zeros(4096 if keep_history else 0, dtype=POSE2_DTYPE)  # dense EKF
        self._n_odometry = 0
        self._step_odometry: list[tuple] = []
        self._n_decisions = 0
        self._n_reuses = 0
        self._has_keyframe = False
        self.n_radar_updates = 0
        self.n_radar_rejected = 0
        self.backend_time_s = 0.0  # wall time spent inside the back-end (optimisation)

    # -- the step function -----------------------------------------------------------------------
    def step(self, chunk: SensorChunk) -> StepResult:
        """Process every measurement of ``chunk`` in time order."""
        codes = self.frontend.process(chunk)
        gyro_t = chunk.imu.t_us
        gyro_z = chunk.imu.gyro_rad_s[:, 2] if len(chunk.imu) else np.zeros(0)
        gyro_xy = chunk.imu.gyro_rad_s[:, :2] if len(chunk.imu) else np.zeros((0, 2))
        # A code stamped t closes the window ending at t, and may arrive with the chunk before
        # the radar frame stamped t: codes go first at equal times, whatever the chunking.
        timeline = [(c.t_us, 0, c) for c in codes] + [(f.t_us, 1, f) for f in chunk.radar_frames]
        timeline.sort(key=lambda item: (item[0], item[1]))
        result = StepResult()
        self._step_odometry = []
        g0 = 0
        for t_us, kind, item in timeline:
            g1 = int(np.searchsorted(gyro_t, t_us, side="left"))
            if g1 > g0:
                self.ekf.predict_gyro(gyro_t[g0:g1], gyro_z[g0:g1], gyro_xy[g0:g1])
                g0 = g1
            if kind == 1:
                self._radar_frame(t_us, item.detections)
            else:
                self._code_sample(t_us, item.code, result, item.window)
        if g0 < gyro_t.size:
            self.ekf.predict_gyro(gyro_t[g0:], gyro_z[g0:], gyro_xy[g0:])
        if self._step_odometry:
            result.odometry = np.array(self._step_odometry, dtype=POSE2_DTYPE)
        return result

    def _radar_frame(self, t_us: int, detections: np.ndarray) -> None:
        measurement = self.ekf.update_radar(t_us, detections)
        self.n_radar_updates += 1
        if measurement is None:
            self.n_radar_rejected += 1
        row = (t_us, *(float(v) for v in self.ekf.pose_xyyaw))
        self._step_odometry.append(row)
        if self.keep_history:
            self._odometry = grown(self._odometry, self._n_odometry + 1)
            self._odometry[self._n_odometry] = row
            self._n_odometry += 1
        points = body_points_xy(detections, self.radar_to_body)
        if points.shape[0] and self._has_keyframe:
            delta = np.asarray(self.ekf.delta_since_keyframe(), dtype=np.float64)
            self._pending_points.append(transform_points(points, delta))
            self._pending_meta.append((t_us, detections["doppler_m_s"]))

    def _code_sample(
        self, t_us: int, code: np.ndarray, result: StepResult, window: object = None
    ) -> None:
        if self._has_keyframe:
            delta_now = np.asarray(self.ekf.delta_since_keyframe(t_us), dtype=np.float64)
            if not self.backend.wants_keyframe(delta_now):
                return
        delta, cov = self.ekf.take_keyframe(t_us)
        delta = np.asarray(delta, dtype=np.float64)
        pending = np.concatenate(self._pending_points) if self._pending_points else np.zeros((0, 2))
        points = _inverse_transform_points(pending, delta) if pending.size else pending
        self._pending_points = []
        t_pts = np.concatenate(
            [np.zeros(0, np.int64)] + [np.full(d.size, t) for t, d in self._pending_meta]
        )
        doppler = np.concatenate([np.zeros(0, np.float32)] + [d for _, d in self._pending_meta])
        self._pending_meta = []
        started = time.perf_counter()
        view = code if self._view is None else self._view(code)
        bias_sigma = self.ekf.gyro_bias_sigma_rad_s
        node = self.backend.add_keyframe(
            Keyframe(t_us, delta, np.asarray(cov), view, points, gyro_bias_sigma_rad_s=bias_sigma)
        )
        self._has_keyframe = True
        result.new_nodes.append(node)
        reused = not self.backend.keeps_keyframe(node)  # a re-used place: mapped already
        keep = slice(0, 0) if reused else slice(None)
        self.obstacle_map.add_node(node, points[keep], t_us=t_pts[keep], doppler_m_s=doppler[keep])
        extra = {} if window is None else {"window": window}  # the re-encoding proposer's
        if self.backend.uses_proposals:
            # a re-used keyframe still proposes (its place may meet another aisle's heading)
            # (also without proposals: the back-end may propose nearby places itself)
            proposals = self.proposer.add(node, t_us, code, store=not reused, **extra)
            self.backend.add_proposals(proposals)
        elif not self.config.modality.is_frame_based:
            # RatSLAM matches views itself; keep the codes for the plots
            self.proposer.add(node, t_us, code, propose=False, **extra)
        self.backend_time_s += time.perf_counter() - started
        self._hand_off(result)
        self._reproject()

    def _hand_off(self, result: StepResult) -> None:
        """Move the back-end's new verdicts and re-use rows into ``result`` (and, without
        ``keep_history``, out of the back-end)."""
        decisions = self.backend.closure_log(self._n_decisions)
        result.decisions.extend(decisions)
        self._n_decisions += len(decisions)
        rows = self.backend.place_reuses(self._n_reuses)
        if rows.size:
            result.reuses = np.concatenate([result.reuses, rows])
            self._n_reuses += rows.size
            if not self.keep_history:
                self.backend.forget_place_reuses(self._n_reuses)
        if not self.keep_history:
            self.backend.forget_log(self._n_decisions)

    def _reproject(self) -> None:
        poses = self.backend.node_poses()
        if poses.shape[0]:
            self.obstacle_map.update_poses(np.arange(poses.shape[0]), poses)

    def finish(self) -> StepResult:
        """Final optimisation and map re-projection; returns what it logged (if anything)."""
        started = time.perf_counter()
        self.backend.finish()
        self.backend_time_s += time.perf_counter() - started
        result = StepResult()
        self._hand_off(result)
        self._reproject()
        return result

    # -- state -------------------------------------------------------------------------------
    def node_trajectory(self) -> np.ndarray:
        """Back-end node poses as :data:`POSE2_DTYPE` (the SLAM estimate)."""
        poses = self.backend.node_poses()
        out = np.zeros(poses.shape[0], dtype=POSE2_DTYPE)
        out["t_us"] = self.backend.node_times_us()
        out["x_m"], out["y_m"], out["yaw_rad"] = poses[:, 0], poses[:, 1], poses[:, 2]
        return out

    def odometry_trajectory(self) -> np.ndarray:
        """Dense EKF (odometry-only) poses at every radar frame, :data:`POSE2_DTYPE`."""
        self._check_history("odometry_trajectory")
        return self._odometry[: self._n_odometry].copy()

    def closure_log(self) -> list[ClosureDecision]:
        """Every proposal with its verdict."""
        self._check_history("closure_log")
        return self.backend.closure_log()

    def _check_history(self, what: str) -> None:
        if not self.keep_history:
            raise SlamError(
                f"{what}: this Slam hands its logs out with every step (keep_history=False)"
            )
