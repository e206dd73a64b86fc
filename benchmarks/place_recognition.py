"""Place recognition of the SNN-STDP front-end on the simulated warehouse and generalisation flights.

For seq1, seq2, seq3 and seq3_lit (seq3's paths with the lights on: the like-for-like reference for
what light switching costs; ``fusion_slam.sim`` presets, seed 0 or ``--seed``, which also seeds the
networks; cached in .benchmarks/), or for flights of ``benchmarks/generalization.py`` named as it
names them (``--sequences office_loop_s0_140s,hall_loop_s0_140s``: world, pattern, the flight's own
seed, duration; the networks still seeded by ``--seed``), the fusion front-end runs over the whole
flight (1 s chunks, learning on, default config) and every 10 Hz code is given to a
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
still learning). They are what the pipeline's ``proposer.kind: raw`` proposes with (one code of
``fusion_slam.frontends.windows``, computed in the same pass over the sequence).

Baselines (rows ``scan_context``, ``sad``, ``sad-single``; ``fusion_slam.config.proposer``
defaults): radar Scan Context of the body-frame detections of the last 0.5 s (ring-key KD-tree
candidates, column shifts for rotation), and patch-normalised event-frame SAD with SeqSLAM-style
sequences of 20 codes (``sad``) or single frames (``sad-single``). Their operating point uses
their own thresholds (``proposer.theta_*``).

VPR-Bench metrics (``fusion_slam.eval.vpr``; every row): Recall@1 / @5 / @10 within 1 m and 2 m
(a query with a revisit within the radius and 30 degrees retrieves one among its K best), from
each code's 10 best retrievals (any score). ``--json`` adds a ``results`` list (per sequence and
row: ``sequence``, ``proposer``, ``kind``, ``auc``, ``recall_at_{1,5,10}_{1,2}m``,
``precision_at_recall_0_5``); the PR curves are written as one PNG per sequence
(``--out``, default .benchmarks/place_recognition/pr_<seq>.png), one curve per row.

``--end-to-end``: fusion / gtsam runs of the pipeline with each ``proposer.kind`` (snn, raw,
scan_context, sad) on the sequences (``fusion_slam.experiments.run_matrix``, a config override per
proposer), one table of MAE_L and loop-closure recall (JSON key ``end_to_end``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CACHE, emit_json, print_table  # noqa: E402
from snn_speed import radar_period_us, sim_sequence  # noqa: E402

from fusion_slam.config.frontend import FrontendConfig  # noqa: E402
from fusion_slam.config.proposer import ProposerConfig  # noqa: E402

MODALITY_SLICES = {"dvs": slice(0, 128), "radar": slice(128, 192), "fusion": slice(0, 192)}
GT_DISTANCE_M = 1.0
GT_YAW_DEG = 30.0
INPUT_POOL_PX = 5  # the DVS input reference pools 65 x 86 to 13 x 17
SEQUENCE_LENGTH = 20  # codes (2 s at 10 Hz) in the sequence-matching rows
RECALL_LEVELS = (0.1, 0.25, 0.5, 0.75, 0.9)  # where the PR curve is printed
K_MAX = 10  # retrievals per code kept for Recall@K
VPR_KEYS = tuple(f"recall_at_{k}_{r}m" for r in (1, 2) for k in (1, 5, 10)) + ("auc_2m",)
KINDS = {"fusion": "snn", "dvs": "snn", "radar": "snn", "input-fusion": "raw",
         "input-dvs": "raw", "input-radar": "raw", "scan_context": "scan_context",
         "sad": "sad", "sad-single": "sad"}  # fmt: skip
PROPOSER_KINDS = ("snn", "raw", "scan_context", "sad")  # --end-to-end


def sequence_features(path: Path, config: FrontendConfig, proposer: ProposerConfig) -> dict:
    """One pass over the sequence: the fusion codes (n, 192), their times (µs), the ground-truth
    poses at those times, the raw input (n, dvs+ | dvs- | radar; unscaled counts), the SAD event
    frames and the Scan Contexts of the same windows."""
    from fusion_slam.frontends.frontend import SnnFrontend
    from fusion_slam.frontends.sad import EventFrameCoder
    from fusion_slam.frontends.scan_context import scan_context
    from fusion_slam.frontends.windows import InputWindows, raw_input_vector
    from fusion_slam.io.sequence import SequenceReader

    event_frame = EventFrameCoder(pool_px=proposer.sad_pool_px, patch_px=proposer.sad_patch_px)
    sc = {
        "n_rings": proposer.sc_rings,
        "n_sectors": proposer.sc_sectors,
        "max_range_m": proposer.sc_max_range_m,
    }
    with SequenceReader(path) as reader:
        meta = reader.meta
        period = radar_period_us(reader)
        fe = SnnFrontend(config, "fusion", meta.sensor_width, meta.sensor_height, period)
        windows = InputWindows(
            config,
            sensor_width=meta.sensor_width,
            sensor_height=meta.sensor_height,
            radar_frame_period_us=period,
            radar_to_body=np.asarray(meta.radar_to_body, dtype=np.float64),
            points_window_s=proposer.sc_window_s,
            uses_dvs=True,
        )
        codes, wins = [], []
        for chunk in reader.iter_chunks(1_000_000):
            codes.extend(fe.process(chunk))
            wins.extend(windows.process(chunk))
        gt = reader.read_ground_truth()
    n = min(len(codes), len(wins))
    codes, wins = codes[:n], wins[:n]
    t_us = np.array([c.t_us for c in codes], dtype=np.int64)
    if not np.array_equal(t_us, [w.t_us for w in wins]):
        raise SystemExit("internal: code and input windows are not aligned")
    k = np.clip(np.searchsorted(gt["t_us"], t_us, side="right") - 1, 0, gt.size - 1)
    return {
        "codes": np.array([c.code for c in codes]),
        "t_us": t_us,
        "poses": gt[k],
        "inputs": np.array([raw_input_vector(w, "fusion", INPUT_POOL_PX) for w in wins]),
        "event_frames": np.array([event_frame(w) for w in wins]),
        "scan_contexts": np.array([scan_context(w.points_xy, **sc).ravel() for w in wins]),
    }


def sequence_path(name: str, seed: int) -> Path:
    """The cached sequence file of ``name``: a warehouse preset (seq1, seq2, seq3, seq3_lit;
    simulator seed ``seed``) or a generalisation flight named as ``benchmarks/generalization.py``
    names it, ``<world>_<pattern>_s<seed>_<duration>s`` (for example ``office_loop_s0_140s``:
    the --quick tuning flight; its own seed, any world, pattern and duration)."""
    from generalization import Flight, flight_sequence

    from fusion_slam import FusionSlamError

    try:
        flight = Flight.from_name(name)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    if flight is not None:
        return flight_sequence(flight)
    try:
        return sim_sequence(name, seed)
    except FusionSlamError as exc:
        raise SystemExit(
            f"unknown sequence {name!r} ({exc}; or a flight such as office_loop_s0_140s)"
        ) from None


def revisit_matrix(t_us: np.ndarray, poses: np.ndarray, exclude_s: float) -> np.ndarray:
    """(n, n) bool: j is a ground-truth revisit of i (old enough, < 1 m, < 30 deg)."""
    xy = np.stack([poses["x_m"], poses["y_m"]], axis=1)
    dist = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
    dyaw = np.abs(np.angle(np.exp(1j * (poses["yaw_rad"][:, None] - poses["yaw_rad"][None, :]))))
    old = (t_us[:, None] - t_us[None, :]) >= int(round(exclude_s * 1e6))
    return old & (dist < GT_DISTANCE_M) & (dyaw < np.deg2rad(GT_YAW_DEG))


def fusion_codes(
    path: Path, config: FrontendConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Codes (n, 192), their times (µs), the ground-truth poses at those times, and the input
    reference (n, dvs+ | dvs- | radar): input spikes per code window, the DVS pooled."""
    f = sequence_features(path, config, ProposerConfig())
    return f["codes"], f["t_us"], f["poses"], f["inputs"]


def scaled_inputs(inputs: np.ndarray, config: FrontendConfig) -> np.ndarray:
    """The input reference as rates (Hz), scaled on line with the codes' scaler settings (what
    ``fusion_slam.frontends.windows.RawInputCoder`` gives the pipeline's ``raw`` proposer)."""
    from fusion_slam.frontends.codes import OnlineScaler

    scaler = OnlineScaler(
        inputs.shape[1], config.scaling, config.scaling_ewma_alpha, config.scaling_eps
    )
    return np.array([scaler(row / config.average_window_s) for row in inputs])


def evaluate(
    codes: np.ndarray,
    t_us: np.ndarray,
    truth: np.ndarray,
    cfg: FrontendConfig,
    theta: float,
    sequence_length: int = 1,
    poses: np.ndarray | None = None,
    make_proposer=None,
) -> dict:
    """PR curve of the best proposals, its AUC, and the configured operating point; with
    ``poses`` also the VPR-Bench metrics of ``fusion_slam.eval.vpr`` (from the 10 best
    retrievals of every code). ``make_proposer(theta, top_k)`` builds the proposer (default: the
    cosine :class:`LoopProposer` with ``sequence_length``)."""
    from fusion_slam.eval import vpr
    from fusion_slam.frontends.proposals import LoopProposer

    if make_proposer is None:
        common = {
            "exclude_recent_s": cfg.exclude_recent_s,
            "sequence_length": sequence_length,
            "sequence_slopes": cfg.sequence_slopes,
        }

        def make_proposer(theta: float, top_k: int):
            return LoopProposer(theta=theta, top_k=top_k, **common)

    best = make_proposer(-np.inf, K_MAX)
    oper = make_proposer(theta, cfg.top_k)
    n = codes.shape[0]
    ranked = np.full((n, K_MAX), -1, dtype=np.int64)
    ranked_scores = np.full((n, K_MAX), np.nan)
    scores, correct = [], []
    n_prop = n_true_prop = n_hit = 0
    for i, code in enumerate(codes):
        props = best.add(i, int(t_us[i]), code)
        for k, p in enumerate(props):
            ranked[i, k], ranked_scores[i, k] = p.match, p.score
        if props:
            scores.append(props[0].score)
            correct.append(bool(truth[i, props[0].match]))
        props = oper.add(i, int(t_us[i]), code)
        hits = [bool(truth[i, p.match]) for p in props]
        n_prop += len(props)
        n_true_prop += sum(hits)
        n_hit += any(hits)
    n_pos = int(truth.any(axis=1).sum())
    precision, recall = vpr.pr_curve(np.array(scores), np.array(correct, dtype=bool), n_pos)
    curve = {r: vpr.precision_at_recall(precision, recall, r) for r in RECALL_LEVELS}
    out = {
        "auc": vpr.average_precision(precision, recall, n_pos),
        "p_at_r50": curve[0.5],
        "precision_at_recall": curve,
        "max_recall": float(recall[-1]) if recall.size else 0.0,
        "n_codes": int(n),
        "n_with_revisit": n_pos,
        "op_precision": n_true_prop / n_prop if n_prop else float("nan"),
        "op_recall": n_hit / max(n_pos, 1),
        "op_proposals": n_prop,
        "pr_precision": precision,
        "pr_recall": recall,
    }
    if poses is not None:
        xy = np.stack([poses["x_m"], poses["y_m"]], axis=1)
        m = vpr.place_recognition_metrics(
            t_us, xy, poses["yaw_rad"], ranked, ranked_scores, cfg.exclude_recent_s,
            max_yaw_deg=GT_YAW_DEG, curve_radius_m=GT_DISTANCE_M,
        )  # fmt: skip
        out.update({k: m[k] for k in VPR_KEYS})
        out["precision_at_recall_0_5"] = m["precision_at_recall_0_5"]
    return out


def plot_pr_curves(path: Path, sequence: str, curves: dict[str, tuple]) -> Path:
    """One PNG: the PR curve (precision against recall) of every row on ``sequence``."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colours = matplotlib.colormaps["tab20"]
    for i, (name, (precision, recall, auc)) in enumerate(curves.items()):
        if recall.size:
            colour = colours(i % 20)
            style = "-" if i % 2 == 0 else "--"
            ax.plot(recall, precision, style, color=colour, label=f"{name} (AUC {auc:.3f})", lw=1.2)
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02))
    ax.set_title(f"{sequence}: best match per code, GT < {GT_DISTANCE_M:g} m, < {GT_YAW_DEG:g} deg")
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON last")
    parser.add_argument(
        "--sequences",
        default="seq1,seq2,seq3,seq3_lit",
        help="warehouse presets and generalisation flights (office_loop_s0_140s, ...)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="simulator and network seed (default 0)"
    )
    parser.add_argument(
        "--out", type=Path, default=CACHE / "place_recognition", help="folder of the PR PNGs"
    )
    parser.add_argument(
        "--end-to-end",
        action="store_true",
        help="also run fusion/gtsam SLAM with each proposer.kind and tabulate MAE_L / recall",
    )
    parser.add_argument("--jobs", type=int, default=2, help="parallel runs for --end-to-end")
    parser.add_argument(
        "--no-vpr", action="store_true", help="with --end-to-end: only the SLAM runs"
    )
    args = parser.parse_args()
    if args.no_vpr:
        figures = {"end_to_end": end_to_end(args.sequences.split(","), args.seed, args.jobs)}
        if args.json:
            emit_json(figures)
        return
    cfg = FrontendConfig(seed=args.seed)
    pcfg = ProposerConfig()
    figures: dict = {}
    results: list[dict] = []
    rows, curve_rows, vpr_rows = [], [], []
    for seq in args.sequences.split(","):
        path = sequence_path(seq, args.seed)
        started = time.perf_counter()
        feats = sequence_features(path, cfg, pcfg)
        wall = time.perf_counter() - started
        codes, t_us, poses = feats["codes"], feats["t_us"], feats["poses"]
        truth = revisit_matrix(t_us, poses, cfg.exclude_recent_s)
        inputs = scaled_inputs(feats["inputs"], cfg)
        n_dvs = 2 * (cfg.dvs_rows // INPUT_POOL_PX) * (cfg.dvs_cols // INPUT_POOL_PX)
        input_slices = {
            "input-dvs": slice(0, n_dvs),
            "input-radar": slice(n_dvs, None),
            "input-fusion": slice(0, None),
        }
        runs = [(m, codes[:, cols], cfg.theta(m), 1, None) for m, cols in MODALITY_SLICES.items()]
        runs += [
            (f"{m}-seq{SEQUENCE_LENGTH}", codes[:, cols], cfg.theta(m), SEQUENCE_LENGTH, None)
            for m, cols in MODALITY_SLICES.items()
        ]
        runs += [(m, inputs[:, c], cfg.theta(m[6:]), 1, None) for m, c in input_slices.items()]
        runs += [
            ("scan_context", feats["scan_contexts"], pcfg.theta_scan_context, 1,
             _scan_context_factory(cfg, pcfg)),
            ("sad", feats["event_frames"], pcfg.theta_sad, SEQUENCE_LENGTH,
             _sad_factory(cfg, SEQUENCE_LENGTH)),
            ("sad-single", feats["event_frames"], pcfg.theta_sad, 1, _sad_factory(cfg, 1)),
        ]  # fmt: skip
        curves = {}
        for modality, features, theta, length, factory in runs:
            res = evaluate(features, t_us, truth, cfg, theta, length, poses, factory)
            key_name = modality.replace("-", "_")
            for key in ("auc", "p_at_r50", "op_precision", "op_recall", *VPR_KEYS):
                figures[f"{seq}_{key_name}_{key}"] = res[key]
            curve = res["precision_at_recall"]
            figures[f"{seq}_{key_name}_pr_curve"] = {f"{r:g}": p for r, p in curve.items()}
            curves[modality] = (res["pr_precision"], res["pr_recall"], res["auc"])
            results.append(
                {
                    "sequence": seq,
                    "proposer": modality,
                    "kind": KINDS.get(modality.removesuffix(f"-seq{SEQUENCE_LENGTH}"), "snn"),
                    "auc": res["auc"],
                    **{k: res[k] for k in VPR_KEYS},
                    "precision_at_recall_0_5": res["precision_at_recall_0_5"],
                    "op_precision": res["op_precision"],
                    "op_recall": res["op_recall"],
                }
            )
            curve_rows.append([seq, modality, *curve.values()])
            vpr_rows.append([seq, modality, *(res[k] for k in VPR_KEYS)])
            rows.append(
                [
                    seq,
                    modality,
                    res["auc"],
                    res["p_at_r50"],
                    res["max_recall"],
                    f"{res['n_with_revisit']}/{res['n_codes']}",
                    f"{theta:g}",
                    res["op_precision"],
                    res["op_recall"],
                    res["op_proposals"],
                ]
            )
        figures[f"{seq}_frontend_wall_s"] = wall
        figures[f"{seq}_pr_png"] = str(plot_pr_curves(args.out / f"pr_{seq}.png", seq, curves))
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
    print_table(
        "VPR-Bench recall@K (10 best retrievals per code; revisit within r and 30 deg)",
        ["seq", "proposer", "R@1 1m", "R@5 1m", "R@10 1m", "R@1 2m", "R@5 2m", "R@10 2m",
         "AUC 2m"],
        vpr_rows,
    )  # fmt: skip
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
    figures["results"] = results
    if args.end_to_end:
        figures["end_to_end"] = end_to_end(args.sequences.split(","), args.seed, args.jobs)
    if args.json:
        emit_json(figures)


def _scan_context_factory(cfg: FrontendConfig, pcfg: ProposerConfig):
    from fusion_slam.frontends.scan_context import ScanContextProposer

    def make(theta: float, top_k: int) -> ScanContextProposer:
        return ScanContextProposer(
            n_rings=pcfg.sc_rings,
            n_sectors=pcfg.sc_sectors,
            theta=theta,
            exclude_recent_s=cfg.exclude_recent_s,
            top_k=top_k,
            n_candidates=max(pcfg.sc_candidates, top_k),
            tree_rebuild=pcfg.sc_tree_rebuild,
        )

    return make


def _sad_factory(cfg: FrontendConfig, length: int):
    from fusion_slam.frontends.sad import SadProposer

    def make(theta: float, top_k: int) -> SadProposer:
        return SadProposer(
            theta=theta,
            exclude_recent_s=cfg.exclude_recent_s,
            top_k=top_k,
            sequence_length=length,
            sequence_slopes=cfg.sequence_slopes,
        )

    return make


def end_to_end(sequences: list[str], seed: int, jobs: int) -> list[dict]:
    """fusion / gtsam runs with each ``proposer.kind`` (a config override per proposer, through
    ``fusion_slam.experiments.run_matrix``); prints one table, returns its rows."""
    from fusion_slam.experiments import RunSpec, run_matrix

    out_root = CACHE / "place_recognition" / "end_to_end"
    specs = [
        RunSpec(seq, str(sequence_path(seq, seed)), "fusion", "gtsam", seed) for seq in sequences
    ]
    table, rows = [], []
    for kind in PROPOSER_KINDS:
        started = time.perf_counter()
        runs = run_matrix(specs, out_root / kind, {"proposer": {"kind": kind}}, jobs=jobs)
        wall = time.perf_counter() - started
        for r in runs:
            pr = r.get("place_recognition") or {}
            row = {
                "sequence": r["sequence"],
                "proposer": kind,
                "mae_l_m": r.get("mae_l_m"),
                "loop_closure_recall": r.get("loop_closure_recall"),
                "loop_closure_precision": r.get("loop_closure_precision"),
                "loop_closures_accepted": r.get("loop_closures_accepted"),
                "loop_closures_false": r.get("loop_closures_false"),
                "recall_at_5_2m": pr.get("recall_at_5_2m"),
                "realtime_factor": r.get("realtime_factor"),
            }
            rows.append(row)
            table.append([row["sequence"], kind, *(row[k] for k in list(row)[2:]), wall])
    print_table(
        f"end to end: fusion / gtsam with each proposer (seed {seed})",
        ["seq", "proposer", "MAE_L m", "LC recall", "LC precision", "accepted", "false",
         "run R@5 2m", "RTF", "wall s (all seqs)"],
        table,
    )  # fmt: skip
    return rows


if __name__ == "__main__":
    main()
