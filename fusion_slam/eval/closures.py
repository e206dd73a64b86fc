"""Loop-closure and place re-use bookkeeping checked against the ground truth.

Pure functions over arrays, no I/O; poses are :data:`fusion_slam.types.POSE2_DTYPE`.

- Loop closures: a closure is *true* when the ground-truth positions of its two nodes are within
  ``distance_m``. A node is a ground-truth *revisit* when an earlier node at least
  ``min_time_gap_s`` older lies within ``distance_m`` and ``max_yaw_deg`` of it. Precision =
  true accepted / accepted; recall = revisit nodes with at least one true accepted closure (the
  node being the later of the pair) / revisit nodes. Undefined ratios are ``None``.
- Heading factors (``heading_only`` rows: registrations whose place was rejected, used as yaw-only
  constraints): ``heading_factors`` counts them, ``heading_yaw_error_median_deg`` / ``_p90_deg``
  compare their measured relative heading with the ground truth's. They are not closures.
  Ridge factors (``ridge`` rows, heading factors that also fix the position across a ridge):
  ``ridge_factors`` counts them, ``ridge_across_error_median_m`` / ``_p90_m`` compare their
  measured position across the ridge with the ground truth's.
- Place re-use (rows of :data:`fusion_slam.types.PLACE_REUSE_DTYPE`): a registered offset more
  than ``distance_m`` from the ground-truth relative pose is a false re-use.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.spatial import cKDTree

from fusion_slam.eval.accuracy import MetricsError
from fusion_slam.eval.align import as_poses, interpolate_poses, positions
from fusion_slam.io.closures_csv import CLOSURE_DTYPE
from fusion_slam.io.gt_coverage import covered
from fusion_slam.types import ClosureDecision, wrap_angle

_OPTIONAL_FLOATS = ("score", "dyaw_rad", "dx_m", "dy_m", "sigma_across_m", "ridge_yaw_rad")
_OPTIONAL_BOOLS = ("heading_only", "ridge")
_REVISIT_CHUNK = 256  # nodes per KD-tree ball query in ground_truth_revisits (the lists of
# neighbours hold Python ints: a route flown 28 times has ~100 per node)


# -- loop closures ---------------------------------------------------------------------------------
def closure_table(closures: Sequence[ClosureDecision] | np.ndarray | Mapping) -> np.ndarray:
    """Closures as a :data:`CLOSURE_DTYPE` array, from a list of :class:`ClosureDecision`, a
    structured array, or a mapping of columns (``accepted`` as bool or 0/1)."""
    if isinstance(closures, np.ndarray) and closures.dtype.names is not None:
        cols = {n: closures[n] for n in closures.dtype.names}
        n = closures.shape[0]
    elif isinstance(closures, Mapping):
        cols = {k: np.asarray(v) for k, v in closures.items()}
        n = len(next(iter(cols.values()))) if cols else 0
    else:
        items = list(closures)
        for c in items:
            if not isinstance(c, ClosureDecision):
                raise MetricsError(f"expected ClosureDecision items, got {type(c).__name__}")
        cols = {n: np.array([getattr(c, n) for c in items]) for n in CLOSURE_DTYPE.names}
        n = len(items)
    out = np.zeros(n, dtype=CLOSURE_DTYPE)
    if n == 0:
        return out
    for name in CLOSURE_DTYPE.names:
        if name not in cols:
            if name in _OPTIONAL_FLOATS:
                out[name] = np.nan
                continue
            if name in _OPTIONAL_BOOLS:
                continue  # zeros: False
            raise MetricsError(f"closure table has no '{name}' column")
        values = np.asarray(cols[name]).reshape(-1)
        if values.shape[0] != n:
            raise MetricsError(f"closure column '{name}' has {values.shape[0]} rows, expected {n}")
        if name in ("accepted", *_OPTIONAL_BOOLS) and values.dtype.kind in "USO":
            values = np.isin(np.char.lower(values.astype(str)), ("1", "true", "yes"))
        try:
            out[name] = values.astype(out[name].dtype)
        except (TypeError, ValueError) as exc:
            raise MetricsError(f"closure column '{name}' is not numeric: {exc}") from None
    return out


def ground_truth_revisits(
    node_times_us: np.ndarray,
    ground_truth: np.ndarray,
    distance_m: float = 1.0,
    max_yaw_deg: float = 30.0,
    min_time_gap_s: float = 10.0,
) -> np.ndarray:
    """(n,) bool: node k revisits a place, i.e. an earlier node at least ``min_time_gap_s`` older
    has a ground-truth position within ``distance_m`` and yaw within ``max_yaw_deg``."""
    t = np.asarray(node_times_us, dtype=np.int64).reshape(-1)
    out = np.zeros(t.size, dtype=bool)
    if t.size < 2:
        return out
    gt = interpolate_poses(ground_truth, t)
    xy = positions(gt)
    yaw = gt["yaw_rad"]
    tree = cKDTree(xy)
    gap_us = min_time_gap_s * 1e6
    max_yaw = math.radians(max_yaw_deg)
    # in chunks of nodes: a route flown many times has millions of pairs within distance_m
    for lo in range(0, t.size, _REVISIT_CHUNK):
        hi = min(t.size, lo + _REVISIT_CHUNK)
        for k, near in enumerate(tree.query_ball_point(xy[lo:hi], r=distance_m, p=2.0), lo):
            near = np.asarray(near, dtype=np.int64)
            older = near[(t[near] <= t[k] - gap_us) & (near != k)]
            if older.size and np.any(np.abs(wrap_angle(yaw[older] - yaw[k])) < max_yaw):
                out[k] = True
    return out


def _verifiable(gt: np.ndarray, t_us: np.ndarray, max_gap_us: int | None) -> np.ndarray:
    """(n,) bool: times inside the ground truth's span, and (with ``max_gap_us``) covered by it."""
    t = np.asarray(t_us, dtype=np.int64)
    if max_gap_us is not None:
        return covered(gt["t_us"], t, max_gap_us)
    return (t >= gt["t_us"][0]) & (t <= gt["t_us"][-1])


def loop_closure_metrics(
    closures: Sequence[ClosureDecision] | np.ndarray | Mapping,
    ground_truth: np.ndarray | None,
    node_times_us: np.ndarray | None = None,
    distance_m: float = 1.0,
    max_yaw_deg: float = 30.0,
    min_time_gap_s: float = 10.0,
    max_gap_us: int | None = None,
) -> dict:
    """Counts, precision and recall of loop closures (see the module docstring).

    Without ground truth only ``loop_closures_proposed`` / ``loop_closures_accepted`` are
    returned. Without ``node_times_us`` the recall (and ``gt_revisits``) is ``None``. Closures whose
    node times fall outside the ground-truth span (or, with ``max_gap_us``, at times the ground
    truth does not cover: :mod:`fusion_slam.io.gt_coverage`) are counted in
    ``loop_closures_unverifiable`` and left out of precision and recall; so are such nodes from
    the revisits.
    """
    table = closure_table(closures)
    out: dict = {
        "loop_closures_proposed": int(table.size),
        "loop_closures_accepted": int(np.count_nonzero(table["accepted"])),
        "heading_factors": int(np.count_nonzero(table["heading_only"])),
    }
    if ground_truth is None or np.asarray(ground_truth).size == 0:
        return out
    gt = as_poses(ground_truth, "ground truth")
    inside = _verifiable(gt, table["query_t_us"], max_gap_us) & _verifiable(
        gt, table["match_t_us"], max_gap_us
    )
    q = positions(interpolate_poses(gt, table["query_t_us"]))
    m = positions(interpolate_poses(gt, table["match_t_us"]))
    true = inside & (np.hypot(q[:, 0] - m[:, 0], q[:, 1] - m[:, 1]) <= distance_m)
    acc = table["accepted"] & inside
    heading = table["heading_only"] & inside
    if heading.any():
        yaw_q = interpolate_poses(gt, table["query_t_us"][heading])["yaw_rad"]
        yaw_m = interpolate_poses(gt, table["match_t_us"][heading])["yaw_rad"]
        err_deg = np.degrees(np.abs(wrap_angle(table["dyaw_rad"][heading] - (yaw_q - yaw_m))))
        out["heading_yaw_error_median_deg"] = float(np.median(err_deg))
        out["heading_yaw_error_p90_deg"] = float(np.percentile(err_deg, 90))
    ridge = heading & table["ridge"]
    out["ridge_factors"] = int(np.count_nonzero(table["heading_only"] & table["ridge"]))
    if ridge.any():
        err_m = np.abs(_across_error_m(gt, table[ridge]))
        out["ridge_across_error_median_m"] = float(np.median(err_m))
        out["ridge_across_error_p90_m"] = float(np.percentile(err_m, 90))
    n_acc, n_true_acc = int(np.count_nonzero(acc)), int(np.count_nonzero(acc & true))
    out.update(
        {
            "loop_closures_true": n_true_acc,
            "loop_closures_false": n_acc - n_true_acc,
            "loop_closures_unverifiable": int(np.count_nonzero(~inside)),
            "proposals_true": int(np.count_nonzero(true)),
            "proposal_precision": (
                float(np.count_nonzero(true) / np.count_nonzero(inside)) if inside.any() else None
            ),
            "loop_closure_precision": n_true_acc / n_acc if n_acc else None,
            "loop_closure_recall": None,
            "gt_revisits": None,
        }
    )
    if node_times_us is None:
        return out
    nodes = np.asarray(node_times_us, dtype=np.int64).reshape(-1)
    in_span = _verifiable(gt, nodes, max_gap_us)
    revisit = np.zeros(nodes.size, dtype=bool)
    revisit[in_span] = ground_truth_revisits(
        nodes[in_span], gt, distance_m, max_yaw_deg, min_time_gap_s
    )
    n_rev = int(np.count_nonzero(revisit))
    out["gt_revisits"] = n_rev
    if n_rev == 0:
        return out
    good = acc & true
    later_t = np.maximum(table["query_t_us"], table["match_t_us"])[good]
    if later_t.size:
        k = np.clip(np.searchsorted(nodes, later_t), 0, nodes.size - 1)
        k_prev = np.clip(k - 1, 0, nodes.size - 1)
        k = np.where(np.abs(nodes[k_prev] - later_t) < np.abs(nodes[k] - later_t), k_prev, k)
        found = np.zeros(nodes.size, dtype=bool)
        found[k] = True
        out["loop_closure_recall"] = float(np.count_nonzero(found & revisit) / n_rev)
    else:
        out["loop_closure_recall"] = 0.0
    return out


def gt_offset_xy(
    gt: np.ndarray, frame_t_us: np.ndarray, t_us: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth position (x, y, m) at ``t_us`` in the ground-truth frame at ``frame_t_us``."""
    a, b = interpolate_poses(gt, frame_t_us), interpolate_poses(gt, t_us)
    c, s = np.cos(a["yaw_rad"]), np.sin(a["yaw_rad"])
    dx, dy = b["x_m"] - a["x_m"], b["y_m"] - a["y_m"]
    return c * dx + s * dy, -s * dx + c * dy


def _across_error_m(gt: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Measured minus ground-truth position of the query in the match's frame, across each
    row's ridge (m)."""
    gt_x, gt_y = gt_offset_xy(gt, rows["match_t_us"], rows["query_t_us"])
    ex, ey = rows["dx_m"] - gt_x, rows["dy_m"] - gt_y
    return -ex * np.sin(rows["ridge_yaw_rad"]) + ey * np.cos(rows["ridge_yaw_rad"])


def place_reuse_metrics(
    reuses: np.ndarray,
    ground_truth: np.ndarray | None,
    distance_m: float = 1.0,
    max_gap_us: int | None = None,
) -> dict:
    """Keyframes registered to old places (rows of ``PLACE_REUSE_DTYPE``) checked against ground
    truth: ``keyframes_reused`` (re-uses), ``reuse_confirmations`` (registrations that closed a
    new place before re-use started), ``place_reuse_false`` (the registered offset of either
    kind is more than ``distance_m`` from the ground-truth relative pose, like a false loop
    closure) and the offset's position error median / p90 (m); only rows whose two times the
    ground truth covers (its span; with ``max_gap_us``, :mod:`fusion_slam.io.gt_coverage`)."""
    reuses = np.asarray(reuses)
    confirming = reuses["new_place"] != 0
    out: dict = {
        "keyframes_reused": int(np.count_nonzero(~confirming)),
        "reuse_confirmations": int(np.count_nonzero(confirming)),
    }
    if ground_truth is None or np.asarray(ground_truth).size == 0 or reuses.size == 0:
        return out
    gt = as_poses(ground_truth, "ground truth")
    inside = _verifiable(gt, reuses["place_t_us"], max_gap_us) & _verifiable(
        gt, reuses["t_us"], max_gap_us
    )
    r = reuses[inside]
    if r.size == 0:
        return out
    gt_x, gt_y = gt_offset_xy(gt, r["place_t_us"], r["t_us"])  # in the place's frame
    err = np.hypot(r["dx_m"] - gt_x, r["dy_m"] - gt_y)
    out["place_reuse_false"] = int(np.count_nonzero(err > distance_m))
    out["place_reuse_error_median_m"] = float(np.median(err))
    out["place_reuse_error_p90_m"] = float(np.percentile(err, 90))
    return out
