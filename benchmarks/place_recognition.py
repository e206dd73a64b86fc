"""Place recognition of the SNN-STDP front-end on the simulated warehouse flights.

For seq1, seq2, seq3 and seq3_lit (seq3's paths with the lights on: the like-for-like reference for
what light switching costs; ``fusion_slam.sim`` presets, seed 0 or ``--seed``, which also seeds the
networks; cached in .benchmarks/) the fusion front-end runs over the whole flight (1 s chunks,
learning on, default config) and every 10 Hz code is given to a
:class:`~fusion_slam.frontends.proposals.LoopProposer`. The DVS and radar codes are the first 128
and last 64 elements of the fusion code: each ensemble has its own seed and the scaling is per
element, so this is exactly what the ``dvs`` and ``radar`` modalities give (the DVS slice times
``fusion_dvs_weight``, which leaves its cosines unchanged; checked by
``tests/test_frontend_api.py``).

Ground truth: a past code j is a true revisit of code i if ``t_i - t_j >= exclude_recent_s``,
the ground-truth positions are closer than 1 m and the yaws differ by less than 30 degrees.

- PR curve / AUC: each code's best proposal (``top_k = 1``, any score) is a detection with that
  score; sweeping the threshold gives precision = true best matches / detections and recall =
  true best matches / codes that have a true revisit. AUC is the area under that curve
  (average precision: the mean of the precision at each true detection, over all positives);
  ``p_at_r50`` the best precision at recall >= 0.5. The curve itself is printed as the best
  precision at recall >= 0.1, 0.25, 0.5, 0.75 and 0.9 (interpolated precision).
- Operating point: the configured ``theta`` of the modality and ``top_k``: precision of all
  proposals and recall of the codes with a true revisit that got at least one true proposal.

Sequence matching (rows ``fusion-seq20``, ``dvs-seq20``, ``radar-seq20``): the same codes with the
proposer's ``sequence_length = 20`` (2 s of codes) and the configured slopes, SeqSLAM-style (see
``fusion_slam.frontends.proposals``); the pipeline default is the paper's single-code matching.

Input reference (rows ``input-dvs``, ``input-radar``, ``input-fusion``): the spikes the ensembles
receive, summed over the same 100 ms windows (the DVS grid pooled 5 x 5 to 13 x 17 per polarity to
keep it small), scaled on line like the codes and proposed the same way. It shows how much of a
miss is the sensors' aliasing (the warehouse's aisles look alike to the raw input too) and how
much the SNN codes lose (for example on revisits of the first seconds, while the dictionaries are
still learning).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit_json, print_table  # noqa: E402
from snn_speed import radar_period_us, sim_sequence  # noqa: E402

from fusion_slam.config.frontend import FrontendConfig  # noqa: E402

MODALITY_SLICES = {"dvs": slice(0, 128), "radar": slice(128, 192), "fusion": slice(0, 192)}
GT_DISTANCE_M = 1.0
GT_YAW_DEG = 30.0
INPUT_POOL_PX = 5  # the DVS input reference pools 65 x 86 to 13 x 17
SEQUENCE_LENGTH = 20  # codes (2 s at 10 Hz) in the sequence-matching rows
RECALL_LEVELS = (0.1, 0.25, 0.5, 0.75, 0.9)  # where the PR curve is printed


class InputTap:
    """Wraps an ensemble's ``run``: sums its input spikes per code window (window == period)."""

    def __init__(self, ensemble, period_bins: int) -> None:
        self.run_ensemble = ensemble.run
        self.n_inputs = ensemble.n_inputs
        self.period_bins = period_bins
        self.bins_seen = 0
        self.windows: dict[int, np.ndarray] = {}
        ensemble.run = self.run

    def run(self, indptr: np.ndarray, indices: np.ndarray, learning: bool | None = None):
        n_bins = len(indptr) - 1
        window = (np.arange(n_bins) + self.bins_seen) // self.period_bins
        per_spike = np.repeat(window, np.diff(indptr))
        for w in np.unique(window):
            row = self.windows.setdefault(int(w), np.zeros(self.n_inputs, dtype=np.float32))
            np.add.at(row, indices[per_spike == w], 1.0)
        self.bins_seen += n_bins
        return self.run_ensemble(indptr, indices, learning)

    def rows(self, n_codes: int) -> np.ndarray:
        """(n_codes, n_inputs): input spikes of the window that code i averages."""
        out = np.zeros((n_codes, self.n_inputs), dtype=np.float32)
        for w, row in self.windows.items():
            if w < n_codes:
                out[w] = row
        return out


def _pool(rows: np.ndarray, grid: tuple[int, int], k: int) -> np.ndarray:
    n_r, n_c = grid[0] // k, grid[1] // k
    x = rows.reshape(len(rows), grid[0], grid[1])[:, : n_r * k, : n_c * k]
    return x.reshape(len(rows), n_r, k, n_c, k).sum(axis=(2, 4)).reshape(len(rows), -1)


def fusion_codes(
    path: Path, config: FrontendConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Codes (n, 192), their times (µs), the ground-truth poses at those times, and the input
    reference (n, dvs+ | dvs- | radar): input spikes per code window, the DVS pooled."""
    from fusion_slam.frontends.frontend import SnnFrontend
    from fusion_slam.io.sequence import SequenceReader

    if config.window_bins != config.code_period_bins:
        raise SystemExit("the input reference needs average_window_s == 1 / code_rate_hz")
    with SequenceReader(path) as reader:
        meta = reader.meta
        fe = SnnFrontend(
            config, "fusion", meta.sensor_width, meta.sensor_height, radar_period_us(reader)
        )
        taps = {n: InputTap(e, config.code_period_bins) for n, e in fe.ensembles.items()}
        codes = [c for chunk in reader.iter_chunks(1_000_000) for c in fe.process(chunk)]
        gt = reader.read_ground_truth()
    t_us = np.array([c.t_us for c in codes], dtype=np.int64)
    k = np.clip(np.searchsorted(gt["t_us"], t_us, side="right") - 1, 0, gt.size - 1)
    grid = (config.dvs_rows, config.dvs_cols)
    inputs = [_pool(taps[n].rows(len(codes)), grid, INPUT_POOL_PX) for n in ("dvs+", "dvs-")]
    inputs.append(taps["radar"].rows(len(codes)))
    return np.array([c.code for c in codes]), t_us, gt[k], np.hstack(inputs)


def scaled_inputs(inputs: np.ndarray, config: FrontendConfig) -> np.ndarray:
    """The input reference as rates (Hz), scaled on line with the codes' scaler settings."""
    from fusion_slam.frontends.codes import OnlineScaler

    scaler = OnlineScaler(
        inputs.shape[1], config.scaling, config.scaling_ewma_alpha, config.scaling_eps
    )
    return np.array([scaler(row / config.average_window_s) for row in inputs])


def revisit_matrix(t_us: np.ndarray, poses: np.ndarray, exclude_s: float) -> np.ndarray:
    """(n, n) bool: j is a ground-truth revisit of i (old enough, < 1 m, < 30 deg)."""
    xy = np.stack([poses["x_m"], poses["y_m"]], axis=1)
    dist = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
    dyaw = np.abs(np.angle(np.exp(1j * (poses["yaw_rad"][:, None] - poses["yaw_rad"][None, :]))))
    old = (t_us[:, None] - t_us[None, :]) >= int(round(exclude_s * 1e6))
    return old & (dist < GT_DISTANCE_M) & (dyaw < np.deg2rad(GT_YAW_DEG))


def evaluate(
    codes: np.ndarray,
    t_us: np.ndarray,
    truth: np.ndarray,
    cfg: FrontendConfig,
    theta: float,
    sequence_length: int = 1,
) -> dict:
    """PR curve of the best proposals, its AUC, and the configured operating point."""
    from fusion_slam.frontends.proposals import LoopProposer

    common = {
        "exclude_recent_s": cfg.exclude_recent_s,
        "sequence_length": sequence_length,
        "sequence_slopes": cfg.sequence_slopes,
    }
    best = LoopProposer(theta=-np.inf, top_k=1, **common)
    oper = LoopProposer(theta=theta, top_k=cfg.top_k, **common)
    scores, correct = [], []
    n_prop = n_true_prop = n_hit = 0
    for i, code in enumerate(codes):
        for p in best.add(i, int(t_us[i]), code):
            scores.append(p.score)
            correct.append(bool(truth[i, p.match]))
        props = oper.add(i, int(t_us[i]), code)
        hits = [bool(truth[i, p.match]) for p in props]
        n_prop += len(props)
        n_true_prop += sum(hits)
        n_hit += any(hits)
    n_pos = int(truth.any(axis=1).sum())
    order = np.argsort(-np.array(scores), kind="stable")
    ok = np.array(correct, dtype=bool)[order]
    tp = np.cumsum(ok)
    precision = tp / np.arange(1, ok.size + 1)
    recall = tp / max(n_pos, 1)
    auc = float(precision[ok].sum() / max(n_pos, 1))
    curve = {
        r: float(precision[recall >= r].max()) if (recall >= r).any() else 0.0
        for r in RECALL_LEVELS
    }
    return {
        "auc": auc,
        "p_at_r50": curve[0.5],
        "precision_at_recall": curve,
        "max_recall": float(recall[-1]) if recall.size else 0.0,
        "n_codes": int(codes.shape[0]),
        "n_with_revisit": n_pos,
        "op_precision": n_true_prop / n_prop if n_prop else float("nan"),
        "op_recall": n_hit / max(n_pos, 1),
        "op_proposals": n_prop,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON last")
    parser.add_argument("--sequences", default="seq1,seq2,seq3,seq3_lit")
    parser.add_argument(
        "--seed", type=int, default=0, help="simulator and network seed (default 0)"
    )
    args = parser.parse_args()
    cfg = FrontendConfig(seed=args.seed)
    figures: dict = {}
    rows, curve_rows = [], []
    for seq in args.sequences.split(","):
        path = sim_sequence(seq, args.seed)
        started = time.perf_counter()
        codes, t_us, poses, inputs = fusion_codes(path, cfg)
        wall = time.perf_counter() - started
        truth = revisit_matrix(t_us, poses, cfg.exclude_recent_s)
        inputs = scaled_inputs(inputs, cfg)
        n_dvs = 2 * (cfg.dvs_rows // INPUT_POOL_PX) * (cfg.dvs_cols // INPUT_POOL_PX)
        input_slices = {
            "input-dvs": slice(0, n_dvs),
            "input-radar": slice(n_dvs, None),
            "input-fusion": slice(0, None),
        }
        runs = [(m, codes[:, cols], m, 1) for m, cols in MODALITY_SLICES.items()]
        runs += [
            (f"{m}-seq{SEQUENCE_LENGTH}", codes[:, cols], m, SEQUENCE_LENGTH)
            for m, cols in MODALITY_SLICES.items()
        ]
        runs += [(m, inputs[:, cols], m[6:], 1) for m, cols in input_slices.items()]
        for modality, features, theta_of, length in runs:
            res = evaluate(features, t_us, truth, cfg, cfg.theta(theta_of), length)
            key_name = modality.replace("-", "_")
            for key in ("auc", "p_at_r50", "op_precision", "op_recall"):
                figures[f"{seq}_{key_name}_{key}"] = res[key]
            curve = res["precision_at_recall"]
            figures[f"{seq}_{key_name}_pr_curve"] = {f"{r:g}": p for r, p in curve.items()}
            curve_rows.append([seq, modality, *curve.values()])
            rows.append(
                [
                    seq,
                    modality,
                    res["auc"],
                    res["p_at_r50"],
                    res["max_recall"],
                    f"{res['n_with_revisit']}/{res['n_codes']}",
                    f"{cfg.theta(theta_of):g}",
                    res["op_precision"],
                    res["op_recall"],
                    res["op_proposals"],
                ]
            )
        figures[f"{seq}_frontend_wall_s"] = wall
    print_table(
        "place recognition (GT revisit: < 1 m, < 30 deg, >= 10 s older)",
        [
            "seq",
            "modality",
            "AUC",
            "P@R>=0.5",
            "max R",
            "revisits",
            "theta",
            "op P",
            "op R",
            "op n",
        ],
        rows,
    )
    print_table(
        "precision-recall curve (best precision at recall >= R)",
        ["seq", "modality", *(f"R>={r:g}" for r in RECALL_LEVELS)],
        curve_rows,
    )
    checks = []
    seq_rows = f"fusion_seq{SEQUENCE_LENGTH}"
    for seq in args.sequences.split(","):
        for fusion, dvs, radar in (
            ("fusion", "dvs", "radar"),
            (seq_rows, f"dvs_seq{SEQUENCE_LENGTH}", f"radar_seq{SEQUENCE_LENGTH}"),
        ):
            f = figures[f"{seq}_{fusion}_auc"]
            beats = f > figures[f"{seq}_{dvs}_auc"] and f > figures[f"{seq}_{radar}_auc"]
            figures[f"{seq}_{fusion}_beats_single"] = bool(beats)
            checks.append([f"{seq}: {fusion} AUC > {dvs} and > {radar}", beats])
    for fusion in ("fusion", seq_rows):
        if f"seq2_{fusion}_p_at_r50" in figures:
            p50 = figures[f"seq2_{fusion}_p_at_r50"]
            checks.append([f"seq2: {fusion} P >= 0.9 at R >= 0.5 ({p50:.2f})", p50 >= 0.9])
        for ref, name in (("seq2", "seq2"), ("seq3_lit", "the same paths lit")):
            if f"{ref}_{fusion}_auc" in figures and f"seq3_{fusion}_auc" in figures:
                drop = 1.0 - figures[f"seq3_{fusion}_auc"] / max(
                    figures[f"{ref}_{fusion}_auc"], 1e-12
                )
                key = "seq2" if ref == "seq2" else "lit"
                figures[f"seq3_vs_{key}_{fusion}_auc_drop"] = drop
                checks.append(
                    [f"seq3 {fusion} AUC drop vs {name} <= 10% ({100 * drop:.1f}%)", drop <= 0.10]
                )
    print_table("targets", ["target", "met"], checks)
    if args.json:
        emit_json(figures)


if __name__ == "__main__":
    main()
