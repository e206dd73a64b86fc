"""VPR-Bench-style metrics (fusion_slam.eval.vpr) on constructed cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_slam.eval import vpr
from fusion_slam.types import POSE2_DTYPE


def _two_laps(n: int = 10, spacing_m: float = 1.0):
    """Places 0..n-1 on a line, then the same line again 100 s later (entries n..2n-1)."""
    x = np.concatenate([np.arange(n), np.arange(n)]) * spacing_m
    xy = np.stack([x, np.zeros_like(x)], axis=1)
    t_us = np.concatenate([np.arange(n), 100 + np.arange(n)]) * 1_000_000
    return t_us, xy, np.zeros(2 * n)


def test_has_revisit_respects_radius_time_and_yaw():
    t_us, xy, yaw = _two_laps()
    pos = vpr.has_revisit(t_us, xy, yaw, 1.0, min_gap_s=10.0)
    assert not pos[:10].any() and pos[10:].all()
    # flown the other way round: no revisit with the yaw limit, revisits without it
    yaw[10:] = np.pi
    assert not vpr.has_revisit(t_us, xy, yaw, 1.0, 10.0).any()
    assert vpr.has_revisit(t_us, xy, yaw, 1.0, 10.0, max_yaw_deg=None)[10:].all()
    # too recent
    assert not vpr.has_revisit(t_us, xy, np.zeros(20), 1.0, min_gap_s=200.0).any()


def test_recall_at_k_counts_hits_among_the_first_k():
    t_us, xy, yaw = _two_laps()
    n = 20
    ranked = np.full((n, 5), -1)
    scores = np.full((n, 5), np.nan)
    for q in range(10, 20):
        true = q - 10
        if q < 14:  # right at rank 1
            ranked[q, :2] = [true, (true + 5) % 10]
        elif q < 17:  # right at rank 3 only
            ranked[q, :3] = [(true + 4) % 10, (true + 6) % 10, true]
        else:  # wrong (3 m or more away) at every rank
            ranked[q, :2] = [(true + 3) % 10, (true + 7) % 10]
        scores[q, : (ranked[q] >= 0).sum()] = np.linspace(0.9, 0.5, (ranked[q] >= 0).sum())
    m = vpr.place_recognition_metrics(t_us, xy, yaw, ranked, scores, 10.0, ks=(1, 3, 5))
    assert m["n_with_revisit_1m"] == 10
    assert m["recall_at_1_1m"] == pytest.approx(0.4)
    assert m["recall_at_3_1m"] == pytest.approx(0.7)
    assert m["recall_at_5_1m"] == pytest.approx(0.7)
    # within 2 m, a neighbour 1 m away counts too: no retrieval here is 1 m off, so unchanged
    assert m["recall_at_1_2m"] == pytest.approx(0.4)


def test_pr_auc_of_known_rankings():
    # 4 positives; detections by falling score: T, F, T, F -> AP = (1 + 2/3) / 4
    precision, recall = vpr.pr_curve(
        np.array([0.9, 0.8, 0.7, 0.6]), np.array([True, False, True, False]), 4
    )
    assert vpr.average_precision(precision, recall, 4) == pytest.approx((1 + 2 / 3) / 4)
    assert vpr.precision_at_recall(precision, recall, 0.5) == pytest.approx(2 / 3)
    assert vpr.precision_at_recall(precision, recall, 0.75) == 0.0
    # scores are sorted, not taken in the given order
    p2, r2 = vpr.pr_curve(np.array([0.6, 0.7, 0.8, 0.9]), np.array([False, True, False, True]), 4)
    assert vpr.average_precision(p2, r2, 4) == pytest.approx((1 + 2 / 3) / 4)
    # a perfect ranker has AUC 1, precision 1 at recall 0.5
    p3, r3 = vpr.pr_curve(np.arange(4.0), np.ones(4, bool), 4)
    assert vpr.average_precision(p3, r3, 4) == pytest.approx(1.0)


def test_metrics_of_a_perfect_and_a_reversed_ranker():
    t_us, xy, yaw = _two_laps()
    ranked = np.full((20, 1), -1)
    scores = np.full((20, 1), np.nan)
    ranked[10:, 0] = np.arange(10)
    scores[10:, 0] = 1.0
    perfect = vpr.place_recognition_metrics(t_us, xy, yaw, ranked, scores, 10.0, ks=(1,))
    assert perfect["auc"] == pytest.approx(1.0)
    assert perfect["precision_at_recall_0_5"] == pytest.approx(1.0)
    # half of them wrong, and the wrong ones score higher: AP = sum_{k=1..5} k / (5 + k) / 10
    ranked[15:, 0] = (np.arange(5, 10) + 4) % 10
    scores[15:, 0] = 2.0
    half = vpr.place_recognition_metrics(t_us, xy, yaw, ranked, scores, 10.0, ks=(1,))
    assert half["recall_at_1_1m"] == pytest.approx(0.5)
    expected = sum(k / (5 + k) for k in range(1, 6)) / 10
    assert half["auc"] == pytest.approx(expected)
    assert half["precision_at_recall_0_5"] == pytest.approx(0.5)


def test_run_place_recognition_from_proposal_rows():
    from fusion_slam.io.closures_csv import CLOSURE_DTYPE

    t_us, xy, _ = _two_laps()
    gt = np.zeros(20, dtype=POSE2_DTYPE)
    gt["t_us"], gt["x_m"], gt["y_m"] = t_us, xy[:, 0], xy[:, 1]
    rows = np.zeros(6, dtype=CLOSURE_DTYPE)
    rows["query"] = [10, 10, 11, 12, 13, 19]
    rows["match"] = [5, 0, 1, 2, 9, 0]  # 10: right only at rank 2; 13 wrong; 19 wrong
    rows["score"] = [0.9, 0.8, 0.9, 0.9, 0.9, 0.9]
    m = vpr.run_place_recognition(rows, gt, t_us, min_gap_s=10.0)
    assert m["recall_at_1_1m"] == pytest.approx(2 / 10)
    assert m["recall_at_5_1m"] == pytest.approx(3 / 10)
    assert "pr_precision" not in m
    # the back-end's own proximity proposals (NaN score) are not the descriptor's
    proximity = np.zeros(2, dtype=CLOSURE_DTYPE)
    proximity["query"], proximity["match"], proximity["score"] = [13, 19], [3, 9], np.nan
    with_proximity = vpr.run_place_recognition(
        np.concatenate([rows, proximity]), gt, t_us, min_gap_s=10.0
    )
    assert with_proximity == m
