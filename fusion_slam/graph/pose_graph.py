"""GTSAM experience pose graph: the ``gtsam`` back-end (:class:`GtsamBackend`).

Nodes (keys ``X(i)`` = ``gtsam.symbol('x', i)``) are created when the EKF pose since the last node
moved more than ``keyframe.distance_m`` or turned more than ``keyframe.angle_deg``. Each node
keeps its place code and its radar points (body frame). Odometry edges are ``BetweenFactorPose2`` with the
EKF covariance (``noiseModel.Gaussian.Covariance``); the first node has a prior at the origin (the
world frame is the first node's frame). Updates are incremental (iSAM2: ``update``,
``calculateEstimate``); :meth:`GtsamBackend.finish` runs a batch Levenberg-Marquardt pass.

*Keyframes* (the protocol's nodes, ids 0, 1, ... in time order) are either *places* -- graph
variables, which keep their code and radar points -- or, on a revisit while localised, re-uses of
an existing place (``fusion_slam.graph.place_reuse``): such a keyframe is anchored to the place
with its registered offset and adds one factor, no variable; a factor joining two places that a
factor from an earlier pass already joins is fused into that one (information-weighted,
:func:`~fusion_slam.graph.se2.fuse_measurements`), so that the factors, like the variables, grow
with the area flown and not with flight time. Re-use starts after
``reuse.confirmations`` consecutive registrations, each of which makes a new place with a loop
factor to the old one; once confirmed it holds until localisation is lost (a keyframe that fails
to register while localised is a new place, and the next keyframes re-use again at once). A
keyframe's pose is its place's
pose (+) its offset; a place's own keyframe has a zero offset. Without re-use (``reuse.radius_m``
= 0) every keyframe is a place.

Besides the front-end's proposals, the back-end proposes a place itself every
``loop.proximity_every_nodes`` keyframes: the nearest old place that can be the same place
under the current uncertainty (its estimated distance within ``loop.max_separation_m`` plus the
correction gate). Appearance finds revisits after a drift larger than that; proximity finds the
revisits that appearance misses (the place codes of an office corridor or an open hall do not
tell its places apart). These proposals carry a NaN score in the log.

Every loop-closure proposal is verified geometrically (:class:`IcpLoopVerifier`) and logged with
its verdict. A proposal rejected as a place but registered well enters as a yaw-only factor
(``heading_only`` in the log: parallel aisles fix the relative heading, which is what gyro drift
destroys); when its near-best poses lie along a ridge (a corridor) it is a *ridge* factor, which
also fixes the position across the ridge (``ridge`` in the log, ``loop.ridge_max_sigma_m``).
Accepted closures and heading factors enter with a robust noise model (DCS by default; measured
on M3500 with 100 random false closures, plain L2, Huber and Cauchy ended 15-39 m off, DCS,
Geman-McClure and GNC-TLS stayed at the clean 1.18 m).

:class:`GtsamBackend` composes three parts: the iSAM2 store (``fusion_slam.graph.isam2_store``:
factors, estimate, batch pass, g2o edges), the closure gate (``fusion_slam.graph.closure_gate``:
which proposals are verified, the verdict log) and the re-use tracker
(``fusion_slam.graph.place_reuse``: localisation, confirmations, the re-use log); it keeps the
keyframes and places and decides what each keyframe becomes.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from collections.abc import Callable

import gtsam
import numpy as np

from fusion_slam.buffers import grown
from fusion_slam.config.graph import GraphConfig
from fusion_slam.graph.closure_gate import ClosureGate
from fusion_slam.graph.heading_consistency import HeadingCandidate, HeadingConsistency
from fusion_slam.graph.isam2_store import GraphError, Isam2Store, X, robust_noise
from fusion_slam.graph.loop_verify import IcpLoopVerifier, VerificationResult, relative_pose, submap
from fusion_slam.graph.place_reuse import ReuseTracker
from fusion_slam.graph.se2 import check_covariance, compose, compose_covariance, inverse
from fusion_slam.types import (
    PLACE_REUSE_DTYPE,
    ClosureDecision,
    Keyframe,
    PoseGraph2D,
    Proposal,
    wrap_angle,
)

log = logging.getLogger(__name__)


class GtsamBackend:
    """Experience pose graph with verified loop closures (implements ``Backend``).

    ``verifier`` defaults to :meth:`IcpLoopVerifier.from_config` (an injected strategy, e.g. a
    test double). ``update_latencies_s`` records the wall time of every iSAM2 update (including
    ``calculateEstimate``).
    """

    def __init__(self, config: GraphConfig, verifier: IcpLoopVerifier | None = None):
        self.config = config
        c = self.config
        self.verifier = verifier or IcpLoopVerifier.from_config(c)
        self.store = Isam2Store(isam2=c.isam2, loop=c.loop, heading_sigma_rad=c.heading.sigma_rad)
        self.gate = ClosureGate(
            submap_radius_nodes=c.loop.submap_radius_nodes,
            spacing_nodes=c.loop.spacing_nodes,
            gate_sigmas=c.loop.gate_sigmas,
            min_gate_m=c.loop.min_gate_m,
        )
        self.tracker = ReuseTracker(c)
        self.headings = HeadingConsistency(
            sigma_rad=c.heading.sigma_rad,
            quantile=c.heading.consistency_quantile,
            min_support=c.heading.consistency_support,
            independent_places=2 * c.loop.submap_radius_nodes,
            max_pool=c.heading.consistency_pool,
        )
        self._node_angle_rad = math.radians(c.keyframe.angle_deg)
        # places (graph variables): time, own keyframe, radar points (body frame)
        self._times: list[int] = []
        self._place_keyframe: list[int] = []
        self._points: list[np.ndarray] = []
        # keyframes: time, place, offset from the place (growing buffers)
        self._n_kf = 0
        self._kf_t_us = np.zeros(1024, dtype=np.int64)
        self._kf_place = np.zeros(1024, dtype=np.int64)
        self._kf_offset = np.zeros((1024, 3))
        # dead-reckoned heading of every keyframe (the sum of the odometry's yaw increments)
        self._kf_odo_yaw = np.zeros(1024)
        self._kf_odo_yaw_var = np.zeros(1024)  # ... and the sum of their variances (rad^2)
        self._odo_yaw_rad = 0.0
        self._odo_yaw_var_rad2 = 0.0
        # the gyro bias turns the whole odometry chain one way (Keyframe.gyro_bias_sigma_rad_s):
        # its sigma, and the last keyframe time the heading was measured (start, a loop or
        # heading factor, a registered revisit), from which that drift is counted
        self._gyro_bias_sigma_rad_s = 0.0
        self._heading_fix_t_us = 0

    @property
    def update_latencies_s(self) -> list[float]:
        """Wall time (s) of every iSAM2 update."""
        return self.store.update_latencies_s

    # -- Backend protocol ----------------------------------------------------------------------
    @property
    def uses_proposals(self) -> bool:
        """True: the front-end's proposals are verified here (``add_proposals``)."""
        return True

    def wants_keyframe(self, delta_xyyaw: np.ndarray) -> bool:
        """True for the first node, or when ``delta_xyyaw`` (since the last node, its frame)
        moved more than ``keyframe.distance_m`` or turned more than ``keyframe.angle_deg``."""
        d = np.asarray(delta_xyyaw, dtype=np.float64).reshape(-1)
        if d.shape != (3,) or not np.all(np.isfinite(d)):
            raise GraphError(f"keyframe delta must be 3 finite numbers, got {d}")
        if not self._n_kf:
            return True
        return bool(
            math.hypot(d[0], d[1]) > self.config.keyframe.distance_m
            or abs(wrap_angle(d[2])) > self._node_angle_rad
        )

    def add_keyframe(self, keyframe: Keyframe) -> int:
        """Add a keyframe; return its id (0, 1, ...). It becomes a new place with an odometry
        edge from the last keyframe's place, or (on a registered revisit) re-uses a place.

        The first keyframe is the world origin (its delta is ignored) with a tight prior."""
        delta = np.asarray(keyframe.delta_xyyaw, dtype=np.float64).reshape(-1)
        if delta.shape != (3,) or not np.all(np.isfinite(delta)):
            raise GraphError(f"keyframe delta_xyyaw must be 3 finite numbers, got {delta}")
        t_us = int(keyframe.t_us)
        if self._n_kf and t_us < self._kf_t_us[self._n_kf - 1]:
            last = int(self._kf_t_us[self._n_kf - 1])
            raise GraphError(f"keyframe time {t_us} us is before the last node ({last})")
        pts = np.asarray(keyframe.points_xy_m, dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(pts)):
            raise GraphError(f"keyframe at {t_us} us has NaN radar points")
        tracker = self.tracker
        self._gyro_bias_sigma_rad_s = float(keyframe.gyro_bias_sigma_rad_s)
        if self._n_kf == 0:
            self._heading_fix_t_us = t_us
            tracker.recent.add(delta, pts)
            self._new_place(t_us, pts)
            self.store.add_origin()
            return self._push_keyframe(t_us, 0, np.zeros(3))
        cov = check_covariance(
            keyframe.delta_cov, f"odometry covariance of node {self._n_kf}", GraphError, (3, 3)
        )
        k = self._n_kf - 1
        anchor = int(self._kf_place[k])
        self._odo_yaw_rad += float(delta[2])
        self._odo_yaw_var_rad2 += float(cov[2, 2])
        # the new keyframe in the anchor's frame: raw (for factors) and tracked (fused)
        offset = compose(tracker.anchor_raw, delta)
        offset_cov = compose_covariance(tracker.anchor_cov, delta, cov)
        tracked = compose(self._kf_offset[k], delta)
        tracked_cov = compose_covariance(tracker.track_cov, delta, cov)
        tracker.recent.add(delta, pts)
        revisit = self._register_revisit(t_us, anchor, tracked, tracked_cov)
        if revisit is not None:
            self._heading_fix_t_us = t_us
        if revisit is not None and tracker.confirmed:
            return self._reuse_place(t_us, anchor, offset, offset_cov, tracked_cov, *revisit)
        factors = gtsam.NonlinearFactorGraph()
        n = len(self._times)
        self.store.odometry_factor(factors, anchor, n, offset, offset_cov)
        if revisit is None:
            tracker.missed()
        else:  # registered to an old place before re-use starts: a new place, closed to it
            place, rel, _ = revisit
            tracker.confirm()
            self._add_loop_factor(factors, n, place, rel)
            self.gate.tie(n, place)
            self._log_registration(t_us, place, rel, new_place=True)
        g = gtsam.Pose2(*self.store.estimate[anchor]).compose(gtsam.Pose2(*tracked))
        guess = np.array([g.x(), g.y(), g.theta()])
        self._new_place(t_us, pts)
        self.store.add_place(factors, anchor, guess, offset, offset_cov)
        return self._push_keyframe(t_us, n, np.zeros(3))

    def _new_place(self, t_us: int, pts: np.ndarray) -> None:
        """Record that the next keyframe is a new place (variable ``len(self._times)``)."""
        self._times.append(t_us)
        self._place_keyframe.append(self._n_kf)
        self._points.append(pts)
        self.tracker.new_anchor()

    def _push_keyframe(self, t_us: int, place: int, offset: np.ndarray) -> int:
        k = self._n_kf
        self._kf_t_us = grown(self._kf_t_us, k + 1)
        self._kf_place = grown(self._kf_place, k + 1)
        self._kf_offset = grown(self._kf_offset, k + 1)
        self._kf_odo_yaw = grown(self._kf_odo_yaw, k + 1)
        self._kf_odo_yaw_var = grown(self._kf_odo_yaw_var, k + 1)
        self._kf_t_us[k], self._kf_place[k], self._kf_offset[k] = t_us, place, offset
        self._kf_odo_yaw[k], self._kf_odo_yaw_var[k] = self._odo_yaw_rad, self._odo_yaw_var_rad2
        self._n_kf += 1
        return k

    def _register_revisit(
        self, t_us: int, anchor: int, tracked: np.ndarray, tracked_cov: np.ndarray
    ) -> tuple[int, np.ndarray, np.ndarray] | None:
        """While localised, the old place the new keyframe revisits, confirmed by registration
        (see ``fusion_slam.graph.place_reuse``): ``(place, rel, seed)`` -- the keyframe in the
        place's frame as registered and as tracked (``tracked`` / ``tracked_cov``: the keyframe
        in the anchor's frame from the fused track) -- else None."""
        if not self.tracker.trying:
            return None
        estimate = self.store.estimate
        reuse = self.tracker.reuse
        pose_now = compose(estimate[anchor], tracked)
        times = np.asarray(self._times, dtype=np.int64)
        place = reuse.candidate(estimate, times, t_us, pose_now)
        if place is None:
            return None
        seed = relative_pose(estimate[place], pose_now)
        dst = submap(place, estimate, self._points, self.config.loop.submap_radius_nodes)
        res = reuse.register(dst, seed, tracked_cov)
        if not res.accepted:
            log.debug("re-use of place %d rejected: %s", place, res.reason)
            return None
        return place, res.relative_xyyaw, seed

    def _reuse_place(
        self,
        t_us: int,
        anchor: int,
        offset: np.ndarray,
        offset_cov: np.ndarray,
        tracked_cov: np.ndarray,
        place: int,
        rel: np.ndarray,
        seed: np.ndarray,
    ) -> int:
        """Anchor the new keyframe to the registered old ``place``; its keyframe id.

        ``offset`` / ``offset_cov``: the keyframe in the anchor's frame from the raw chain (the
        last registration and the odometry since), which the factor to the re-used place is
        built from. The keyframe's stored offset is the Kalman fusion of the tracked prediction
        ``seed`` (covariance ``tracked_cov``) with the registration ``rel`` (consecutive
        registrations are 0.3 m of accurate odometry apart, so the fused offset is far smoother
        than any single ICP result)."""
        reg_cov = np.diag(self.store.loop_sigmas**2)
        if place != anchor:
            meas = compose(offset, inverse(rel))  # the place in the anchor's frame
            cov = compose_covariance(offset_cov, inverse(rel), reg_cov)
            self.store.link_places(anchor, place, meas, cov)
        fused = self.tracker.fuse(seed, tracked_cov, rel, reg_cov)
        self._log_registration(t_us, place, rel, new_place=False)
        return self._push_keyframe(t_us, place, fused)

    def _log_registration(self, t_us: int, place: int, rel: np.ndarray, new_place: bool) -> None:
        place_kf = self._place_keyframe[place]
        row = (t_us, place_kf, int(self._kf_t_us[place_kf]), *map(float, rel), int(new_place))
        self.tracker.log(row)

    def add_proposals(self, proposals: list[Proposal]) -> None:
        """Verify every proposal (ICP on local submaps) and the back-end's own proximity
        proposal for the newest keyframe (if one is due), log it, insert the accepted ones as
        robust loop factors and update iSAM2 once. Called after every keyframe, with or without
        front-end proposals.

        A node's proposals are tried oldest match first: on a route flown many times, closures
        then tie every lap to the first visit instead of to each other, which keeps the Bayes
        tree's cliques (iSAM2 memory and time) from growing with the number of laps."""
        proposals = sorted(proposals, key=lambda p: (p.query, p.match))
        # marginal position and yaw variances per place: no factor enters iSAM2 before the
        # loop ends, so a place's marginal is computed once however many proposals it is in
        marginal = functools.cache(self.store.marginal_variances)

        def variance(place: int) -> float:
            return marginal(place)[0]

        nearby = self._proximity_proposal({(p.query, p.match) for p in proposals}, variance)
        if nearby is not None:
            proposals.append(nearby)
        factors = gtsam.NonlinearFactorGraph()
        closed_now: set[int] = set()
        localise: list[tuple[int, int, np.ndarray]] = []
        gate = self.gate
        for p in proposals:
            q, m = self._check_pair(p.query, p.match)  # places
            k = int(p.query)  # spacing counts keyframes: a re-used keyframe's place is old
            skip = gate.skip_reason(k, q, m, closed_now, reused=not self.keeps_keyframe(k))
            if skip is not None:
                self._decide(p, VerificationResult(False, skip, np.full(3, np.nan)))
                continue
            sigma_yaw = self._relative_heading_sigma(k, m, marginal(q)[1] + marginal(m)[1])
            res = self._verify(k, q, m, gate.correction_gate_m(variance(q) + variance(m)))
            use_heading = gate.heading_allowed(k, res)
            log.debug("closure %d->%d score %.3f: %s", q, m, p.score, res.reason)
            if use_heading:
                gate.headed(k)  # the spacing counts measurements, entered or held back
                candidate = self._heading_candidate(k, q, m, res, (p, res, sigma_yaw))
                for c in self.headings.add(candidate):
                    self._enter_heading(factors, c)
                self._log_unsupported(self.headings.expired())
                continue
            self._decide(p, res, sigma_yaw_rad=sigma_yaw)
            if res.accepted:
                gate.tie(q, m)
                self._heading_fix_t_us = max(self._heading_fix_t_us, int(self._kf_t_us[k]))
                self._add_loop_factor(factors, q, m, res.relative_xyyaw, keyframe=k)
                closed_now.add(q)
                localise.append((q, m, res.relative_xyyaw))
                if self.headings.enabled:  # a verified closure supports heading candidates
                    self.headings.add(self._heading_candidate(k, q, m, res, None), entered=True)
                    self._log_unsupported(self.headings.expired())
        if factors.size():
            self.store.update(factors, gtsam.Values(), extra=self.config.isam2.extra_updates)
        for q, m, rel in localise:
            self._localise(q, m, rel)

    def _proximity_proposal(
        self, proposed: set[tuple[int, int]], variance: Callable[[int], float]
    ) -> Proposal | None:
        """The back-end's own proposal for the newest keyframe (``loop.proximity_*``; None when
        off, not due, or no place qualifies): the nearest place, by the current estimate, that
        can be the same place under the current uncertainty -- within ``max_separation_m`` plus
        the correction gate of the pair's marginal position variances -- seen at most
        ``proximity_max_yaw_deg`` apart and ``proximity_min_gap_s`` earlier. Its score is NaN
        (the front-end's proposals carry a similarity). Every ``proximity_every_nodes``-th
        keyframe only: each costs one registration. ``variance(place)``: its marginal position
        variance (m^2)."""
        loop = self.config.loop
        k = self._n_kf - 1
        if loop.proximity_every_nodes <= 0 or k <= 0 or k % loop.proximity_every_nodes:
            return None
        if not self.keeps_keyframe(k):  # a re-used keyframe is localised already
            return None
        q = int(self._kf_place[k])
        times = np.asarray(self._times, dtype=np.int64)
        t_max = int(self._kf_t_us[k]) - int(round(loop.proximity_min_gap_s * 1e6))
        old = int(np.searchsorted(times, t_max, side="right"))
        old = min(old, q - 2 * loop.submap_radius_nodes - 1)  # submaps that share no node
        if old <= 0:
            return None
        estimate = self.store.estimate
        d = np.hypot(estimate[:old, 0] - estimate[q, 0], estimate[:old, 1] - estimate[q, 1])
        dyaw = np.abs(wrap_angle(estimate[:old, 2] - estimate[q, 2]))
        d[dyaw > math.radians(loop.proximity_max_yaw_deg)] = np.inf
        m = int(np.argmin(d))
        match_kf = self._place_keyframe[m]
        if not np.isfinite(d[m]) or (k, match_kf) in proposed:
            return None
        if d[m] > loop.max_separation_m + self.gate.correction_gate_m(variance(q) + variance(m)):
            return None
        return Proposal(k, match_kf, float("nan"))

    def _heading_candidate(
        self, keyframe: int, query: int, match: int, res: VerificationResult, payload: object
    ) -> HeadingCandidate:
        """The heading that ``res`` measured between place ``query`` (keyframe ``keyframe``'s)
        and place ``match``, with the places' dead-reckoned headings and times (those of the
        keyframes that made them: a re-used keyframe's measurement is moved into its place's
        frame) that the consistency test works on."""
        query_kf, match_kf = self._place_keyframe[query], self._place_keyframe[match]
        return HeadingCandidate(
            query_keyframe=keyframe,
            query_place=query,
            match_place=match,
            query_t_s=int(self._kf_t_us[query_kf]) * 1e-6,
            match_t_s=int(self._kf_t_us[match_kf]) * 1e-6,
            query_yaw_rad=float(self._kf_odo_yaw[query_kf]),
            match_yaw_rad=float(self._kf_odo_yaw[match_kf]),
            query_yaw_var_rad2=float(self._kf_odo_yaw_var[query_kf]),
            match_yaw_var_rad2=float(self._kf_odo_yaw_var[match_kf]),
            dyaw_rad=float(res.relative_xyyaw[2]),
            bias_sigma_rad_s=self._gyro_bias_sigma_rad_s,
            payload=payload,
        )

    def _enter_heading(self, factors: gtsam.NonlinearFactorGraph, c: HeadingCandidate) -> None:
        """Add candidate ``c``'s heading (or ridge) factor to ``factors`` and log its verdict."""
        p, res, sigma_yaw = c.payload
        q, m, k = c.query_place, c.match_place, c.query_keyframe
        self._decide(p, res, heading_used=True, sigma_yaw_rad=sigma_yaw)
        self.gate.tie(q, m)
        self._heading_fix_t_us = max(self._heading_fix_t_us, int(self._kf_t_us[k]))
        if res.ridge:
            across_m, _, ridge_yaw = res.axes()
            self.store.ridge_factor(factors, q, m, res.relative_xyyaw, across_m, ridge_yaw)
        else:
            self.store.heading_factor(factors, q, m, float(res.relative_xyyaw[2]))

    def _log_unsupported(self, candidates: list[HeadingCandidate]) -> None:
        """Log the verdicts of heading candidates that never found support (no factor)."""
        for c in candidates:
            if c.payload is None:  # a verified closure: logged when verified
                continue
            p, res, sigma_yaw = c.payload
            reason = f"heading unsupported ({c.support} consistent): {res.reason}"
            self._decide(p, dataclasses.replace(res, reason=reason), sigma_yaw_rad=sigma_yaw)

    def _relative_heading_sigma(self, keyframe: int, match: int, marginal_var_rad2: float) -> float:
        """Sigma (rad) of keyframe ``keyframe``'s heading relative to place ``match``: the two
        places' marginal yaw variances summed (``marginal_var_rad2``) and the gyro bias's drift
        ``sigma_b * dt``, ``dt`` the odometry time since the heading was last measured or since
        the match, whichever is later. The marginals treat the odometry edges as independent,
        so they grow with sqrt(dt) where the bias's drift grows with dt."""
        t_q = int(self._kf_t_us[keyframe])
        since_us = max(self._heading_fix_t_us, int(self._times[match]))
        drift_rad = self._gyro_bias_sigma_rad_s * max(t_q - since_us, 0) * 1e-6
        return math.sqrt(marginal_var_rad2 + drift_rad**2)

    def _verify(self, keyframe: int, query: int, match: int, gate_m: float) -> VerificationResult:
        """Verify keyframe ``keyframe`` (place ``query``) against place ``match``. A keyframe that
        re-used a place registers its own recent scans (the same keyframes a new place's submap
        would hold; the old place's scans are another lap's) and the result is moved into its
        place's frame."""
        estimate = self.store.estimate
        if self.keeps_keyframe(keyframe) or keyframe != self._n_kf - 1:
            return self.verifier.verify(query, match, estimate, self._points, gate_m)
        offset = self._kf_offset[keyframe]
        seed = relative_pose(estimate[match], compose(estimate[query], offset))
        radius = self.config.loop.submap_radius_nodes
        src = self.tracker.recent.cloud(last=radius + 1)  # what a new place's submap holds
        dst = submap(match, estimate, self._points, radius)
        res = self.verifier.register(src, dst, seed, gate_m)
        return dataclasses.replace(res, relative_xyyaw=compose(res.relative_xyyaw, inverse(offset)))

    def _localise(self, query: int, match: int, rel: np.ndarray) -> None:
        """Start re-using places if the optimised graph agrees with the closure ``query`` ->
        ``match`` (a closure the robust kernel switched off does not localise)."""
        estimate = self.store.estimate
        err = relative_pose(rel, relative_pose(estimate[match], estimate[query]))
        if math.hypot(err[0], err[1]) < self.config.reuse.max_correction_m:
            self.tracker.localise()

    def node_times_us(self) -> np.ndarray:
        """(n,) keyframe timestamps (µs)."""
        return self._kf_t_us[: self._n_kf].copy()

    def node_poses(self) -> np.ndarray:
        """(n, 3) current x, y, yaw of every keyframe (world = first node's frame): its place's
        pose (+) its offset."""
        n = self._n_kf
        if n == 0:
            return np.zeros((0, 3))
        return compose(self.store.estimate[self._kf_place[:n]], self._kf_offset[:n])

    def keeps_keyframe(self, node: int) -> bool:
        """True when keyframe ``node`` is a place (keeps its code and radar points); False when it
        re-used an existing place."""
        return self._place_keyframe[int(self._kf_place[node])] == int(node)

    def closure_log(self, start: int = 0) -> list[ClosureDecision]:
        """Every proposal seen so far with its verdict, from the ``start``-th on."""
        return self.gate.log(start)

    def forget_log(self, before: int) -> None:
        """Drop the verdicts before the ``before``-th (handed off); the count goes on."""
        self.gate.forget(before)

    @property
    def n_places(self) -> int:
        """Graph variables (keyframes that are places)."""
        return len(self._times)

    def place_reuses(self, start: int = 0) -> np.ndarray:
        """Every keyframe registered to an old place (:data:`PLACE_REUSE_DTYPE`, time order),
        from the ``start``-th on: re-uses (``new_place`` 0) and the confirmations before re-use
        starts (1)."""
        return np.array(self.tracker.rows(start), dtype=PLACE_REUSE_DTYPE)

    @property
    def n_place_reuses(self) -> int:
        """Rows :meth:`place_reuses` has held so far (handed-off ones included)."""
        return len(self.tracker)

    def forget_place_reuses(self, before: int) -> None:
        """Drop the re-use rows before the ``before``-th (handed off)."""
        self.tracker.forget(before)

    def finish(self) -> None:
        """Batch Levenberg-Marquardt over the whole graph from the iSAM2 estimate (GNC-TLS with
        odometry as known inliers when ``loop.robust_kernel`` is "gnc_tls"); iSAM2 is
        re-seeded. Heading candidates still waiting for support are logged as unsupported."""
        self._log_unsupported(self.headings.drain())
        self.store.finish()

    # -- optional extras -----------------------------------------------------------------------
    def add_loop_closure(
        self,
        query: int,
        match: int,
        relative_xyyaw: np.ndarray,
        score: float = float("nan"),
        reason: str = "forced",
    ) -> None:
        """Insert a loop closure without verification (tests, external matchers):
        ``relative_xyyaw`` is the query's pose in the match's frame. Logged as accepted."""
        q, m = self._check_pair(query, match)  # places
        rel = np.asarray(relative_xyyaw, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(rel)):
            raise GraphError("loop closure relative pose contains NaN")
        self._decide(Proposal(int(query), int(match), score), VerificationResult(True, reason, rel))
        factors = gtsam.NonlinearFactorGraph()
        self._add_loop_factor(factors, q, m, rel)
        self.store.update(factors, gtsam.Values(), extra=self.config.isam2.extra_updates)
        self._localise(q, m, rel)

    def node_points(self, node: int) -> np.ndarray:
        """Radar points (k, 2) of keyframe ``node`` in its body frame (none if it re-used a
        place)."""
        if not self.keeps_keyframe(node):
            return np.zeros((0, 2))
        return self._points[int(self._kf_place[node])].copy()

    def error(self) -> float:
        """GTSAM objective of the current estimate on every factor (0.5 * sum whitened^2)."""
        return self.store.error()

    @property
    def n_heading_factors(self) -> int:
        """How many yaw-only heading factors the graph holds (the ``heading_only`` log rows)."""
        return self.gate.n_heading

    def to_pose_graph(self) -> PoseGraph2D:
        """The graph for g2o export: current poses, odometry and accepted loop edges (loop edges
        carry their Gaussian information; the robust kernel is not representable in g2o)."""
        return self.store.to_pose_graph()

    # -- internals -----------------------------------------------------------------------------
    def _check_pair(self, query: int, match: int) -> tuple[int, int]:
        """Keyframe ids -> place ids; :class:`GraphError` unless both exist and differ and the
        match is a place (the front-end holds codes of places only; a query that re-used a
        place stands for that place)."""
        n = self._n_kf
        q, m = int(query), int(match)
        for name, v in (("query", q), ("match", m)):
            if not 0 <= v < n:
                raise GraphError(f"loop closure {name} node {v} does not exist ({n} nodes)")
        if not self.keeps_keyframe(m):
            raise GraphError(f"loop closure match node {m} re-used a place: it has no code")
        if q == m:
            raise GraphError(f"loop closure joins node {q} to itself")
        return int(self._kf_place[q]), int(self._kf_place[m])

    def _decide(
        self,
        p: Proposal,
        res: VerificationResult,
        heading_used: bool = False,
        sigma_yaw_rad: float = float("nan"),
    ) -> None:
        query_t_us = int(self._kf_t_us[int(p.query)])
        match_t_us = int(self._kf_t_us[int(p.match)])
        self.gate.decide(p, res, query_t_us, match_t_us, heading_used, sigma_yaw_rad)

    def _add_loop_factor(
        self,
        factors: gtsam.NonlinearFactorGraph,
        q: int,
        m: int,
        rel: np.ndarray,
        keyframe: int | None = None,
    ) -> None:
        self.store.loop_factor(factors, q, m, rel)
        self.gate.closed(q, m, keyframe)


__all__ = ["GraphError", "GtsamBackend", "X", "check_covariance", "robust_noise"]
