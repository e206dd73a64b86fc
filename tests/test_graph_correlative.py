"""Correlative scan matching, place ambiguity on aliased aisles, yaw-only heading factors and
ridge factors."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from helpers import graph_config
from test_graph_pose_graph import ODO_SIGMAS, in_first_frame, odometry, scan, truth_loop

from fusion_slam.config import ConfigError, GraphConfig
from fusion_slam.graph.correlative import CorrelativeError, correlative_search, likelihood_field
from fusion_slam.graph.isam2_store import Isam2Store
from fusion_slam.graph.loop_verify import IcpLoopVerifier, relative_pose, ridge_axes
from fusion_slam.graph.pose_graph import GtsamBackend
from fusion_slam.types import Keyframe, Proposal, wrap_angle


def sample_segments(segments, spacing_m: float, rng: np.random.Generator, noise_m: float = 0.03):
    """Noisy points every ``spacing_m`` along segments (x0, y0, x1, y1)."""
    out = []
    for x0, y0, x1, y1 in segments:
        n = max(2, int(math.hypot(x1 - x0, y1 - y0) / spacing_m))
        s = rng.uniform(0, 1, n)[:, None]
        out.append(np.array([x0, y0]) + s * np.array([x1 - x0, y1 - y0]))
    pts = np.concatenate(out)
    return pts + rng.normal(0, noise_m, pts.shape)


def in_frame(points_world: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World points seen from ``pose`` (x, y, yaw): body-frame coordinates."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (points_world - pose[:2]) @ np.array([[c, -s], [s, c]])


ROOM = [
    [0, 0, 12, 0], [12, 0, 12, 9], [12, 9, 0, 9], [0, 9, 0, 0],
    [4, 3, 5, 3], [5, 3, 5, 5.5], [5, 5.5, 4, 5.5],  # box
    [8, 6, 10, 6], [10, 6, 10, 7.5],  # L
]  # fmt: skip
PITCH_M = 3.5  # rack pitch: aisle centres 3.5 m apart, racks 1.0 m deep
RACKS = [
    [0, y, 14, y] for k in range(-3, 4) for y in (k * PITCH_M - 1.25, k * PITCH_M + 1.25)
]  # fmt: skip


def search(src, dst, seed, **changes):
    """``correlative_search`` with the settings the loop verifier gives it (GraphConfig's)."""
    loop = GraphConfig().loop
    settings = dict(
        window_m=loop.search_window_m,
        yaw_window_rad=math.radians(loop.search_yaw_deg),
        yaw_step_rad=math.radians(loop.search_yaw_step_deg),
        resolution_m=loop.search_resolution_m,
        sigma_m=loop.search_resolution_m,
        separation_m=loop.ambiguity_separation_m,
        near_ratio=loop.max_ambiguity,
    )
    return correlative_search(src, dst, seed, **{**settings, **changes})


def test_search_recovers_a_known_relative_pose():
    rng = np.random.default_rng(0)
    world = sample_segments(ROOM, 0.05, rng)
    match_pose = np.array([6.0, 4.5, 0.3])
    query_pose = np.array([6.9, 3.8, 0.3 + math.radians(9)])
    dst = in_frame(world, match_pose)
    src = in_frame(sample_segments(ROOM, 0.05, rng), query_pose)
    truth = relative_pose(match_pose, query_pose)
    res = search(src, dst, np.zeros(3), window_m=3.0, yaw_window_rad=math.radians(15))
    assert np.hypot(*(res.best_xyyaw[:2] - truth[:2])) < 0.2
    assert abs(wrap_angle(res.best_xyyaw[2] - truth[2])) < math.radians(1.5)
    assert res.best_score > 0.6
    assert res.ambiguity < 0.8  # a room with a box is one place


def brute_force_best(src, dst, seed, window_m, yaws, res):
    """Best mean field score over every translation of the search grid within ``window_m`` of
    the seed, at each rotation of ``yaws``, summed point by point (no FFT)."""
    pad = 3.0 * res
    lo, hi = dst.min(axis=0), dst.max(axis=0)
    origin = lo - pad
    shape = tuple(np.ceil((hi + pad - origin) / res).astype(int) + 1)
    field = likelihood_field(dst, origin, shape, res, res)
    best = -1.0
    for yaw in yaws:
        c, s = math.cos(yaw), math.sin(yaw)
        moved = src @ np.array([[c, s], [-s, c]])
        s_origin = np.floor(moved.min(axis=0) / res) * res
        cells = np.floor((moved - s_origin) / res).astype(int)
        # translations t = origin - s_origin + k res put raster cell u on field cell u + k
        k0 = np.ceil((seed[:2] - window_m - origin + s_origin) / res - 1e-9).astype(int)
        k1 = np.floor((seed[:2] + window_m - origin + s_origin) / res + 1e-9).astype(int)
        for kx in range(k0[0], k1[0] + 1):
            for ky in range(k0[1], k1[1] + 1):
                f = cells + [kx, ky]
                ok = np.all((f >= 0) & (f < shape), axis=1)
                best = max(best, field[f[ok, 0], f[ok, 1]].sum() / src.shape[0])
    return best


def test_search_scores_are_the_direct_sums_over_the_window():
    """The FFT correlation (circular, shorter than the linear length) gives the same best score
    as summing the field point by point over every translation of the window, including
    windows that reach past the target's edges."""
    rng = np.random.default_rng(11)
    room = sample_segments(ROOM, 0.1, rng)
    for seed in ([1.0, 0.5, 0.1], [6.0, 4.5, -0.2], [11.0, 8.0, 0.0]):
        seed = np.array(seed)
        src = in_frame(room, seed)[rng.random(room.shape[0]) < 0.5]
        src = src + rng.normal(0, 0.02, src.shape)
        yaw_window, yaw_step = math.radians(4.0), math.radians(2.0)
        found = search(src, room, seed, window_m=1.5, yaw_window_rad=yaw_window,
                       yaw_step_rad=yaw_step)  # fmt: skip
        yaws = seed[2] + yaw_step * np.arange(-2, 3)
        res = GraphConfig().loop.search_resolution_m
        want = brute_force_best(src, room, seed, 1.5, yaws, res)
        assert found.best_score == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_parallel_aisles_are_ambiguous_places():
    rng = np.random.default_rng(1)
    match_pose = np.array([7.0, 0.0, 0.0])
    query_pose = np.array([7.2, PITCH_M, 0.05])  # the next aisle over
    dst = in_frame(sample_segments(RACKS, 0.05, rng), match_pose)
    src = in_frame(sample_segments(RACKS, 0.05, rng), query_pose)
    src = src[np.hypot(*src.T) < 6.0]  # what a 6 m sensor sees from the aisle
    res = search(src, dst, np.zeros(3), window_m=4.5, separation_m=1.0)
    assert res.ambiguity > 0.9
    # whichever aisle wins, the relative heading is right
    assert abs(wrap_angle(res.best_xyyaw[2] - 0.05)) < math.radians(1.5)


def test_search_rejects_bad_input():
    pts = np.random.default_rng(0).uniform(0, 5, (50, 2))
    with pytest.raises(CorrelativeError, match="points in both"):
        search(np.zeros((0, 2)), pts, np.zeros(3))
    bad = pts.copy()
    bad[3, 0] = np.nan
    with pytest.raises(CorrelativeError, match="NaN"):
        search(bad, pts, np.zeros(3))
    with pytest.raises(CorrelativeError, match="> 0"):
        search(pts, pts, np.zeros(3), resolution_m=0.0)
    with pytest.raises(CorrelativeError, match="does not overlap"):
        search(pts, pts, np.array([50.0, 0.0, 0.0]), window_m=2.0)


def test_verifier_turns_an_aliased_aisle_into_a_heading_measurement():
    rng = np.random.default_rng(2)
    match_pose = np.array([7.0, 0.0, 0.0])
    query_pose = np.array([7.3, PITCH_M, math.radians(4)])
    dst = in_frame(sample_segments(RACKS, 0.04, rng), match_pose)
    src = in_frame(sample_segments(RACKS, 0.04, rng), query_pose)
    src = src[np.hypot(*src.T) < 6.0]
    seed = np.array([0.3, 0.2, 0.0])  # odometry believes it is the same aisle
    on = IcpLoopVerifier.from_config(GraphConfig())
    res = on.register(src, dst, seed, correction_gate_m=1.0)
    assert not res.accepted and res.heading_only
    assert res.reason.startswith("heading only (ambiguous place")
    assert abs(wrap_angle(res.relative_xyyaw[2] - query_pose[2])) < math.radians(1.0)
    off = IcpLoopVerifier.from_config(graph_config(heading={"sigma_rad": 0.0}))
    res_off = off.register(src, dst, seed, correction_gate_m=1.0)
    assert not res_off.accepted and not res_off.heading_only


def test_heading_factors_remove_gyro_drift():
    """Revisits whose place the gate rejects still fix the heading: the drifted double loop's
    yaw error drops and the heading factors are logged as such (not as accepted closures)."""
    rng = np.random.default_rng(7)
    truth = truth_loop(2.0)
    scans = [scan(p, rng) for p in truth]
    rel = odometry(truth, rng, yaw_bias=0.0015)
    d = np.hypot(*(truth[:, None, :2] - truth[None, :, :2]).transpose(2, 0, 1))
    pairs = [(q, int(np.argmin(d[q, : q - 60]))) for q in range(100, truth.shape[0], 3)]
    proposals = {q: [Proposal(q, m, 0.9)] for q, m in pairs if d[q, m] < 0.5}
    # a gate so tight that no place passes: only heading factors can enter
    tight = dict(min_gate_m=1e-3, gate_sigmas=1e-3)

    def run(config: GraphConfig) -> GtsamBackend:
        b = GtsamBackend(config)
        cov = np.diag(ODO_SIGMAS**2)
        for k in range(truth.shape[0]):
            delta = np.zeros(3) if k == 0 else rel[k - 1]
            b.add_keyframe(Keyframe(k * 100_000, delta, cov, None, scans[k]))
            b.add_proposals(proposals.get(k, []))
        b.finish()
        return b

    def yaw_rms(b: GtsamBackend) -> float:
        local = in_first_frame(truth)
        return float(np.sqrt(np.mean(wrap_angle(b.node_poses()[:, 2] - local[:, 2]) ** 2)))

    with_heading = run(graph_config(loop=tight))
    without = run(graph_config(loop=tight, heading={"sigma_rad": 0.0}))
    log = with_heading.closure_log()
    assert not any(c.accepted for c in log)
    assert with_heading.n_heading_factors == sum(c.heading_only for c in log) >= 10
    assert without.n_heading_factors == 0 and not any(c.heading_only for c in without.closure_log())
    print(
        f"yaw RMS {math.degrees(yaw_rms(without)):.2f} -> {math.degrees(yaw_rms(with_heading)):.2f} deg"
    )
    assert yaw_rms(with_heading) < 0.3 * yaw_rms(without)
    # a heading factor exports as a g2o edge with a yaw-only information
    heading_edges = [e for e in with_heading.to_pose_graph().edges if e["j"] != e["i"] + 1]
    assert heading_edges and all(e["info"][0, 0] < 1e-5 for e in heading_edges)


def test_bad_search_config_names_the_parameter():
    with pytest.raises(ConfigError, match="graph.loop.max_ambiguity"):
        graph_config(loop={"max_ambiguity": 0.0})
    with pytest.raises(ConfigError, match="graph.heading.sigma_rad"):
        graph_config(heading={"sigma_rad": -0.1})
    with pytest.raises(ConfigError, match="graph.loop.search_resolution_m"):
        graph_config(loop={"search_resolution_m": 0.0})


# -- ridges: places determined across a corridor and not along it ---------------------------------
CORRIDOR = [[-15, -1.0, 15, -1.0], [-15, 1.0, 15, 1.0]]  # two walls 2 m apart, 30 m long


def corridor_pair(rng, along_m: float, across_m: float, yaw_rad: float = 0.0):
    """Corridor submaps seen from two poses ``along_m`` / ``across_m`` apart (match at the
    origin): (src in the query frame, dst, truth)."""
    query_pose = np.array([along_m, across_m, yaw_rad])
    dst = sample_segments(CORRIDOR, 0.05, rng)
    dst = dst[np.abs(dst[:, 0]) < 6.0]
    src = in_frame(sample_segments(CORRIDOR, 0.05, rng), query_pose)
    src = src[np.abs(src[:, 0]) < 6.0]
    return src, dst, relative_pose(np.zeros(3), query_pose)


def test_the_spread_of_a_corridor_is_a_ridge_along_it_and_a_room_is_a_blob():
    rng = np.random.default_rng(3)
    src, dst, _ = corridor_pair(rng, 1.5, 0.1)
    res = search(src, dst, np.zeros(3))
    across_m, along_m, yaw = ridge_axes(res.spread_cov_xy)
    assert res.ambiguity > 0.9  # every shift along the corridor fits
    # along, the overlap of the two 12 m views falls off only slowly: the set is truncated
    assert across_m < 0.15 and along_m > 4 * across_m
    assert abs(yaw) < math.radians(5)  # the ridge runs along the walls (x)
    world = sample_segments(ROOM, 0.05, rng)
    pose = np.array([6.0, 4.5, 0.3])
    room = search(in_frame(world, pose), in_frame(sample_segments(ROOM, 0.05, rng), pose),
                  np.zeros(3), window_m=3.0)  # fmt: skip
    assert max(ridge_axes(room.spread_cov_xy)[:2]) < 0.15  # one place: a few cells


def test_a_corridor_registration_is_a_ridge_factor_and_an_aliased_aisle_is_not():
    rng = np.random.default_rng(4)
    src, dst, truth = corridor_pair(rng, 2.0, 0.25, math.radians(3))
    seed = np.array([0.5, 0.0, 0.0])  # drifted along and across
    ridge_on = graph_config(loop={"ridge_max_sigma_m": 0.35})
    res = IcpLoopVerifier.from_config(ridge_on).register(src, dst, seed, correction_gate_m=1.0)
    assert res.heading_only and res.ridge and not res.accepted
    assert res.reason.startswith("ridge, ")
    across_m, _, yaw = res.axes()
    normal = np.array([-math.sin(yaw), math.cos(yaw)])
    assert abs((res.relative_xyyaw[:2] - truth[:2]) @ normal) < 3 * across_m
    assert abs(wrap_angle(res.relative_xyyaw[2] - truth[2])) < math.radians(1.5)
    off = IcpLoopVerifier.from_config(graph_config(loop={"ridge_max_sigma_m": 0.0}))
    res_off = off.register(src, dst, seed, correction_gate_m=1.0)
    assert res_off.heading_only and not res_off.ridge
    # the next aisle over: its near-best poses span both aisles, so it stays heading only
    match_pose, query_pose = np.array([7.0, 0.0, 0.0]), np.array([7.3, PITCH_M, 0.07])
    dst = in_frame(sample_segments(RACKS, 0.04, rng), match_pose)
    src = in_frame(sample_segments(RACKS, 0.04, rng), query_pose)
    src = src[np.hypot(*src.T) < 6.0]
    aisle = IcpLoopVerifier.from_config(ridge_on).register(
        src, dst, np.array([0.3, 0.2, 0.0]), correction_gate_m=1.0
    )
    assert aisle.heading_only and not aisle.ridge


def test_a_ridge_factor_moves_the_query_across_the_ridge_and_not_along_it():
    config = GraphConfig()
    store = Isam2Store(isam2=config.isam2, loop=config.loop, heading_sigma_rad=0.03)
    store.add_origin()
    factors = gtsam.NonlinearFactorGraph()
    offset, offset_cov = np.array([1.0, 0.0, 0.0]), np.diag([1.0, 1.0, 0.1]) ** 2
    store.odometry_factor(factors, 0, 1, offset, offset_cov)
    store.add_place(factors, 0, offset, offset, offset_cov)
    # a ridge along the match's x axis: the query is 0.1 m off in y (2 sigma: inside the
    # robust kernel's quadratic part) and 3 m off in x
    ridge = gtsam.NonlinearFactorGraph()
    store.ridge_factor(ridge, 1, 0, np.array([4.0, 0.1, 0.0]), 0.05, 0.0)
    store.update(ridge, gtsam.Values(), extra=2)
    x, y, yaw = store.estimate[1]
    assert abs(y - 0.1) < 0.01  # across: the measurement wins
    assert abs(x - 1.0) < 0.02  # along: the odometry's, the ridge says nothing
    assert abs(yaw) < 0.01
    # the factor's information has the same null direction in the exported graph
    info = store.to_pose_graph().edges[-1]["info"]
    assert info[0, 0] < 1e-5 * info[1, 1]


def room_pair(rng, turn_deg: float):
    """A room seen from one pose and again ``turn_deg`` further round (scans, match frame truth)."""
    match_pose = np.array([6.0, 4.5, 0.3])
    query_pose = np.array([6.4, 4.2, 0.3 + math.radians(turn_deg)])
    dst = in_frame(sample_segments(ROOM, 0.05, rng), match_pose)
    src = in_frame(sample_segments(ROOM, 0.05, rng), query_pose)
    return src, dst, relative_pose(match_pose, query_pose)


def test_a_determined_turn_has_a_small_yaw_spread_and_a_flat_one_a_large():
    """The near-best yaw spread: a few search steps for a room seen from a known turn, most of
    the window for a featureless ring (every rotation scores alike)."""
    src, dst, truth = room_pair(np.random.default_rng(4), 8.0)
    room = search(src, dst, np.zeros(3), window_m=3.0, yaw_window_rad=math.radians(15))
    assert abs(wrap_angle(room.best_xyyaw[2] - truth[2])) < math.radians(1.5)
    assert room.yaw_spread_rad < math.radians(5)
    angles = np.random.default_rng(6).uniform(-np.pi, np.pi, 400)
    ring = 4.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    flat = search(ring, ring[::-1], np.zeros(3), window_m=1.0, yaw_window_rad=math.radians(15))
    assert flat.yaw_spread_rad > math.radians(7)


def test_the_gyro_bias_drift_widens_the_relative_heading_sigma():
    """The logged relative heading sigma adds the gyro bias's drift (``sigma_b * dt``, dt since
    the last heading fix) to the marginals, which treat odometry edges as independent; a bias
    sigma of 0 (unknown) leaves the marginals alone."""
    truth = truth_loop(1.2)
    rng = np.random.default_rng(3)
    scans = [scan(p, rng) for p in truth]
    rel = odometry(truth, rng)
    d = np.hypot(*(truth[:, None, :2] - truth[None, :, :2]).transpose(2, 0, 1))
    q = truth.shape[0] - 1
    m = int(np.argmin(d[q, : q - 60]))
    step_s, bias_sigma = 0.5, 0.005

    def sigma(bias: float) -> float:
        b = GtsamBackend(GraphConfig())
        cov = np.diag(ODO_SIGMAS**2)
        for k in range(q + 1):
            delta = np.zeros(3) if k == 0 else rel[k - 1]
            t_us = int(k * step_s * 1e6)
            b.add_keyframe(Keyframe(t_us, delta, cov, None, scans[k], gyro_bias_sigma_rad_s=bias))
        b.add_proposals([Proposal(q, m, 0.9)])
        return b.closure_log()[-1].sigma_yaw_rad

    marginal = sigma(0.0)
    drift = bias_sigma * (q - m) * step_s  # no fix since the match
    assert 0 < marginal < drift
    assert sigma(bias_sigma) == pytest.approx(math.hypot(marginal, drift), rel=1e-6)
