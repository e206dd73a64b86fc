"""MAE_L / MAE_M, floor-plan sampling, ATE/RPE through evo, loop-closure precision and recall."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_slam.eval.align import Alignment2D
from fusion_slam.eval.metrics import (
    MetricsError,
    ate_rpe,
    closure_table,
    compute_metrics,
    densify_polyline,
    ground_truth_revisits,
    loop_closure_metrics,
    mae_m,
    nearest_l1,
    obstacle_mae_m,
    path_mae_m,
    place_reuse_metrics,
    sample_segments,
    trajectory_metrics,
)
from fusion_slam.types import PLACE_REUSE_DTYPE, POSE2_DTYPE, ClosureDecision, wrap_angle


def _loop_gt(laps: float = 2.0, n: int = 4000, radius: float = 5.0) -> np.ndarray:
    """A circle flown ``laps`` times at 100 Hz, heading tangent (CCW)."""
    th = np.linspace(0.0, 2.0 * math.pi * laps, n)
    gt = np.zeros(n, dtype=POSE2_DTYPE)
    gt["t_us"] = np.arange(n) * 10_000
    gt["x_m"], gt["y_m"] = radius * np.cos(th), radius * np.sin(th)
    gt["yaw_rad"] = wrap_angle(th + math.pi / 2)
    return gt


def _closure(q, m, tq, tm, accepted=True) -> ClosureDecision:
    return ClosureDecision(q, m, int(tq), int(tm), 0.9, accepted, "test")


def test_mae_m_kdtree_equals_brute_force():
    rng = np.random.default_rng(0)
    pts, ref = rng.normal(size=(300, 2)) * 3, rng.normal(size=(500, 2)) * 3
    brute = np.abs(pts[:, None, :] - ref[None, :, :]).sum(axis=2).min(axis=1)
    np.testing.assert_allclose(nearest_l1(pts, ref), brute, rtol=0, atol=1e-12)
    assert mae_m(pts, ref) == pytest.approx(brute.mean())
    # 3-column clouds (z = 0) are accepted
    assert mae_m(np.column_stack([pts, np.zeros(300)]), ref) == pytest.approx(brute.mean())
    with pytest.raises(MetricsError):
        mae_m(pts, np.zeros((0, 2)))


def test_floor_plan_sampling():
    seg = [[0.0, 0.0, 1.0, 0.0], [2.0, 2.0, 2.0, 2.5]]
    pts = sample_segments(seg, spacing_m=0.02)
    assert pts.shape == (51 + 26, 2)
    # endpoints included, spacing respected, every point on its segment
    assert [0.0, 0.0] in pts.tolist() and [1.0, 0.0] in pts.tolist() and [2.0, 2.5] in pts.tolist()
    first = pts[:51]
    assert np.allclose(first[:, 1], 0.0) and np.max(np.diff(first[:, 0])) <= 0.02 + 1e-12
    assert np.allclose(pts[51:, 0], 2.0)
    assert sample_segments([], 0.02).shape == (0, 2)
    with pytest.raises(MetricsError):
        sample_segments([[0, 0, 1]], 0.02)


def test_densified_path_spacing():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.05]])
    dense = densify_polyline(xy, 0.1)
    steps = np.hypot(*np.diff(dense, axis=0).T)
    assert steps.max() <= 0.1 + 1e-12
    np.testing.assert_allclose(dense[[0, -1]], xy[[0, -1]])


def test_densified_path_is_the_same_in_blocks(monkeypatch):
    import fusion_slam.eval.accuracy as metrics_module

    xy = np.cumsum(np.random.default_rng(1).normal(0.0, 0.03, (3001, 2)), axis=0)
    whole = densify_polyline(xy, 0.02)
    for block in (1, 7, 3000):
        monkeypatch.setattr(metrics_module, "_DENSIFY_BLOCK", block)
        np.testing.assert_array_equal(densify_polyline(xy, 0.02), whole)
    assert whole.shape[0] > xy.shape[0]


def test_path_mae_m_in_blocks_equals_the_whole_path(monkeypatch):
    """MAE_M against the aligned, densified path, block by block, is MAE_M against the whole."""
    import fusion_slam.eval.accuracy as metrics_module

    rng = np.random.default_rng(2)
    path = np.zeros(2001, dtype=POSE2_DTYPE)
    path["t_us"] = np.arange(path.size) * 10_000
    path["x_m"], path["y_m"] = np.cumsum(rng.normal(0.0, 0.03, (2, path.size)), axis=1)
    alignment = Alignment2D(0.7, (1.5, -2.0))
    points = alignment.apply_xy(np.column_stack([path["x_m"], path["y_m"]])[::7])
    points += rng.normal(0.0, 0.2, points.shape)
    whole_path = densify_polyline(alignment.apply_xy(np.column_stack([path["x_m"], path["y_m"]])))
    whole = mae_m(points, whole_path)
    for block in (1, 13, 5000):
        monkeypatch.setattr(metrics_module, "_PATH_BLOCK", block)
        assert path_mae_m(points, path, alignment) == pytest.approx(whole, rel=1e-12)
    assert whole > 0.05
    with pytest.raises(MetricsError, match="at least one"):
        path_mae_m(np.zeros((0, 2)), path, alignment)


def test_obstacle_mae_uses_the_alignment():
    seg = [[0.0, 0.0, 4.0, 0.0]]
    align = Alignment2D(math.pi / 2, (10.0, 0.0))  # the wall becomes x = 10, y in [0, 4]
    pts = np.array([[10.3, 1.0], [9.9, 2.0]])
    assert obstacle_mae_m(pts, seg, align) == pytest.approx(0.2, abs=1e-9)
    assert obstacle_mae_m(np.zeros((0, 2)), seg, align) is None


@pytest.mark.parametrize(("n", "delta"), [(1, 1), (2, 1), (7, 2), (1001, 1), (1001, 3)])
def test_chunked_ate_rpe_equals_evo_on_the_whole_trajectory(n: int, delta: int):
    from evo.core import metrics as evo_metrics
    from evo.core.units import Unit

    from fusion_slam.eval.metrics import to_evo

    rng = np.random.default_rng(n + delta)
    ref = np.zeros(n, dtype=POSE2_DTYPE)
    ref["t_us"] = np.arange(n) * 10_000
    ref["x_m"], ref["y_m"] = np.cumsum(rng.normal(size=n)), rng.normal(size=n)
    ref["yaw_rad"] = rng.uniform(-3.0, 3.0, n)
    est = ref.copy()
    for key in ("x_m", "y_m", "yaw_rad"):
        est[key] += rng.normal(0.0, 0.1, n)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((to_evo(ref), to_evo(est)))
    expected_ate = ape.get_statistic(evo_metrics.StatisticsType.rmse)
    expected_rpe = None
    if n > delta:
        rpe = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, delta=delta,
                              delta_unit=Unit.frames, all_pairs=False)  # fmt: skip
        rpe.process_data((to_evo(ref), to_evo(est)))
        expected_rpe = rpe.get_statistic(evo_metrics.StatisticsType.rmse)
    for chunk in (1, 2, 5, 64, 10**6):
        ate, rpe_rmse = ate_rpe(est, ref, delta, chunk_poses=chunk)
        assert ate == pytest.approx(expected_ate, rel=1e-12)
        if expected_rpe is None:
            assert rpe_rmse is None
        else:
            assert rpe_rmse == pytest.approx(expected_rpe, rel=1e-12)


def test_trajectory_metrics_rigid_copy_and_offset():
    gt = _loop_gt()
    align = Alignment2D(0.8, (3.0, -2.0))
    est = align.apply_poses(gt[::20])
    m = trajectory_metrics(est, gt)
    assert m["mae_l_m"] < 1e-9 and m["mae_m_m"] < 1e-6 and m["ate_rmse_m"] < 1e-6
    assert m["rpe_rmse_m"] < 1e-6
    assert m["alignment"].rotation_rad == pytest.approx(0.8, abs=1e-7)
    # a constant body error that cannot be aligned away: radius scaled up by 0.2 m
    est = gt[::20].copy()
    scale = 5.2 / 5.0
    est["x_m"] *= scale
    est["y_m"] *= scale
    m = trajectory_metrics(est, gt)
    # L1 of a radial 0.2 m error, averaged over the circle: 0.2 * mean(|cos| + |sin|) = 0.8 / pi
    assert m["mae_l_m"] == pytest.approx(0.8 / math.pi, rel=2e-2)
    # the nearest path point is at least the 0.2 m radial gap away, at most the paired one
    assert 0.2 - 1e-3 <= m["mae_m_m"] <= m["mae_l_m"]
    assert m["umeyama_mae_l_m"] >= m["mae_l_m"] - 1e-12


def test_precision_recall_on_a_constructed_case():
    gt = _loop_gt(laps=2.0, n=4000)  # 40 s, second lap revisits the first from t = 20 s
    nodes = gt["t_us"][::100]  # 40 nodes, one per second
    revisit = ground_truth_revisits(nodes, gt, min_time_gap_s=10.0)
    # nodes 20..39 revisit nodes 0..19 (same place, same heading, 20 s apart)
    assert revisit[20:].all() and not revisit[:20].any()
    closures = [
        _closure(25, 5, nodes[25], nodes[5]),  # true
        _closure(30, 10, nodes[30], nodes[10]),  # true
        _closure(31, 11, nodes[31], nodes[11], accepted=False),  # true but rejected
        _closure(35, 2, nodes[35], nodes[2]),  # false: far apart on the circle
    ]
    m = loop_closure_metrics(closures, gt, nodes)
    assert m["loop_closures_proposed"] == 4 and m["loop_closures_accepted"] == 3
    assert m["loop_closures_true"] == 2 and m["loop_closures_false"] == 1
    assert m["loop_closure_precision"] == pytest.approx(2 / 3)
    assert m["proposal_precision"] == pytest.approx(3 / 4)
    assert m["gt_revisits"] == 20
    assert m["loop_closure_recall"] == pytest.approx(2 / 20)
    # the same from a column table (CSV-like, accepted as 0/1 strings)
    table = {
        "query": [25, 30, 31, 35],
        "match": [5, 10, 11, 2],
        "query_t_us": [nodes[k] for k in (25, 30, 31, 35)],
        "match_t_us": [nodes[k] for k in (5, 10, 11, 2)],
        "accepted": ["1", "1", "0", "1"],
    }
    assert closure_table(table)["accepted"].tolist() == [True, True, False, True]
    assert loop_closure_metrics(table, gt, nodes) == m
    # opposite headings are not revisits for recall's denominator
    back = gt.copy()
    back["yaw_rad"][2000:] = wrap_angle(back["yaw_rad"][2000:] + math.pi)
    assert not ground_truth_revisits(nodes, back).any()


def test_no_closures_and_no_ground_truth():
    m = loop_closure_metrics([], None)
    assert m == {"loop_closures_proposed": 0, "loop_closures_accepted": 0, "heading_factors": 0}
    gt = _loop_gt()
    m = loop_closure_metrics([], gt, gt["t_us"][::100])
    assert m["loop_closure_precision"] is None and m["loop_closure_recall"] == 0.0


def test_compute_metrics_keys_and_odometry():
    gt = _loop_gt()
    est = gt[::25].copy()
    est["x_m"] += 0.1
    odo = gt[::2].copy()
    odo["x_m"] += np.linspace(0, 2.0, odo.size)  # drift
    seg = [[-6.0, -6.0, 6.0, -6.0]]
    cloud = np.array([[0.0, -5.9], [1.0, -6.2]])
    closures = [_closure(100, 10, est["t_us"][100], est["t_us"][10])]
    m = compute_metrics(est, odo, gt, closures, None, cloud, seg, 3.5)
    for key in (
        "mae_l_m",
        "mae_m_m",
        "odometry_mae_l_m",
        "odometry_mae_m_m",
        "ate_rmse_m",
        "rpe_rmse_m",
        "obstacle_mae_m_m",
        "loop_closures_proposed",
        "loop_closures_accepted",
        "loop_closures_false",
        "loop_closure_precision",
        "loop_closure_recall",
        "realtime_factor",
        "alignment",
    ):
        assert key in m, key
    assert m["mae_l_m"] < 1e-9 and m["odometry_mae_l_m"] > 0.1
    assert m["obstacle_mae_m_m"] == pytest.approx((0.1 + 0.2) / 2, abs=1e-6)
    assert m["realtime_factor"] == 3.5 and m["has_ground_truth"] is True
    assert set(m["alignment"]) == {"rotation_rad", "translation_m"}
    # without ground truth: counts only
    m = compute_metrics(est, odo, None, closures, None, cloud, seg, 3.5)
    assert m["has_ground_truth"] is False and "mae_l_m" not in m
    assert "loop_closures_false" not in m and m["loop_closures_accepted"] == 1
    # without a floor plan: no obstacle error
    assert compute_metrics(est, None, gt, [], None, cloud, None)["obstacle_mae_m_m"] is None


def test_compute_metrics_with_a_trajectory_outside_the_ground_truth():
    gt = _loop_gt()
    est = gt[:1].copy()  # a single node: nothing to align
    m = compute_metrics(est, gt[::5], gt, [])
    assert m["mae_l_m"] is None and "evaluation_error" in m
    assert m["odometry_mae_l_m"] < 1e-9 and m["obstacle_mae_m_m"] is None


def test_heading_factors_are_counted_and_checked_against_ground_truth():
    gt = _loop_gt()
    t = gt["t_us"]
    yaw = gt["yaw_rad"]
    rows = []
    for k, (q, m) in enumerate([(900, 100), (950, 150), (990, 190)]):
        true_dyaw = float(wrap_angle(yaw[q] - yaw[m]))
        rows.append(
            ClosureDecision(q, m, int(t[q]), int(t[m]), 0.9, False, "heading only (gate)",
                            dyaw_rad=true_dyaw + math.radians(k), heading_only=True)
        )  # fmt: skip
    m = loop_closure_metrics(rows, gt, t[::100])
    assert m["heading_factors"] == 3 and m["loop_closures_accepted"] == 0
    assert m["loop_closures_false"] == 0  # a heading factor is not a closure
    assert m["heading_yaw_error_median_deg"] == pytest.approx(1.0, abs=1e-6)


def test_place_reuses_are_checked_against_ground_truth():
    """A re-use whose registered offset matches the ground-truth relative pose is true; one off
    by 1.5 m is false (like a false loop closure). Confirmations (new places) are counted apart
    and checked the same way."""
    gt = _loop_gt()
    t = gt["t_us"]
    rows = np.zeros(4, dtype=PLACE_REUSE_DTYPE)
    cases = [(1900, 5, 0.0, 1), (2000, 5, 0.0, 0), (2100, 100, 0.1, 0), (2200, 200, 1.5, 0)]
    for k, (now, place, shift, new_place) in enumerate(cases):
        a, b = gt[place], gt[now]
        c, s = math.cos(a["yaw_rad"]), math.sin(a["yaw_rad"])
        dx, dy = b["x_m"] - a["x_m"], b["y_m"] - a["y_m"]
        off = (c * dx + s * dy + shift, -s * dx + c * dy, 0.0)
        rows[k] = (t[now], place, t[place], *off, new_place)
    m = place_reuse_metrics(rows, gt)
    assert m["keyframes_reused"] == 3 and m["reuse_confirmations"] == 1
    assert m["place_reuse_false"] == 1
    assert m["place_reuse_error_median_m"] == pytest.approx(0.05, abs=1e-6)
    assert place_reuse_metrics(rows, None) == {"keyframes_reused": 3, "reuse_confirmations": 1}


def test_ridge_factors_are_counted_and_their_across_error_checked():
    gt = _loop_gt()
    t, x, y, yaw = gt["t_us"], gt["x_m"], gt["y_m"], gt["yaw_rad"]
    rows = []
    for k, (q, m) in enumerate([(900, 100), (950, 150)]):
        c, s = math.cos(yaw[m]), math.sin(yaw[m])
        dx, dy = x[q] - x[m], y[q] - y[m]
        true_xy = np.array([c * dx + s * dy, -s * dx + c * dy])
        ridge_yaw = 0.4  # the ridge's direction in the match frame
        along = np.array([math.cos(ridge_yaw), math.sin(ridge_yaw)])
        normal = np.array([-along[1], along[0]])
        meas = true_xy + 3.0 * along + (0.1 + 0.1 * k) * normal  # free along, 0.1 / 0.2 across
        rows.append(
            ClosureDecision(q, m, int(t[q]), int(t[m]), 0.9, False, "ridge", dx_m=meas[0],
                            dy_m=meas[1], dyaw_rad=float(wrap_angle(yaw[q] - yaw[m])),
                            heading_only=True, ridge=True, sigma_across_m=0.2,
                            ridge_yaw_rad=ridge_yaw)
        )  # fmt: skip
    m = loop_closure_metrics(rows, gt, t[::100])
    assert m["ridge_factors"] == 2 and m["heading_factors"] == 2
    assert m["loop_closures_accepted"] == 0  # a ridge factor is not a closure
    assert m["ridge_across_error_median_m"] == pytest.approx(0.15, abs=1e-6)
