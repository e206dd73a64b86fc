"""Value types shared by every stage.

Conventions (used everywhere in fusion_slam):

- Time: integer microseconds ``t_us`` (int64), sorted, on the sequence's own clock.
- World frame: planar, x east / y north, yaw ``yaw_rad`` counter-clockwise from +x, in (-pi, pi].
- Body frame: FLU (x forward, y left, z up), REP-103.
- Radar sensor frame (TI mmWave convention): ``x_m`` lateral, *right* positive; ``y_m`` forward
  (boresight); ``z_m`` up. Doppler ``doppler_m_s`` is the radial velocity, positive = receding.
  A point in the radar frame maps to the body frame through the 4x4 ``radar_to_body`` extrinsic
  (for a forward-looking radar: x_b = y_r, y_b = -x_r, z_b = z_r).
- Events: ``p`` is +1 (ON, brighter) or -1 (OFF); ``x`` is the column, ``y`` the row (0 = top).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fusion_slam import FusionSlamError

EVENT_DTYPE = np.dtype([("t_us", np.int64), ("x", np.uint16), ("y", np.uint16), ("p", np.int8)])

RADAR_DETECTION_DTYPE = np.dtype(
    [
        ("x_m", np.float32),
        ("y_m", np.float32),
        ("z_m", np.float32),
        ("doppler_m_s", np.float32),
        ("intensity", np.float32),
    ]
)

POSE2_DTYPE = np.dtype(
    [("t_us", np.int64), ("x_m", np.float64), ("y_m", np.float64), ("yaw_rad", np.float64)]
)

# Radar (TI: x right, y forward, z up) -> body (FLU) for a forward-looking, centred radar.
RADAR_TO_BODY_FORWARD = np.array(
    [[0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

# --- 2D pose graphs (g2o VERTEX_SE2 / EDGE_SE2, landmarks VERTEX_XY / EDGE_SE2_XY) ------------

# Pose-pose edge: the measured pose (dx, dy in m, dyaw in rad) of vertex j in vertex i's frame and
# its 3x3 information matrix (order x, y, yaw).
EDGE_DTYPE = np.dtype(
    [("i", np.int64), ("j", np.int64), ("dx", np.float64), ("dy", np.float64),
     ("dyaw", np.float64), ("info", np.float64, (3, 3))]
)  # fmt: skip
# Pose-landmark edge: the measured position (dx, dy in m) of landmark j in pose i's frame and its
# 2x2 information matrix (order x, y); residual = pose_i^-1 * landmark_j - (dx, dy), as g2o's
# EdgeSE2PointXY.
LANDMARK_EDGE_DTYPE = np.dtype(
    [("i", np.int64), ("j", np.int64), ("dx", np.float64), ("dy", np.float64),
     ("info", np.float64, (2, 2))]
)  # fmt: skip


class PoseGraphError(FusionSlamError):
    """A pose graph is inconsistent: unknown or duplicate ids, non-finite values, information
    that is not positive definite, or not one connected graph."""


def _first_not_positive_definite(info: np.ndarray) -> int | None:
    """Row of the first (k, d, d) information matrix that is not positive definite, or None."""
    if info.shape[0] == 0:
        return None
    eig = np.linalg.eigvalsh(0.5 * (info + np.transpose(info, (0, 2, 1))))
    bad = np.flatnonzero(eig.min(axis=1) <= 0)
    return int(bad[0]) if bad.size else None


@dataclass
class PoseGraph2D:
    """A 2D pose graph, optionally with 2D point landmarks.

    Poses: ``ids`` (n,) with ``poses`` (n, 3) = x_m, y_m, yaw_rad; ``edges`` of :data:`EDGE_DTYPE`.
    Landmarks: ``landmark_ids`` (m,) with positions ``landmarks`` (m, 2) = x_m, y_m;
    ``landmark_edges`` of :data:`LANDMARK_EDGE_DTYPE` (pose id i, landmark id j). Pose and landmark
    ids share one namespace, as in g2o. Raises :class:`PoseGraphError` for mismatched lengths,
    duplicate ids or non-finite estimates.
    """

    ids: np.ndarray
    poses: np.ndarray
    edges: np.ndarray
    landmark_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    landmarks: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    landmark_edges: np.ndarray = field(
        default_factory=lambda: np.zeros(0, dtype=LANDMARK_EDGE_DTYPE)
    )

    def __post_init__(self) -> None:
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 3)
        self.landmark_ids = np.asarray(self.landmark_ids, dtype=np.int64).reshape(-1)
        self.landmarks = np.asarray(self.landmarks, dtype=np.float64).reshape(-1, 2)
        if self.ids.shape[0] != self.poses.shape[0]:
            raise PoseGraphError("vertex ids and poses differ in length")
        if self.landmark_ids.shape[0] != self.landmarks.shape[0]:
            raise PoseGraphError("landmark ids and positions differ in length")
        every = np.concatenate([self.ids, self.landmark_ids])
        uniq, counts = np.unique(every, return_counts=True)
        if uniq.size != every.size:
            raise PoseGraphError(f"duplicate vertex id {int(uniq[np.argmax(counts > 1)])}")
        if not np.all(np.isfinite(self.poses)):
            raise PoseGraphError("vertex poses contain NaN or infinite values")
        if not np.all(np.isfinite(self.landmarks)):
            raise PoseGraphError("landmark positions contain NaN or infinite values")

    def index_of(self) -> dict[int, int]:
        """Map pose vertex id -> row of ``poses``."""
        return {int(v): k for k, v in enumerate(self.ids)}

    def landmark_index_of(self) -> dict[int, int]:
        """Map landmark id -> row of ``landmarks``."""
        return {int(v): k for k, v in enumerate(self.landmark_ids)}

    def validate(self) -> None:
        """Check that there is a pose vertex, that edges reference known vertices (pose-pose, and
        pose-landmark), have finite values and positive-definite information, and that poses and
        landmarks form one connected graph. Raises :class:`PoseGraphError`."""
        if self.ids.size == 0:
            raise PoseGraphError("the graph has no vertices")
        index = self.index_of()
        lm_index = self.landmark_index_of()
        e, le = self.edges, self.landmark_edges
        for name in ("dx", "dy", "dyaw"):
            if not np.all(np.isfinite(e[name])):
                raise PoseGraphError(f"edge {name} contains NaN or infinite values")
        for name in ("dx", "dy"):
            if not np.all(np.isfinite(le[name])):
                raise PoseGraphError(f"landmark edge {name} contains NaN or infinite values")
        if not (np.all(np.isfinite(e["info"])) and np.all(np.isfinite(le["info"]))):
            raise PoseGraphError("edge information matrix contains NaN or infinite values")
        unknown = [int(v) for v in np.concatenate([e["i"], e["j"], le["i"]]) if int(v) not in index]
        if unknown:
            raise PoseGraphError(f"edge references unknown vertex {unknown[0]}")
        unknown = [int(v) for v in le["j"] if int(v) not in lm_index]
        if unknown:
            raise PoseGraphError(f"landmark edge references unknown landmark {unknown[0]}")
        loops = np.flatnonzero(e["i"] == e["j"])
        if loops.size:
            raise PoseGraphError(
                f"edge {int(e['i'][loops[0]])}-{int(e['i'][loops[0]])} is a self-loop"
            )
        k = _first_not_positive_definite(e["info"])
        if k is not None:
            raise PoseGraphError(
                f"edge {int(e['i'][k])}-{int(e['j'][k])} information is not positive definite"
            )
        k = _first_not_positive_definite(le["info"])
        if k is not None:
            raise PoseGraphError(
                f"landmark edge {int(le['i'][k])}-{int(le['j'][k])} information is not positive "
                "definite"
            )
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = self.ids.size + self.landmark_ids.size
        rows = [index[int(v)] for v in np.concatenate([e["i"], le["i"]])]
        cols = [index[int(v)] for v in e["j"]]
        cols += [self.ids.size + lm_index[int(v)] for v in le["j"]]
        adj = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
        n_comp, _ = connected_components(adj, directed=False)
        if n_comp > 1:
            raise PoseGraphError(f"the graph is disconnected: {n_comp} components")


# Camera optical frame (x right, y down, z forward) -> body (FLU) for a forward-looking camera.
CAMERA_TO_BODY_FORWARD = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def empty_events() -> np.ndarray:
    """A zero-length event array of :data:`EVENT_DTYPE`."""
    return np.zeros(0, dtype=EVENT_DTYPE)


def empty_detections() -> np.ndarray:
    """A zero-length detection array of :data:`RADAR_DETECTION_DTYPE`."""
    return np.zeros(0, dtype=RADAR_DETECTION_DTYPE)


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to (-pi, pi]."""
    wrapped = np.mod(np.asarray(angle_rad) + np.pi, 2.0 * np.pi) - np.pi
    wrapped = np.where(wrapped == -np.pi, np.pi, wrapped)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


@dataclass(frozen=True)
class RadarFrame:
    """One radar scan: its timestamp and detections (:data:`RADAR_DETECTION_DTYPE`, radar frame)."""

    t_us: int
    detections: np.ndarray


@dataclass(frozen=True)
class ImuSamples:
    """IMU samples: ``gyro_rad_s`` (n, 3) in the body frame, ``accel_m_s2`` (n, 3) or None."""

    t_us: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass(frozen=True)
class GrayFrames:
    """Grayscale frames: ``t_us`` (n,), ``images`` (n, height, width) uint8."""

    t_us: np.ndarray
    images: np.ndarray

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass(frozen=True)
class SensorChunk:
    """Every measurement with ``t_start_us <= t < t_end_us``, in time order within each stream.

    ``ground_truth`` is a :data:`POSE2_DTYPE` array (possibly empty); ``frames`` may be None.
    """

    t_start_us: int
    t_end_us: int
    events: np.ndarray
    radar_frames: list[RadarFrame]
    imu: ImuSamples
    ground_truth: np.ndarray
    frames: GrayFrames | None = None


@dataclass
class SequenceMeta:
    """Sequence-level metadata written as HDF5 attributes."""

    name: str = "sequence"
    source: str = "unknown"
    sensor_width: int = 0
    sensor_height: int = 0
    radar_to_body: np.ndarray = field(default_factory=lambda: RADAR_TO_BODY_FORWARD.copy())
    camera_to_body: np.ndarray = field(default_factory=lambda: CAMERA_TO_BODY_FORWARD.copy())
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Keyframe:
    """One odometry step between keyframes.

    ``delta_xyyaw`` (3,) and ``delta_cov`` (3, 3): the relative pose from the previous keyframe
    (order x, y, yaw; SE(2) local coordinates as GTSAM's Pose2 uses) and its covariance.
    ``code``: the scaled place code at ``t_us`` (None when the modality has no code).
    ``points_xy_m`` (k, 2): radar detections observed since the previous keyframe, in the body
    frame of *this* keyframe (already moved there by the step function).
    ``gyro_bias_sigma_rad_s``: the odometry's gyro-bias sigma at ``t_us`` (rad/s; 0 = unknown).
    The bias turns every odometry edge the same way, which ``delta_cov`` (edges independent)
    cannot say: over ``T`` seconds it adds up to ``sigma * T`` of heading, not ``sqrt(T)``.
    """

    t_us: int
    delta_xyyaw: np.ndarray
    delta_cov: np.ndarray
    code: np.ndarray | None
    points_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    gyro_bias_sigma_rad_s: float = 0.0


PLACE_REUSE_DTYPE = np.dtype(
    [
        ("t_us", np.int64),  # the keyframe that re-used a place
        ("place", np.int64),  # the keyframe id of that place
        ("place_t_us", np.int64),
        ("dx_m", np.float64),  # registered pose of the keyframe in the place's frame
        ("dy_m", np.float64),
        ("dyaw_rad", np.float64),
        # 1: a confirming registration before re-use starts (graph.reuse_confirmations): the
        # keyframe became a new place with this registration as a loop closure; 0: re-used
        ("new_place", np.int64),
    ]
)


@dataclass(frozen=True)
class Proposal:
    """A loop-closure proposal from the front-end: node ``query`` looks like node ``match``."""

    query: int
    match: int
    score: float


@dataclass(slots=True)
class ClosureDecision:
    """The verdict on one proposal, as logged in ``loop_closures.csv``."""

    query: int
    match: int
    query_t_us: int
    match_t_us: int
    score: float
    accepted: bool
    reason: str
    fitness: float = float("nan")
    rmse_m: float = float("nan")
    dx_m: float = float("nan")
    dy_m: float = float("nan")
    dyaw_rad: float = float("nan")
    correction_m: float = float("nan")  # how far verification moved the query from its estimate
    ambiguity: float = float("nan")  # second-best / best place score of the correlative search
    heading_only: bool = False  # not a closure, but entered the graph as a yaw-only factor
    ridge: bool = False  # a heading factor that also fixes the position across a ridge
    sigma_across_m: float = float("nan")  # registration's position sigma across its ridge (m)
    sigma_along_m: float = float("nan")  # ... and along it (m; equal: no ridge)
    ridge_yaw_rad: float = float("nan")  # the ridge's direction in the match's frame (rad)
    sigma_yaw_rad: float = float("nan")  # the pair's relative heading sigma before it (rad)
    yaw_spread_rad: float = float("nan")  # the registration's near-best yaw spread (rad)
