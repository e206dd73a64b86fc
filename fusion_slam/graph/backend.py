"""What the SLAM step function hands a back-end, and what it gets back.

Both back-ends (``gtsam`` pose graph, ``ratslam`` experience map) implement :class:`Backend`.
The step function (``fusion_slam.slam``) calls, at every place-code sample (10 Hz):

1. ``backend.wants_keyframe(delta_xyyaw)`` with the EKF's pose relative to the last keyframe;
2. if True: ``delta, cov = ekf.take_keyframe()`` and ``node = backend.add_keyframe(Keyframe(...))``;
3. if ``backend.keeps_keyframe(node)`` (a new place, not a re-use of one), the node's code goes to
   the proposer and its points to the map; for the GTSAM back-end, the front-end's proposals for
   that node -- also for a keyframe that re-used a place, whose code is matched but not stored --
   go to ``backend.add_proposals(proposals)`` (each is verified before it may enter the graph).

Frames: ``delta_xyyaw`` is the pose of the new keyframe expressed in the previous keyframe's body
frame (x forward, y left, yaw CCW); ``points_xy_m`` are radar detections in the body frame of the
keyframe that *precedes* them (the node they are attached to is the previous keyframe's node, see
``Keyframe``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Keyframe:
    """One odometry step between keyframes.

    ``delta_xyyaw`` (3,) and ``delta_cov`` (3, 3): the relative pose from the previous keyframe
    (order x, y, yaw; SE(2) local coordinates as GTSAM's Pose2 uses) and its covariance.
    ``code``: the scaled place code at ``t_us`` (None when the modality has no code).
    ``points_xy_m`` (k, 2): radar detections observed since the previous keyframe, in the body
    frame of *this* keyframe (already moved there by the step function).
    """

    t_us: int
    delta_xyyaw: np.ndarray
    delta_cov: np.ndarray
    code: np.ndarray | None
    points_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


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


class Backend(Protocol):
    """The interface both back-ends implement."""

    def wants_keyframe(self, delta_xyyaw: np.ndarray) -> bool:
        """True when the motion since the last keyframe should create a new one."""

    def add_keyframe(self, keyframe: Keyframe) -> int:
        """Add a keyframe, return its node id (0, 1, ... in order)."""

    def keeps_keyframe(self, node: int) -> bool:
        """True when keyframe ``node`` keeps its code and radar points (a new place); False when
        it re-used a place already mapped (no code for the proposer, no points for the map)."""

    def add_proposals(self, proposals: list[Proposal]) -> None:
        """Verify and (if accepted) insert loop closures; may re-optimise."""

    def node_times_us(self) -> np.ndarray:
        """(n,) timestamps of the nodes."""

    def node_poses(self) -> np.ndarray:
        """(n, 3) current estimate x, y, yaw of every node (world frame of the first node)."""

    def closure_log(self, start: int = 0) -> list[ClosureDecision]:
        """Every proposal seen so far with its verdict, from the ``start``-th on."""

    def forget_log(self, before: int) -> None:
        """Drop the verdicts before the ``before``-th, which a consumer has taken (a long run
        streams them to disk); :meth:`closure_log` then starts no earlier than ``before``."""

    def finish(self) -> None:
        """Final optimisation at the end of a run (batch pass where the back-end has one)."""
