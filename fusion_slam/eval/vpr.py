"""Place-recognition metrics in the conventions of VPR-Bench (Zaffar et al. 2021); pure functions.

One set of places (codes or keyframes) with times ``t_us`` and ground-truth poses serves as both
queries and database, as in SLAM: query ``i`` may only retrieve entries at least
``min_gap_s`` older than itself. Positions in metres, yaws in radians.

- A query *has a revisit at radius r* if some database entry old enough lies within ``r`` metres
  and ``max_yaw_deg`` degrees of it (the sensors look forward: a place flown the other way round
  is not the same view; ``max_yaw_deg=None`` ignores the yaw).
- ``recall_at_{K}_{r}m``: among the queries with a revisit at radius ``r``, the fraction whose
  ``K`` best retrievals hold at least one entry within ``r`` (and the yaw limit). Retrievals that
  a proposer did not make (fewer than ``K`` above its threshold) count as misses.
- PR curve: each query's best retrieval is one detection with its score; sweeping the threshold
  gives precision = correct detections / detections and recall = correct detections / queries
  with a revisit. ``auc`` is the area under it as average precision (the mean, over all queries
  with a revisit, of the precision at each correct detection); ``precision_at_recall_0_5`` is the
  best precision at recall >= 0.5 (interpolated precision; 0 when recall 0.5 is never reached).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

DEFAULT_RADII_M = (1.0, 2.0)
DEFAULT_KS = (1, 5, 10)
CURVE_RECALLS = (0.1, 0.25, 0.5, 0.75, 0.9)


def _radius_key(radius_m: float) -> str:
    return f"{radius_m:g}".replace(".", "_") + "m"


def _yaw_ok(yaw_a: np.ndarray, yaw_b: np.ndarray, max_yaw_deg: float | None) -> np.ndarray:
    if max_yaw_deg is None:
        return np.ones(np.broadcast(yaw_a, yaw_b).shape, dtype=bool)
    dyaw = np.abs(np.angle(np.exp(1j * (np.asarray(yaw_a) - np.asarray(yaw_b)))))
    return dyaw < np.deg2rad(max_yaw_deg)


def has_revisit(
    t_us: np.ndarray,
    xy_m: np.ndarray,
    yaw_rad: np.ndarray,
    radius_m: float,
    min_gap_s: float,
    max_yaw_deg: float | None = 30.0,
) -> np.ndarray:
    """(n,) bool: entry ``i`` has an entry ``j`` with ``t_i - t_j >= min_gap_s`` within
    ``radius_m`` (strictly closer) and ``max_yaw_deg``."""
    t_us = np.asarray(t_us, dtype=np.int64)
    xy_m = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    yaw_rad = np.asarray(yaw_rad, dtype=np.float64)
    out = np.zeros(t_us.size, dtype=bool)
    if t_us.size < 2:
        return out
    gap_us = int(round(min_gap_s * 1e6))
    tree = cKDTree(xy_m)
    # radius is exclusive (< r); query_ball_point is inclusive: shrink by one ulp-ish margin
    for i, near in enumerate(tree.query_ball_point(xy_m, np.nextafter(radius_m, 0.0))):
        near = np.asarray(near, dtype=np.int64)
        near = near[t_us[i] - t_us[near] >= gap_us]
        if near.size and _yaw_ok(yaw_rad[i], yaw_rad[near], max_yaw_deg).any():
            out[i] = True
    return out


def retrieval_correct(
    xy_m: np.ndarray,
    yaw_rad: np.ndarray,
    ranked: np.ndarray,
    radius_m: float,
    max_yaw_deg: float | None = 30.0,
) -> np.ndarray:
    """(n, K) bool: retrieval ``ranked[i, k]`` (an entry index, -1 = none) lies within
    ``radius_m`` and ``max_yaw_deg`` of query ``i``."""
    xy_m = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    yaw_rad = np.asarray(yaw_rad, dtype=np.float64)
    ranked = np.asarray(ranked, dtype=np.int64).reshape(xy_m.shape[0], -1)
    valid = ranked >= 0
    j = np.where(valid, ranked, 0)
    dist = np.linalg.norm(xy_m[j] - xy_m[:, None, :], axis=2)
    ok = valid & (dist < radius_m) & _yaw_ok(yaw_rad[:, None], yaw_rad[j], max_yaw_deg)
    return ok


def recall_at_k(correct: np.ndarray, positives: np.ndarray, k: int) -> float | None:
    """Fraction of the ``positives`` queries with a correct retrieval among their first ``k``
    (``correct``: (n, K) from :func:`retrieval_correct`); None without positives."""
    positives = np.asarray(positives, dtype=bool)
    if not positives.any():
        return None
    hit = np.asarray(correct, dtype=bool)[:, :k].any(axis=1)
    return float(hit[positives].mean())


def pr_curve(
    scores: np.ndarray, correct: np.ndarray, n_positives: int
) -> tuple[np.ndarray, np.ndarray]:
    """(precision, recall) after each detection, detections sorted by falling score.

    ``scores`` / ``correct``: one detection per query that retrieved anything (its best
    retrieval); ``n_positives``: queries with a revisit (recall's denominator)."""
    scores = np.asarray(scores, dtype=np.float64)
    order = np.argsort(-scores, kind="stable")
    ok = np.asarray(correct, dtype=bool)[order]
    tp = np.cumsum(ok)
    precision = tp / np.arange(1, ok.size + 1)
    recall = tp / max(int(n_positives), 1)
    return precision, recall


def average_precision(precision: np.ndarray, recall: np.ndarray, n_positives: int) -> float:
    """Area under the PR curve of :func:`pr_curve` as average precision (0 without positives)."""
    if n_positives <= 0 or precision.size == 0:
        return 0.0
    step = np.diff(np.concatenate([[0.0], recall])) > 0  # the correct detections
    return float(precision[step].sum() / n_positives)


def precision_at_recall(precision: np.ndarray, recall: np.ndarray, level: float) -> float:
    """Best precision at recall >= ``level`` (0 if never reached)."""
    reach = recall >= level - 1e-12
    return float(precision[reach].max()) if reach.any() else 0.0


def place_recognition_metrics(
    t_us: np.ndarray,
    xy_m: np.ndarray,
    yaw_rad: np.ndarray,
    ranked: np.ndarray,
    scores: np.ndarray,
    min_gap_s: float,
    radii_m: Sequence[float] = DEFAULT_RADII_M,
    ks: Sequence[int] = DEFAULT_KS,
    max_yaw_deg: float | None = 30.0,
    curve_radius_m: float = 1.0,
) -> dict:
    """Recall@K within each radius, PR-AUC and precision at recall 0.5 (module docstring).

    ``ranked`` (n, K_max): entry indices retrieved by query ``i``, best first, -1 padded;
    ``scores`` (n, K_max): their scores (higher = more alike). The PR curve (``auc``,
    ``precision_at_recall_0_5``, ``pr_precision`` / ``pr_recall``) uses ``curve_radius_m``;
    ``auc_{r}m`` gives it for every radius. Keys ``recall_at_{K}_{r}m`` (None where no query has
    a revisit), ``n_queries``, ``n_with_revisit_{r}m``, ``precision_at_recall`` (at
    :data:`CURVE_RECALLS`).
    """
    t_us = np.asarray(t_us, dtype=np.int64)
    n = t_us.size
    xy_m = np.asarray(xy_m, dtype=np.float64).reshape(n, 2)
    yaw_rad = np.asarray(yaw_rad, dtype=np.float64).reshape(n)
    ranked = np.asarray(ranked, dtype=np.int64).reshape(n, -1)
    scores = np.asarray(scores, dtype=np.float64).reshape(n, -1)
    out: dict = {"n_queries": int(n)}
    radii = sorted({float(r) for r in (*radii_m, curve_radius_m)})
    for r in radii:
        key = _radius_key(r)
        pos = has_revisit(t_us, xy_m, yaw_rad, r, min_gap_s, max_yaw_deg)
        correct = retrieval_correct(xy_m, yaw_rad, ranked, r, max_yaw_deg)
        out[f"n_with_revisit_{key}"] = int(pos.sum())
        for k in ks:
            out[f"recall_at_{k}_{key}"] = recall_at_k(correct, pos, k)
        detected = ranked[:, 0] >= 0
        precision, recall = pr_curve(scores[detected, 0], correct[detected, 0], int(pos.sum()))
        out[f"auc_{key}"] = average_precision(precision, recall, int(pos.sum()))
        if r == float(curve_radius_m):
            out["auc"] = out[f"auc_{key}"]
            out["precision_at_recall_0_5"] = precision_at_recall(precision, recall, 0.5)
            out["precision_at_recall"] = {
                f"{lv:g}": precision_at_recall(precision, recall, lv) for lv in CURVE_RECALLS
            }
            out["max_recall"] = float(recall[-1]) if recall.size else 0.0
            out["pr_precision"] = precision
            out["pr_recall"] = recall
    return out


def ranked_from_pairs(
    n: int, query: np.ndarray, match: np.ndarray, score: np.ndarray, k_max: int
) -> tuple[np.ndarray, np.ndarray]:
    """(ranked, scores) arrays (n, k_max) from proposal pairs (entry indices), best first per
    query; -1 / NaN where a query made fewer than ``k_max`` proposals."""
    ranked = np.full((n, k_max), -1, dtype=np.int64)
    out_scores = np.full((n, k_max), np.nan)
    query = np.asarray(query, dtype=np.int64)
    match = np.asarray(match, dtype=np.int64)
    score = np.asarray(score, dtype=np.float64)
    order = np.lexsort((-score, query))
    filled = np.zeros(n, dtype=np.int64)
    for idx in order:
        q = query[idx]
        if 0 <= q < n and filled[q] < k_max and 0 <= match[idx] < n:
            ranked[q, filled[q]] = match[idx]
            out_scores[q, filled[q]] = score[idx]
            filled[q] += 1
    return ranked, out_scores


def run_place_recognition(
    closures: np.ndarray,
    ground_truth: np.ndarray,
    node_times_us: np.ndarray,
    min_gap_s: float = 10.0,
    max_yaw_deg: float | None = 30.0,
    k_max: int = max(DEFAULT_KS),
) -> dict:
    """The ``place_recognition`` block of a run's ``metrics.json``: the metrics above over the
    proposals the run made (every row of ``loop_closures.csv``, accepted or not; node ids index
    ``node_times_us``), the ground truth interpolated at the node times.

    The proposer keeps only its ``top_k`` best proposals above its threshold, so Recall@K for
    ``K > top_k`` equals Recall@top_k, and the PR curve ends at the recall its threshold allows.
    Rows without a finite score are left out: they are the back-end's own proximity proposals
    (``graph.loop.proximity_*``), not the place descriptor's. The curves themselves are left out
    (JSON-friendly)."""
    from fusion_slam.eval.align import interpolate_poses, positions

    t = np.asarray(node_times_us, dtype=np.int64).reshape(-1)
    gt = interpolate_poses(ground_truth, t)
    rows = np.asarray(closures)
    rows = rows[np.isfinite(rows["score"])]
    ranked, scores = ranked_from_pairs(t.size, rows["query"], rows["match"], rows["score"], k_max)
    out = place_recognition_metrics(
        t, positions(gt), gt["yaw_rad"], ranked, scores, min_gap_s, max_yaw_deg=max_yaw_deg
    )
    out.pop("pr_precision")
    out.pop("pr_recall")
    return out
