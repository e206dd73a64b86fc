"""The GTSAM side of the ``gtsam`` back-end: the places' factors, iSAM2 and the batch pass.

:class:`Isam2Store` holds every factor twice -- in iSAM2 (incremental: ``update``,
``calculateEstimate``) and in a batch ``NonlinearFactorGraph`` for :meth:`Isam2Store.finish`
(Levenberg-Marquardt, or GNC-TLS with odometry as known inliers) -- together with the g2o edges of
the same factors and the current estimate of every place (variable ``X(i)``). It knows nothing of
keyframes, proposals or re-use decisions: :class:`~fusion_slam.graph.pose_graph.GtsamBackend`
tells it which factors to add.

Noise sigmas are declared once, in physical units (m, m, rad).
"""

from __future__ import annotations

import dataclasses
import logging
import time

import gtsam
import numpy as np

from fusion_slam import FusionSlamError
from fusion_slam.config.graph import Isam2Config, LoopConfig
from fusion_slam.graph.se2 import fuse_measurements
from fusion_slam.types import EDGE_DTYPE, PoseGraph2D

log = logging.getLogger(__name__)

_FREE_SIGMA_M = 1e3  # position sigma of a yaw-only factor: the position is not constrained


class GraphError(FusionSlamError):
    """Bad back-end input: NaN or non-PD covariance, unknown or duplicate nodes, time reversal."""


def X(i: int) -> int:  # noqa: N802 (GTSAM's key-helper habit)
    """GTSAM key of node ``i``."""
    return gtsam.symbol("x", int(i))


def robust_noise(kind: str, param: float, gaussian: gtsam.noiseModel.Base) -> gtsam.noiseModel.Base:
    """``gaussian`` wrapped in the named m-estimator ("none" returns it unchanged; "gnc_tls" uses
    DCS here -- GNC itself runs in batch, see :meth:`Isam2Store.finish`)."""
    est = gtsam.noiseModel.mEstimator
    make = {
        "dcs": est.DCS.Create,
        "gnc_tls": est.DCS.Create,
        "geman_mcclure": est.GemanMcClure.Create,
        "cauchy": est.Cauchy.Create,
        "huber": est.Huber.Create,
    }
    if kind == "none":
        return gaussian
    if kind not in make:
        raise GraphError(f"unknown robust kernel '{kind}'")
    return gtsam.noiseModel.Robust.Create(make[kind](param), gaussian)


@dataclasses.dataclass(slots=True)
class _PlaceLink:
    """The factor that re-uses joined one ordered pair of places with: its measurement
    (x, y, yaw), information (3, 3), and where it sits in the batch graph, the g2o edges and
    iSAM2."""

    measurement: np.ndarray
    information: np.ndarray
    graph_index: int
    edge_index: int
    isam_index: int


class Isam2Store:
    """Factors of the places in iSAM2 and in a batch graph, their g2o edges and the estimate.

    ``update_latencies_s`` records the wall time of every iSAM2 update (including
    ``calculateEstimate``)."""

    def __init__(self, *, isam2: Isam2Config, loop: LoopConfig, heading_sigma_rad: float):
        self._isam2_config = isam2
        self._robust = (loop.robust_kernel, loop.robust_kernel_param)
        self._prior_noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([isam2.prior_sigma_xy_m, isam2.prior_sigma_xy_m, isam2.prior_sigma_yaw_rad])
        )
        self.loop_sigmas = np.array([loop.sigma_xy_m, loop.sigma_xy_m, loop.sigma_yaw_rad])
        self._loop_gaussian = gtsam.noiseModel.Diagonal.Sigmas(self.loop_sigmas)
        self._loop_noise = robust_noise(*self._robust, self._loop_gaussian)
        self._heading_sigmas = np.array([_FREE_SIGMA_M, _FREE_SIGMA_M, heading_sigma_rad])
        self._heading_noise = robust_noise(
            *self._robust, gtsam.noiseModel.Diagonal.Sigmas(self._heading_sigmas)
        )
        self._isam = self._new_isam()
        self._factors = gtsam.NonlinearFactorGraph()  # every factor, for the batch pass
        self._loop_factor_index: list[int] = []  # positions of loop factors in _factors
        self._loop_measurements: list[tuple[int, int, np.ndarray]] = []  # (query, match, rel)
        self._edges: list[tuple] = []  # (i, j, dx, dy, dyaw, info) for g2o export
        self._links: dict[tuple[int, int], _PlaceLink] = {}  # re-use factors by (anchor, place)
        self.estimate = np.zeros((0, 3))  # (n, 3) x, y, yaw of every place
        self.update_latencies_s: list[float] = []

    def _new_isam(self) -> gtsam.ISAM2:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self._isam2_config.relinearize_threshold)
        params.relinearizeSkip = self._isam2_config.relinearize_skip
        params.findUnusedFactorSlots = True  # a fused re-use factor takes its predecessor's slot
        return gtsam.ISAM2(params)

    @property
    def n_places(self) -> int:
        """Variables in the graph."""
        return int(self.estimate.shape[0])

    # -- building factors ------------------------------------------------------------------------
    def add_origin(self) -> None:
        """Place 0 at the origin with a tight prior."""
        factors = gtsam.NonlinearFactorGraph()
        factors.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), self._prior_noise))
        values = gtsam.Values()
        values.insert(X(0), gtsam.Pose2())
        self.estimate = np.vstack([self.estimate, np.zeros(3)])
        self.update(factors, values)

    def odometry_factor(
        self, factors: gtsam.NonlinearFactorGraph, anchor: int, n: int, offset, offset_cov
    ) -> None:
        """Add to ``factors`` the odometry factor ``X(anchor) -> X(n)`` (Gaussian covariance)."""
        noise = gtsam.noiseModel.Gaussian.Covariance(offset_cov)
        factors.add(gtsam.BetweenFactorPose2(X(anchor), X(n), gtsam.Pose2(*offset), noise))

    def add_place(
        self,
        factors: gtsam.NonlinearFactorGraph,
        anchor: int,
        guess: np.ndarray,
        offset: np.ndarray,
        offset_cov: np.ndarray,
    ) -> None:
        """Insert the new place ``n_places`` at ``guess`` with ``factors`` (its odometry factor
        and any loop factor) and record the odometry edge from ``anchor``."""
        n = self.n_places
        values = gtsam.Values()
        values.insert(X(n), gtsam.Pose2(*guess))
        self._edges.append((anchor, n, *offset, np.linalg.inv(offset_cov)))
        self.estimate = np.vstack([self.estimate, guess])
        self.update(factors, values)

    def loop_factor(
        self, factors: gtsam.NonlinearFactorGraph, q: int, m: int, rel: np.ndarray
    ) -> None:
        """Add to ``factors`` a robust loop factor: place ``q``'s pose in place ``m``'s frame is
        ``rel``."""
        factors.add(gtsam.BetweenFactorPose2(X(m), X(q), gtsam.Pose2(*rel), self._loop_noise))
        self._edges.append((m, q, *rel, np.diag(1.0 / self.loop_sigmas**2)))
        self._loop_factor_index.append(self._factors.size() + factors.size() - 1)
        self._loop_measurements.append((q, m, np.array(rel, dtype=np.float64)))

    def heading_factor(
        self, factors: gtsam.NonlinearFactorGraph, q: int, m: int, dyaw_rad: float
    ) -> None:
        """Add to ``factors`` a yaw-only constraint: the query's heading is ``dyaw_rad`` from the
        match's (a Pose2 between factor whose position sigmas are so large that only the
        rotation counts)."""
        factors.add(
            gtsam.BetweenFactorPose2(
                X(m), X(q), gtsam.Pose2(0.0, 0.0, dyaw_rad), self._heading_noise
            )
        )
        self._edges.append((m, q, 0.0, 0.0, dyaw_rad, np.diag(1.0 / self._heading_sigmas**2)))

    def ridge_factor(
        self,
        factors: gtsam.NonlinearFactorGraph,
        q: int,
        m: int,
        rel: np.ndarray,
        across_sigma_m: float,
        ridge_yaw_rad: float,
    ) -> None:
        """Add to ``factors`` a heading factor that also fixes the position across a ridge:
        place ``q``'s pose in place ``m``'s frame is ``rel`` to ``across_sigma_m`` across the
        direction ``ridge_yaw_rad`` (match frame) and to the heading sigma in yaw; along the
        ridge the position is free (``_FREE_SIGMA_M``)."""
        # the factor's error is in the query's frame, where the ridge runs at its yaw - rel yaw
        yaw = ridge_yaw_rad - rel[2]
        c, s = np.cos(yaw), np.sin(yaw)
        axes = np.array([[c, -s], [s, c]])  # columns: along, across
        cov = np.zeros((3, 3))
        cov[:2, :2] = axes @ np.diag([_FREE_SIGMA_M**2, across_sigma_m**2]) @ axes.T
        cov[2, 2] = self._heading_sigmas[2] ** 2
        noise = robust_noise(*self._robust, gtsam.noiseModel.Gaussian.Covariance(cov))
        factors.add(gtsam.BetweenFactorPose2(X(m), X(q), gtsam.Pose2(*rel), noise))
        self._edges.append((m, q, *rel, np.linalg.inv(cov)))

    def link_places(self, anchor: int, place: int, meas: np.ndarray, cov: np.ndarray) -> None:
        """The re-use factor ``X(anchor) -> X(place)`` (measurement ``meas``, covariance ``cov``,
        robust); if an earlier re-use joined the same ordered pair, its factor is replaced by the
        fusion of both measurements, in the batch graph, the g2o edges and iSAM2 alike."""
        info = np.linalg.inv(cov)
        link = self._links.get((anchor, place))
        if link is not None:
            meas, info = fuse_measurements(link.measurement, link.information, meas, info)
            cov = np.linalg.inv(info)
        noise = robust_noise(
            *self._robust, gtsam.noiseModel.Gaussian.Covariance(0.5 * (cov + cov.T))
        )
        factor = gtsam.BetweenFactorPose2(X(anchor), X(place), gtsam.Pose2(*meas), noise)
        factors = gtsam.NonlinearFactorGraph()
        factors.add(factor)
        edge = (anchor, place, *meas, info)
        if link is None:
            graph_index, edge_index = self._factors.size(), len(self._edges)
            self._edges.append(edge)
            (isam_index,) = self.update(factors, gtsam.Values())
            self._links[(anchor, place)] = _PlaceLink(
                meas, info, graph_index, edge_index, isam_index
            )
            return
        self._factors.replace(link.graph_index, factor)
        self._edges[link.edge_index] = edge
        (link.isam_index,) = self.update(
            factors, gtsam.Values(), remove=[link.isam_index], to_graph=False
        )
        link.measurement, link.information = meas, info

    # -- optimisation ----------------------------------------------------------------------------
    def update(
        self,
        factors: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        extra: int = 0,
        remove: list[int] | None = None,
        to_graph: bool = True,
    ) -> list[int]:
        """One iSAM2 update (removing the iSAM2 factor slots ``remove``; ``extra`` more update
        calls) and the new estimate; ``factors`` join the batch graph unless ``to_graph`` is
        False. Returns the iSAM2 slots of ``factors``."""
        started = time.perf_counter()
        result = self._isam.update(factors, values, remove or [])
        for _ in range(extra):
            self._isam.update()
        estimate = self._isam.calculateEstimate()
        self.estimate = gtsam.utilities.extractPose2(estimate)[:, :3].reshape(-1, 3).copy()
        self.update_latencies_s.append(time.perf_counter() - started)
        if to_graph:
            self._factors.push_back(factors)
        return list(result.getNewFactorsIndices())

    def marginal_variances(self, node: int) -> tuple[float, float]:
        """Place ``node``'s iSAM2 marginal: the trace of its position block (m^2, rotation
        invariant) and its yaw variance (rad^2)."""
        cov = np.asarray(self._isam.marginalCovariance(X(node)))
        return float(cov[0, 0] + cov[1, 1]), float(cov[2, 2])

    def finish(self) -> None:
        """Batch Levenberg-Marquardt over the whole graph from the iSAM2 estimate (GNC-TLS with
        odometry as known inliers when the robust kernel is "gnc_tls"); iSAM2 is re-seeded."""
        n = self.n_places
        if n == 0:
            log.warning("pose graph has no nodes: nothing to optimise")
            return
        started = time.perf_counter()
        values = self._values()
        if self._robust[0] == "gnc_tls" and self._loop_factor_index:
            graph = self._gaussian_loop_graph()
            params = gtsam.GncLMParams()
            params.setLossType(gtsam.GncLossType.TLS)
            loops = set(self._loop_factor_index)
            params.setKnownInliers([k for k in range(graph.size()) if k not in loops])
            result = gtsam.GncLMOptimizer(graph, values, params).optimize()
        else:
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(self._isam2_config.lm_max_iterations)
            result = gtsam.LevenbergMarquardtOptimizer(self._factors, values, params).optimize()
        self.estimate = gtsam.utilities.extractPose2(result)[:, :3].reshape(n, 3).copy()
        self._isam = self._new_isam()
        self._isam.update(self._factors, result)
        for link in self._links.values():  # the new iSAM2 holds the batch graph's order
            link.isam_index = link.graph_index
        log.info("batch pass over %d nodes: %.3f s", n, time.perf_counter() - started)

    def error(self) -> float:
        """GTSAM objective of the current estimate on every factor (0.5 * sum whitened^2)."""
        return float(self._factors.error(self._values())) if self.n_places else 0.0

    @property
    def n_factors(self) -> int:
        """Factors in the batch graph (the prior included)."""
        return int(self._factors.size())

    @property
    def n_isam2_factors(self) -> int:
        """Factors iSAM2 holds (removed slots not counted)."""
        return int(self._isam.getFactorsUnsafe().nrFactors())

    def to_pose_graph(self) -> PoseGraph2D:
        """The graph for g2o export: current poses, odometry, loop, heading and re-use edges
        (loop edges carry their Gaussian information; the robust kernel is not representable
        in g2o)."""
        edges = np.zeros(len(self._edges), dtype=EDGE_DTYPE)
        for k, e in enumerate(self._edges):
            edges[k] = e
        n = self.n_places
        return PoseGraph2D(np.arange(n, dtype=np.int64), self.estimate.copy(), edges)

    def _values(self) -> gtsam.Values:
        values = gtsam.Values()
        for k, (x, y, th) in enumerate(self.estimate):
            values.insert(X(k), gtsam.Pose2(float(x), float(y), float(th)))
        return values

    def _gaussian_loop_graph(self) -> gtsam.NonlinearFactorGraph:
        graph = gtsam.NonlinearFactorGraph()
        loops = dict(zip(self._loop_factor_index, self._loop_measurements))
        for k in range(self._factors.size()):
            if k in loops:
                q, m, rel = loops[k]
                graph.add(
                    gtsam.BetweenFactorPose2(X(m), X(q), gtsam.Pose2(*rel), self._loop_gaussian)
                )
            else:
                graph.add(self._factors.at(k))
        return graph


__all__ = ["GraphError", "Isam2Store", "X", "robust_noise"]
