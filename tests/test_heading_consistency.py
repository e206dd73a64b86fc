"""Pairwise consistency of heading measurements (fusion_slam.graph.heading_consistency)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import graph_config
from test_graph_pose_graph import truth_loop

from fusion_slam.config import ConfigError
from fusion_slam.config.graph import HeadingConfig
from fusion_slam.graph.heading_consistency import HeadingCandidate, HeadingConsistency
from fusion_slam.graph.loop_verify import VerificationResult, relative_pose
from fusion_slam.graph.pose_graph import GtsamBackend
from fusion_slam.types import Keyframe, Proposal, wrap_angle

SIGMA = 0.03
BIAS = 0.005  # rad/s


def pcm(min_support: int = 2, pool: int = 64) -> HeadingConsistency:
    return HeadingConsistency(
        sigma_rad=SIGMA,
        quantile=0.99,
        min_support=min_support,
        independent_places=10,
        max_pool=pool,
    )


def revisit(
    t_q: float,
    error_rad: float = 0.0,
    lag_s: float = 60.0,
    bias_rad_s: float = 0.002,
    yaw_var_rad2_s: float = 0.0,
) -> HeadingCandidate:
    """A revisit at ``t_q`` of the place flown ``lag_s`` earlier on a straight line at 1 place / s,
    true headings 0; the odometry's heading drifts by ``bias_rad_s`` x t and its yaw variance
    grows by ``yaw_var_rad2_s`` per second; the registration is off by ``error_rad``."""
    t_m = t_q - lag_s
    return HeadingCandidate(
        query_keyframe=int(t_q),
        query_place=int(t_q),
        match_place=int(t_m),
        query_t_s=t_q,
        match_t_s=t_m,
        query_yaw_rad=bias_rad_s * t_q,
        match_yaw_rad=bias_rad_s * t_m,
        query_yaw_var_rad2=yaw_var_rad2_s * t_q,
        match_yaw_var_rad2=yaw_var_rad2_s * t_m,
        dyaw_rad=error_rad,
        bias_sigma_rad_s=BIAS,
        payload=t_q,
    )


def test_the_pair_test_cancels_a_bias_shared_by_both_passes() -> None:
    h = pcm()
    # 0.1 rad of drift between the passes, the same for both: consistent
    assert h.consistent(revisit(100.0, bias_rad_s=0.002), revisit(120.0, bias_rad_s=0.002))
    # one registration 10 degrees off: inconsistent (2.58 sigma of sqrt(2) x 1.7 deg = 6.2 deg)
    assert not h.consistent(revisit(100.0), revisit(120.0, error_rad=math.radians(10.0)))
    assert h.consistent(revisit(100.0), revisit(120.0, error_rad=math.radians(5.0)))


def test_overlapping_scans_or_an_uninformative_cycle_are_no_support() -> None:
    h = pcm()
    # query places 5 apart share submap scans: their errors are one error
    assert not h.consistent(revisit(100.0), revisit(105.0))
    # the matches lie 20 s apart the other way: bias x 40 s (0.2 rad) outweighs the two
    # measurements (sqrt(2) x 0.03 rad), so the pair says nothing
    a, b = revisit(100.0), revisit(120.0, lag_s=100.0)
    assert not h.consistent(a, b)
    # so does a noisy odometry: 20 s apart on both passes at 1e-4 rad^2/s is 0.004 rad^2 of yaw
    # variance against the measurements' 0.0018
    assert h.consistent(revisit(100.0), revisit(120.0))
    assert not h.consistent(
        revisit(100.0, yaw_var_rad2_s=1e-4), revisit(120.0, yaw_var_rad2_s=1e-4)
    )


def test_a_candidate_enters_with_its_supporting_clique() -> None:
    h = pcm(min_support=2)
    assert h.add(revisit(100.0)) == []
    assert h.add(revisit(112.0)) == []  # one partner: not enough
    entered = h.add(revisit(124.0))
    assert [c.payload for c in entered] == [100.0, 112.0, 124.0]
    assert [c.payload for c in h.add(revisit(136.0))] == [136.0]
    assert h.pending() == []


def test_wrong_headings_that_disagree_never_enter() -> None:
    h = pcm(min_support=2)
    for i, err_deg in enumerate([12.0, -9.0, 25.0, -20.0]):
        assert h.add(revisit(100.0 + 12 * i, error_rad=math.radians(err_deg))) == []
    assert len(h.pending()) == 4
    left = h.drain()
    assert [c.payload for c in left] == [100.0, 112.0, 124.0, 136.0]
    assert h.pending() == [] and h.drain() == []


def test_the_largest_consistent_group_wins() -> None:
    """Two wrong ones agree with each other, three right ones with each other: the right
    clique enters, the wrong pair stays out (min_support 2 needs three in a clique)."""
    h = pcm(min_support=2)
    out = []
    for t, err_deg in [(100, 0.0), (112, 11.0), (124, 0.5), (136, 12.0), (148, -0.5)]:
        out += [c.payload for c in h.add(revisit(float(t), error_rad=math.radians(err_deg)))]
    assert out == [100.0, 124.0, 148.0]
    assert [c.payload for c in h.pending()] == [112.0, 136.0]


def test_a_verified_closure_supports_but_is_never_returned() -> None:
    h = pcm(min_support=1)
    assert h.add(revisit(100.0), entered=True) == []
    assert [c.payload for c in h.add(revisit(112.0))] == [112.0]


def test_the_pool_is_bounded_and_expired_candidates_are_reported_once() -> None:
    h = pcm(min_support=2, pool=3)
    for i in range(5):  # all inconsistent with each other
        h.add(revisit(100.0 + 12 * i, error_rad=math.radians(15.0 * i)))
    gone = h.expired()
    assert [c.payload for c in gone] == [100.0, 112.0]
    assert h.expired() == []
    assert len(h.pending()) == 3


def test_off_lets_every_candidate_in_at_once() -> None:
    h = pcm(min_support=0)
    assert not h.enabled
    c = revisit(100.0, error_rad=1.0)
    assert h.add(c) == [c]
    assert h.pending() == [] and h.drain() == []


def test_the_chi_square_bound_follows_the_quantile() -> None:
    """Errors of 2 sigma of the pair pass at 0.99 and fail at 0.9 (1.645 sigma)."""
    pair_sigma = math.sqrt(2.0) * SIGMA
    a, b = revisit(100.0), revisit(120.0, error_rad=2.0 * pair_sigma)
    loose = HeadingConsistency(
        sigma_rad=SIGMA, quantile=0.99, min_support=1, independent_places=10, max_pool=8
    )
    tight = HeadingConsistency(
        sigma_rad=SIGMA, quantile=0.9, min_support=1, independent_places=10, max_pool=8
    )
    assert loose.consistent(a, b) and not tight.consistent(a, b)
    assert np.isclose(pair_sigma, 0.0424, atol=1e-4)


@pytest.mark.parametrize(
    "fields",
    [{"consistency_support": -1}, {"consistency_quantile": 1.0}, {"consistency_pool": 0}],
)
def test_bad_settings_are_refused(fields: dict) -> None:
    with pytest.raises(ConfigError):
        HeadingConfig(**fields)


# -- in the back-end: a double loop with a drifting gyro and a burst of wrong headings -----------
class HeadingVerifier:
    """A test double for the loop verifier: every registration is an ambiguous place whose
    relative heading is the truth's, plus ``errors_rad[query]`` where given."""

    def __init__(self, truth: np.ndarray, errors_rad: dict[int, float]):
        self.truth, self.errors_rad = truth, errors_rad

    def verify(self, query, match, estimate, points, gate_m) -> VerificationResult:
        dyaw = wrap_angle(self.truth[query, 2] - self.truth[match, 2])
        dyaw += self.errors_rad.get(int(query), 0.0)
        rel = np.array([0.0, 0.0, float(dyaw)])
        return VerificationResult(False, "heading only (test)", rel, heading_only=True)


def run_double_loop(support: int, errors_deg: dict[int, float]) -> tuple[GtsamBackend, float]:
    """The double loop with 0.001 rad of gyro drift per step, a heading proposal every 3 nodes
    on the second lap; returns the back-end and the RMS error (rad) of the second lap's heading
    relative to the first's (what heading factors measure)."""
    rng = np.random.default_rng(11)
    truth = truth_loop(2.0)
    steps = np.array([relative_pose(a, b) for a, b in zip(truth[:-1], truth[1:])])
    sigmas = np.array([0.02, 0.02, 0.002])
    rel = steps + rng.normal(0, 1, steps.shape) * sigmas
    rel[:, 2] += 0.001
    lap = truth.shape[0] // 2
    proposals = {q: [Proposal(q, q - lap, 0.9)] for q in range(lap + 20, truth.shape[0], 3)}
    config = graph_config(
        heading={"consistency_support": support},
        reuse={"radius_m": 0.0},
        loop={"proximity_every_nodes": 0},
    )
    verifier = HeadingVerifier(truth, {q: math.radians(e) for q, e in errors_deg.items()})
    backend = GtsamBackend(config, verifier=verifier)
    cov = np.diag(sigmas**2)
    for k in range(truth.shape[0]):
        delta = np.zeros(3) if k == 0 else rel[k - 1]
        points = np.zeros((0, 2))
        backend.add_keyframe(Keyframe(k * 500_000, delta, cov, None, points, 1e-4))
        backend.add_proposals(proposals.get(k, []))
    backend.finish()
    yaw = backend.node_poses()[:, 2]
    second = np.arange(lap + 20, truth.shape[0])
    err = wrap_angle(yaw[second] - yaw[second - lap] - (truth[second, 2] - truth[second - lap, 2]))
    return backend, float(np.sqrt(np.mean(err**2)))


def test_consistent_headings_enter_and_a_wrong_burst_is_held_out():
    lap = truth_loop(2.0).shape[0] // 2
    burst = {q: 14.0 for q in range(lap + 50, lap + 59, 3)}  # three in a row, 14 deg off
    on, rms_on = run_double_loop(2, burst)
    off, rms_off = run_double_loop(0, burst)
    clean, rms_clean = run_double_loop(0, {})
    log = on.closure_log()
    n_proposals = len(range(lap + 20, 2 * lap, 3))
    assert len(log) == n_proposals  # one verdict per proposal, the held-back ones included
    held = [c for c in log if not c.heading_only]
    assert sorted(c.query for c in held) == sorted(burst)
    assert all(c.reason.startswith("heading unsupported") for c in held)
    assert on.n_heading_factors == n_proposals - len(burst) == off.n_heading_factors - len(burst)
    print(f"heading RMS: clean {rms_clean:.4f}, burst {rms_off:.4f}, burst held out {rms_on:.4f}")
    assert rms_on < rms_off and rms_on < 1.5 * rms_clean
