"""GTSAM experience pose graph: nodes, odometry, ICP-verified loop closures, robustness, export."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import graph_config

from fusion_slam.config import ConfigError, GraphConfig
from fusion_slam.graph.loop_verify import IcpLoopVerifier, relative_pose, transform_points
from fusion_slam.graph.pose_graph import GraphError, GtsamBackend, X
from fusion_slam.io.g2o import read_g2o, write_g2o
from fusion_slam.types import Keyframe, Proposal, wrap_angle

# -- a small synthetic warehouse: walls, boxes, an elliptic double loop, a forward radar -----------
WALLS = np.array(
    [
        [0, 0, 20, 0], [20, 0, 20, 12], [20, 12, 0, 12], [0, 12, 0, 0],  # room
        [8, 5, 9, 5], [9, 5, 9, 7.5], [9, 7.5, 8, 7.5], [8, 7.5, 8, 5],  # box
        [13, 5.5, 14.5, 5.5], [14.5, 5.5, 14.5, 6.5],  # L
        [4.5, 5.5, 5.0, 6.3], [5.0, 6.3, 4.2, 6.8],  # wedge
        [15, 10.8, 17, 10.8], [2, 1.2, 3.5, 1.2],  # shelves
    ],
    dtype=float,
)  # fmt: skip
ODO_SIGMAS = np.array([0.02, 0.02, 0.01])  # m, m, rad per node step


def scan(pose: np.ndarray, rng: np.random.Generator, n_rays: int = 70, max_range: float = 10.0):
    """Radar-like detections (k, 2) in the body frame: ray hits within +-60 deg and max_range."""
    ang = pose[2] + rng.uniform(-np.pi / 3, np.pi / 3, n_rays)
    d = np.stack([np.cos(ang), np.sin(ang)], 1)  # (r, 2)
    p0, p1 = WALLS[:, :2], WALLS[:, 2:]
    e = p1 - p0  # (s, 2)
    w = p0[None] - pose[None, None, :2]  # (1, s, 2)
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / den
        u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / den
    t = np.where((t > 0.2) & (u >= 0) & (u <= 1) & np.isfinite(t), t, np.inf).min(axis=1)
    keep = t < max_range
    hits = pose[:2] + d[keep] * (t[keep, None] + rng.normal(0, 0.02, (keep.sum(), 1)))
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return (hits - pose[:2]) @ np.array([[c, -s], [s, c]])


def truth_loop(n_laps: float = 2.0, step_m: float = 0.3) -> np.ndarray:
    """Poses (n, 3) along an ellipse (centre 10, 6; semi-axes 7, 4), counter-clockwise."""
    s = np.linspace(0, 2 * np.pi, 4000)
    xy = np.stack([10 + 7 * np.cos(s), 6 + 4 * np.sin(s)], 1)
    per = np.sum(np.hypot(*np.diff(xy, axis=0).T))
    n = int(n_laps * per / step_m)
    arc = np.arange(n) * step_m % per
    cum = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    sk = np.interp(arc, cum, s)
    x, y = 10 + 7 * np.cos(sk), 6 + 4 * np.sin(sk)
    yaw = np.arctan2(4 * np.cos(sk), -7 * np.sin(sk))
    return np.stack([x, y, yaw], 1)


def lap_length(poses: np.ndarray) -> int:
    """Nodes per lap (first return within 0.2 m of the start)."""
    d = np.hypot(*(poses[:, :2] - poses[0, :2]).T)
    return int(np.nonzero((d < 0.2) & (np.arange(d.size) > 20))[0][0])


def in_first_frame(poses: np.ndarray) -> np.ndarray:
    return np.array([relative_pose(poses[0], p) for p in poses])


def odometry(truth: np.ndarray, rng: np.random.Generator, yaw_bias: float = 0.001):
    """Noisy relative poses (n-1, 3) with a yaw bias, like a drifting EKF."""
    rel = np.array([relative_pose(a, b) for a, b in zip(truth[:-1], truth[1:])])
    noise = rng.normal(0, 1, rel.shape) * ODO_SIGMAS
    rel = rel + noise
    rel[:, 2] += yaw_bias
    return rel


def run(truth, rel, scans, config=None, proposals=(), forced=(), reuse=False):
    """Feed a backend node by node; proposals/forced closures are added when the query exists.
    Place re-use is off unless ``reuse`` (these tests address every keyframe as a place), and
    so are the back-end's own proximity proposals (these tests verify the given proposals;
    tests/test_graph_proximity.py has those)."""
    config = config or GraphConfig()
    if reuse:  # a lap here takes 12 s of keyframes
        reuse_cfg = dataclasses.replace(config.reuse, radius_m=0.5, min_age_s=10.0)
    else:
        reuse_cfg = dataclasses.replace(config.reuse, radius_m=0.0)
    loop_cfg = dataclasses.replace(config.loop, proximity_every_nodes=0)
    config = dataclasses.replace(config, reuse=reuse_cfg, loop=loop_cfg)
    b = GtsamBackend(config)
    cov = np.diag(ODO_SIGMAS**2)
    by_query = {}
    for p in proposals:
        by_query.setdefault(p.query, []).append(p)
    forced_by_query = {}
    for q, m, r in forced:
        forced_by_query.setdefault(q, []).append((m, r))
    for k in range(truth.shape[0]):
        delta = np.zeros(3) if k == 0 else rel[k - 1]
        assert b.add_keyframe(Keyframe(k * 100_000, delta, cov, None, scans[k])) == k
        if not b.keeps_keyframe(k):
            continue
        if k in by_query:
            b.add_proposals(by_query[k])
        for m, r in forced_by_query.get(k, []):
            b.add_loop_closure(k, m, r)
    return b


def ate(est: np.ndarray, truth_local: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - truth_local[:, :2]) ** 2, axis=1))))


@pytest.fixture(scope="module")
def world():
    rng = np.random.default_rng(7)
    truth = truth_loop(2.0)
    scans = [scan(p, rng) for p in truth]
    rel = odometry(truth, rng)
    return truth, rel, scans, lap_length(truth)


# -- nodes and odometry -----------------------------------------------------------------------
def test_wants_keyframe_thresholds():
    b = GtsamBackend(graph_config(keyframe={"distance_m": 0.3, "angle_deg": 15}))
    assert b.wants_keyframe(np.zeros(3))  # the first node
    b.add_keyframe(Keyframe(0, np.zeros(3), np.eye(3), None))
    assert not b.wants_keyframe(np.array([0.2, 0.1, 0.1]))
    assert b.wants_keyframe(np.array([0.25, 0.2, 0.0]))
    assert b.wants_keyframe(np.array([0.0, 0.0, np.deg2rad(16)]))
    assert b.wants_keyframe(np.array([0.0, 0.0, -np.deg2rad(16)]))


def test_odometry_chain_composes(world):
    truth, rel, scans, _ = world
    b = run(truth[:30], rel[:29], scans[:30])
    poses = b.node_poses()
    assert poses.shape == (30, 3)
    np.testing.assert_allclose(poses[0], 0, atol=1e-9)
    # Without closures the estimate is the composed odometry.
    acc = np.zeros(3)
    for r in rel[:29]:
        acc = transform_points(r[None, :2], acc)[0].tolist() + [wrap_angle(acc[2] + r[2])]
        acc = np.array(acc)
    np.testing.assert_allclose(poses[-1], acc, atol=1e-6)
    np.testing.assert_array_equal(b.node_times_us(), np.arange(30) * 100_000)
    assert len(b.update_latencies_s) == 30


# -- loop closures ------------------------------------------------------------------------------
def test_icp_verifies_true_and_rejects_false_proposals(world):
    truth, rel, scans, lap = world
    n = truth.shape[0]
    rng = np.random.default_rng(1)
    true_q = list(range(lap + 5, n, 8))
    proposals = [Proposal(q, q - lap, 0.9) for q in true_q]
    false = []
    for q in true_q[::2]:
        far = [j for j in range(q - 30) if np.hypot(*(truth[j, :2] - truth[q, :2])) > 9.0]
        false.append(Proposal(q, int(rng.choice(far)), 0.8))
    b = run(truth, rel, scans, proposals=proposals + false)
    log = b.closure_log()
    assert len(log) == len(proposals) + len(false)
    verdict = {(d.query, d.match): d for d in log}
    n_true_ok = sum(verdict[(p.query, p.match)].accepted for p in proposals)
    n_false_ok = sum(verdict[(p.query, p.match)].accepted for p in false)
    print(f"true accepted {n_true_ok}/{len(proposals)}, false accepted {n_false_ok}/{len(false)}")
    assert n_true_ok >= 0.7 * len(proposals)
    assert n_false_ok == 0
    # a true proposal that is not accepted is an ambiguous place (a stretch of the loop whose
    # submap is a corridor: which ones depends on the last bit of the CPU's trigonometry),
    # and its registration still measures the relative heading and the position across it
    for p in proposals:
        d = verdict[(p.query, p.match)]
        if d.accepted:
            continue
        assert d.heading_only and d.ridge, d.reason
        true_rel = relative_pose(truth[p.match], truth[p.query])
        assert abs(wrap_angle(d.dyaw_rad - true_rel[2])) < math.radians(2.0)
        normal = np.array([-math.sin(d.ridge_yaw_rad), math.cos(d.ridge_yaw_rad)])
        err_xy = np.array([d.dx_m, d.dy_m]) - true_rel[:2]
        assert abs(err_xy @ normal) < 3 * d.sigma_across_m
    for d in log:
        assert d.reason and d.query_t_us == d.query * 100_000
        if d.accepted:
            assert d.fitness >= 0.5 and d.rmse_m <= 0.15
    b.finish()
    local = in_first_frame(truth)
    odo_only = run(truth, rel, scans)
    err_slam, err_odo = ate(b.node_poses(), local), ate(odo_only.node_poses(), local)
    print(f"ATE odometry {err_odo:.2f} m -> verified closures {err_slam:.2f} m")
    assert err_slam < 0.5 * err_odo


def test_false_closures_do_not_hurt_with_dcs(world):
    """10 % forced false closures: the final error stays within 10 % of the clean run's."""
    truth, rel, scans, lap = world
    rng = np.random.default_rng(3)
    n = truth.shape[0]
    local = in_first_frame(truth)
    true = []
    for q in range(lap, n, 3):
        r = relative_pose(truth[q - lap], truth[q]) + rng.normal(0, 1, 3) * [0.03, 0.03, 0.01]
        true.append((q, q - lap, r))
    n_false = int(round(len(true) / 9))  # 10 % of all closures
    false = []
    for q in rng.choice(np.arange(40, n), n_false, replace=False):
        m = int(rng.integers(0, q - 20))
        false.append((int(q), m, np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0])))
    clean = run(truth, rel, scans, forced=true)
    dirty = run(truth, rel, scans, forced=true + false)
    plain = run(
        truth, rel, scans, graph_config(loop={"robust_kernel": "none"}), forced=true + false
    )
    for b in (clean, dirty, plain):
        b.finish()
    e_clean, e_dirty, e_plain = (ate(b.node_poses(), local) for b in (clean, dirty, plain))
    print(
        f"{len(true)} true + {n_false} false closures: ATE clean {e_clean:.3f} m, "
        f"DCS {e_dirty:.3f} m, plain L2 {e_plain:.3f} m"
    )
    assert e_dirty <= 1.1 * e_clean
    assert e_plain > e_dirty  # the kernel is what protects the graph


def test_gnc_tls_finish_rejects_false_closures(world):
    truth, rel, scans, lap = world
    rng = np.random.default_rng(4)
    local = in_first_frame(truth)
    n = truth.shape[0]
    true = [(q, q - lap, relative_pose(truth[q - lap], truth[q])) for q in range(lap, n, 6)]
    false = [(int(q), int(q) - 60, np.zeros(3)) for q in rng.choice(np.arange(80, n), 3, False)]
    clean = run(truth, rel, scans, graph_config(loop={"robust_kernel": "gnc_tls"}), forced=true)
    dirty = run(
        truth, rel, scans, graph_config(loop={"robust_kernel": "gnc_tls"}), forced=true + false
    )
    clean.finish()
    dirty.finish()
    assert ate(dirty.node_poses(), local) <= 1.1 * ate(clean.node_poses(), local) + 0.01


def test_duplicate_proposal_is_logged_not_reinserted(world):
    truth, rel, scans, lap = world
    q = lap + 5
    b = run(truth[: q + 1], rel[:q], scans[: q + 1])
    b.add_proposals([Proposal(q, q - lap, 0.9)])
    first = b.closure_log()[0]
    assert first.accepted, first.reason  # else there is nothing to duplicate
    n_factors = b.store.n_factors
    b.add_proposals([Proposal(q, q - lap, 0.9)])
    assert b.closure_log()[-1].reason == "duplicate"
    assert not b.closure_log()[-1].accepted
    assert b.store.n_factors == n_factors


def test_to_pose_graph_round_trips_through_g2o(world, tmp_path):
    truth, rel, scans, lap = world
    b = run(
        truth[: lap + 10], rel[: lap + 9], scans[: lap + 10], forced=[(lap + 2, 2, np.zeros(3))]
    )
    g = b.to_pose_graph()
    g.validate()
    assert g.ids.size == lap + 10 and g.edges.size == lap + 10
    write_g2o(g, tmp_path / "exp.g2o")
    back = read_g2o(tmp_path / "exp.g2o")
    np.testing.assert_allclose(back.poses, g.poses, atol=1e-6)


# -- bad input ----------------------------------------------------------------------------------
def test_bad_keyframes_are_clear_errors():
    b = GtsamBackend(GraphConfig())
    b.add_keyframe(Keyframe(1000, np.zeros(3), np.eye(3), None))
    with pytest.raises(GraphError, match="not positive definite"):
        b.add_keyframe(Keyframe(2000, np.ones(3), np.diag([1.0, 1.0, 0.0]), None))
    with pytest.raises(GraphError, match="NaN"):
        b.add_keyframe(Keyframe(2000, np.ones(3), np.diag([1.0, np.nan, 1.0]), None))
    with pytest.raises(GraphError, match="finite"):
        b.add_keyframe(Keyframe(2000, np.array([np.nan, 0, 0]), np.eye(3), None))
    with pytest.raises(GraphError, match="before the last node"):
        b.add_keyframe(Keyframe(500, np.ones(3), np.eye(3), None))
    with pytest.raises(GraphError, match="NaN radar points"):
        b.add_keyframe(Keyframe(3000, np.ones(3), np.eye(3), None, np.full((2, 2), np.nan)))
    with pytest.raises(GraphError, match="does not exist"):
        b.add_proposals([Proposal(0, 5, 1.0)])
    with pytest.raises(GraphError, match="itself"):
        b.add_loop_closure(0, 0, np.zeros(3))
    with pytest.raises(GraphError, match="finite"):
        b.wants_keyframe(np.array([np.nan, 0, 0]))
    with pytest.raises(ConfigError, match="robust_kernel"):
        graph_config(loop={"robust_kernel": "tukey"})


def test_empty_graph_is_harmless():
    b = GtsamBackend(GraphConfig())
    b.finish()
    assert b.node_poses().shape == (0, 3)
    assert b.to_pose_graph().ids.size == 0


def test_verifier_rejects_sparse_submaps():
    v = IcpLoopVerifier.from_config(GraphConfig())
    assert v.min_inliers == 40
    poses = np.zeros((2, 3))
    res = v.verify(1, 0, poses, [np.zeros((3, 2)), np.zeros((3, 2))])
    assert not res.accepted and "too few points" in res.reason


def test_oldest_match_is_tried_first():
    """Of a node's proposals the oldest match is verified first (laps tie to the first visit)."""
    from fusion_slam.graph.loop_verify import VerificationResult

    class AcceptAll:
        def verify(self, query, match, poses, points, gate_m=None):
            return VerificationResult(True, "ok", np.zeros(3))

    b = GtsamBackend(GraphConfig(), verifier=AcceptAll())
    for k in range(60):
        delta = np.zeros(3) if k == 0 else np.array([0.3, 0.0, 0.0])
        b.add_keyframe(Keyframe(k * 100_000, delta, np.diag(ODO_SIGMAS**2), None))
    b.add_proposals([Proposal(59, 40, 0.95), Proposal(59, 5, 0.7), Proposal(59, 20, 0.8)])
    log = b.closure_log()
    assert [(d.match, d.accepted) for d in log] == [(5, True), (20, False), (40, False)]
    assert log[1].reason == "node already closed"


# -- place re-use on revisits ---------------------------------------------------------------------
def test_revisits_reuse_places_after_a_closure(world):
    """One closure on the second lap localises the graph; the keyframes after it re-use the first
    lap's places (registered, within 0.3 m of the truth), and the estimate stays as good."""
    truth, rel, scans, lap = world
    n = truth.shape[0]
    q = lap + 5
    forced = [(q, 5, relative_pose(truth[5], truth[q]))]
    with_reuse = run(truth, rel, scans, forced=forced, reuse=True)
    without = run(truth, rel, scans, forced=forced)
    n_reused = sum(not with_reuse.keeps_keyframe(k) for k in range(n))
    print(f"{n} keyframes: {with_reuse.n_places} places, {n_reused} re-used")
    assert with_reuse.n_places == n - n_reused
    assert n_reused > 0.6 * (n - q)  # most of the second lap re-uses the first
    assert with_reuse.node_poses().shape == (n, 3)
    assert np.array_equal(with_reuse.node_times_us(), np.arange(n) * 100_000)
    registered = with_reuse.place_reuses()
    confirming = registered["new_place"] == 1
    # the first reuse_confirmations registrations close new places, then re-use starts
    n_confirm = GraphConfig().reuse.confirmations
    assert n_confirm > 0 and np.array_equal(np.flatnonzero(confirming), np.arange(n_confirm))
    for t_us in registered["t_us"][confirming]:
        k = int(t_us) // 100_000
        assert with_reuse.keeps_keyframe(k) and k in with_reuse.gate.ties  # a place, closed
    reuses = registered[~confirming]
    assert reuses.shape == (n_reused,)
    assert np.array_equal(registered["place_t_us"], registered["place"] * 100_000)
    errors = []
    for t_us, place_kf, _, dx, dy, dyaw, _ in registered:
        k, p = int(t_us) // 100_000, int(place_kf)
        assert with_reuse.keeps_keyframe(p) and p < lap
        err = relative_pose(relative_pose(truth[p], truth[k]), np.array([dx, dy, dyaw]))
        errors.append((np.hypot(err[0], err[1]), abs(err[2])))
    errors = np.asarray(errors)
    print(f"registered offsets vs truth: median {np.median(errors, 0)}, max {errors.max(0)}")
    # (this test's odometry is far noisier than the EKF's: 0.6 deg per step)
    assert np.median(errors[:, 0]) < 0.15 and errors[:, 0].max() < 0.5
    assert errors[:, 1].max() < np.deg2rad(6)
    reused = next(k for k in range(n) if not with_reuse.keeps_keyframe(k))
    assert with_reuse.node_points(reused).shape == (0, 2)
    with pytest.raises(GraphError, match="re-used a place"):  # a match must hold a code
        with_reuse.add_proposals([Proposal(n - 1, reused, 0.9)])
    # a re-used keyframe may still propose; against its own place it is logged, not verified
    first = reuses[0]
    query = int(np.searchsorted(with_reuse.node_times_us(), first["t_us"]))
    n_log = len(with_reuse.closure_log())
    with_reuse.add_proposals([Proposal(query, int(first["place"]), 0.9)])
    decision = with_reuse.closure_log()[n_log]
    assert not decision.accepted and decision.reason == "re-used place"
    for b in (with_reuse, without):
        b.finish()
    local = in_first_frame(truth)
    e_reuse, e_plain = ate(with_reuse.node_poses(), local), ate(without.node_poses(), local)
    print(f"ATE with re-use {e_reuse:.3f} m, without {e_plain:.3f} m")
    assert e_reuse <= 1.1 * e_plain + 0.02


@pytest.mark.parametrize("confirmations", [0, 3])
def test_reuse_waits_for_confirmations(world, confirmations):
    """With ``reuse_confirmations`` = c the first c registrations after the localising closure
    make new places, each closed to its old place; from the next one on keyframes re-use."""
    truth, rel, scans, lap = world
    q = lap + 5
    config = graph_config(reuse={"confirmations": confirmations})
    b = run(
        truth, rel, scans, config, forced=[(q, 5, relative_pose(truth[5], truth[q]))], reuse=True
    )
    rows = b.place_reuses()
    assert np.array_equal(rows["new_place"][: confirmations + 1], [1] * confirmations + [0])
    first = int(rows["t_us"][confirmations]) // 100_000  # the first re-use
    assert all(b.keeps_keyframe(k) for k in range(first))
    assert not b.keeps_keyframe(first)
    with pytest.raises(ConfigError, match="graph.reuse.confirmations"):
        graph_config(reuse={"confirmations": -1})


def test_no_reuse_without_localisation(world):
    """Without a closure the drifted estimate is never trusted to re-use a place."""
    truth, rel, scans, lap = world
    b = run(truth, rel, scans, reuse=True)
    assert b.n_places == truth.shape[0]
    assert b.place_reuses().shape == (0,)


def test_reuse_bounds_the_graph_over_laps():
    """Four laps make about as many places as one and a half (the graph grows with the area), a
    pair of places is joined by at most its odometry factor and one (fused) re-use factor, so the
    factors do not grow with the laps either, and the estimate is no worse than the graph of every
    keyframe with the same closures."""
    rng = np.random.default_rng(11)
    truth = truth_loop(4.0)
    scans = [scan(p, rng) for p in truth]
    rel = odometry(truth, rng)
    lap = lap_length(truth)
    forced = [(q, q - lap, relative_pose(truth[q - lap], truth[q])) for q in range(lap, lap + 9, 4)]
    b = run(truth, rel, scans, forced=forced, reuse=True)
    plain = run(truth, rel, scans, forced=forced)
    print(f"{truth.shape[0]} keyframes over 4 laps ({lap} per lap): {b.n_places} places")
    assert b.n_places < 1.5 * lap
    edges = b.to_pose_graph().edges
    _, joins = np.unique(np.stack([edges["i"], edges["j"]], 1), axis=0, return_counts=True)
    print(f"{edges.size} factors, at most {joins.max()} per pair of places")
    assert joins.max() <= 2 and edges.size < 0.7 * truth.shape[0]  # one per keyframe unfused
    assert b.store.n_isam2_factors == b.store.n_factors == edges.size + 1  # + the prior
    b.finish()
    plain.finish()
    local = in_first_frame(truth)
    e_reuse, e_plain = ate(b.node_poses(), local), ate(plain.node_poses(), local)
    print(f"ATE with re-use {e_reuse:.3f} m, without {e_plain:.3f} m")
    assert e_reuse <= 1.1 * e_plain + 0.02


def test_se2_covariance_composition_matches_monte_carlo():
    """``compose_covariance`` is GTSAM's right-perturbation composition (checked by sampling)."""
    import gtsam

    from fusion_slam.graph.se2 import compose_covariance

    rng = np.random.default_rng(5)
    a, b = np.array([1.0, -0.5, 0.7]), np.array([0.4, 0.2, -0.3])
    cov_a, cov_b = np.diag([0.02, 0.01, 0.004]), np.diag([0.005, 0.015, 0.002])
    pa, pb = gtsam.Pose2(*a), gtsam.Pose2(*b)
    mean = pa.compose(pb)
    xi = []
    for _ in range(20_000):
        na = pa.retract(rng.multivariate_normal(np.zeros(3), cov_a))
        nb = pb.retract(rng.multivariate_normal(np.zeros(3), cov_b))
        xi.append(mean.localCoordinates(na.compose(nb)))
    sampled = np.cov(np.asarray(xi).T)
    np.testing.assert_allclose(compose_covariance(cov_a, b, cov_b), sampled, atol=1.5e-3)


def test_fused_measurement_costs_what_both_factors_cost():
    """One between factor on ``fuse_measurements(z1, I1, z2, I2)`` has the optimum and the
    curvature of the two factors on ``z1`` and ``z2``; a measurement fused with itself keeps its
    value and doubles its information."""
    import gtsam

    from fusion_slam.graph.se2 import fuse_measurements

    z1, z2 = np.array([2.0, 0.5, 0.3]), np.array([2.03, 0.48, 0.31])
    info1 = np.linalg.inv(np.diag([0.02, 0.01, 0.004]) ** 2)
    info2 = np.linalg.inv(np.array([[4e-4, 1e-4, 0.0], [1e-4, 2e-4, 0.0], [0.0, 0.0, 3e-5]]))
    z, info = fuse_measurements(z1, info1, z2, info2)

    def solve(measurements):
        graph = gtsam.NonlinearFactorGraph()
        graph.add(
            gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6))
        )
        for m, i in measurements:
            noise = gtsam.noiseModel.Gaussian.Information(i)
            graph.add(gtsam.BetweenFactorPose2(X(0), X(1), gtsam.Pose2(*m), noise))
        values = gtsam.Values()
        values.insert(X(0), gtsam.Pose2())
        values.insert(X(1), gtsam.Pose2(*z1))
        result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
        pose = result.atPose2(X(1))
        cov = gtsam.Marginals(graph, result).marginalCovariance(X(1))
        return np.array([pose.x(), pose.y(), pose.theta()]), cov

    both, cov_both = solve([(z1, info1), (z2, info2)])
    fused, cov_fused = solve([(z, info)])
    np.testing.assert_allclose(fused, both, atol=1e-9)
    np.testing.assert_allclose(cov_fused, cov_both, rtol=1e-6, atol=1e-15)
    np.testing.assert_allclose(z, both, atol=1e-9)
    same, doubled = fuse_measurements(z1, info1, z1, info1)
    np.testing.assert_allclose(same, z1, atol=1e-12)
    np.testing.assert_allclose(doubled, 2 * info1)


def test_a_missed_registration_keeps_reusing(world, monkeypatch):
    """While localised, a keyframe whose registration fails becomes a place and the next ones
    re-use again at once; only a lapse longer than ``reuse_track_nodes`` (localisation lost,
    then regained by a closure) asks for new confirmations."""
    from fusion_slam.graph.place_reuse import PlaceReuse

    truth, rel, scans, lap = world
    c = 3
    config = graph_config(reuse={"confirmations": c, "radius_m": 0.5, "min_age_s": 10.0})
    real_register = PlaceReuse.register
    now = {"k": 0}
    failing: set[int] = set()

    def register(self, *args, **kwargs):
        res = real_register(self, *args, **kwargs)
        return dataclasses.replace(res, accepted=False) if now["k"] in failing else res

    monkeypatch.setattr(PlaceReuse, "register", register)

    def fly(closures):
        b = GtsamBackend(config)
        for k in range(truth.shape[0]):
            now["k"] = k
            delta = np.zeros(3) if k == 0 else rel[k - 1]
            b.add_keyframe(Keyframe(k * 100_000, delta, np.diag(ODO_SIGMAS**2), None, scans[k]))
            if k in closures:
                b.add_loop_closure(k, k - lap, relative_pose(truth[k - lap], truth[k]))
        return b

    q = lap + 5
    rows = fly({q}).place_reuses()
    first = int(rows["t_us"][c]) // 100_000  # the first re-use, after c confirmations
    assert np.array_equal(rows["new_place"][: c + 1], [1] * c + [0])
    miss = first + 3
    track = config.reuse.track_nodes
    lapse = range(first + 10, first + 10 + track + 3)  # longer than the track: lost
    regained = lapse[-1] + 1
    failing.update([miss, *lapse])
    b = fly({q, regained})
    rows = b.place_reuses()
    kf = rows["t_us"] // 100_000
    assert b.keeps_keyframe(miss) and miss not in kf  # a place, odometry only
    after_miss = rows["new_place"][(kf > miss) & (kf < lapse[0])]
    assert after_miss.size >= 3 and not after_miss.any()  # re-use goes on: no confirmations
    assert all(b.keeps_keyframe(k) for k in lapse)
    assert not ((kf >= lapse[0]) & (kf <= regained)).any()  # lost: no registration tried
    again = rows["new_place"][kf > regained]
    assert np.array_equal(again[: c + 1], [1] * c + [0])  # regained: confirm again


def test_place_reuse_rows_are_handed_off(world):
    """``place_reuses(start)`` counts from the first row; ``forget_place_reuses`` drops the rows
    a consumer took, and ``forget_log`` the verdicts, without changing what comes next."""
    truth, rel, scans, lap = world
    q = lap + 5
    b = run(truth, rel, scans, forced=[(q, 5, relative_pose(truth[5], truth[q]))], reuse=True)
    rows = b.place_reuses()
    n, k = b.n_place_reuses, rows.size // 2
    assert n == rows.size > 10
    b.forget_place_reuses(k)
    assert np.array_equal(b.place_reuses(k), rows[k:]) and b.n_place_reuses == n
    with pytest.raises(ValueError, match="handed off"):
        b.place_reuses(0)
    n_log = len(b.closure_log())
    b.forget_log(n_log)
    b.add_proposals([Proposal(truth.shape[0] - 1, 3, 0.9)])
    assert len(b.closure_log(n_log)) == 1 and b.closure_log(n_log)[0].query == truth.shape[0] - 1
