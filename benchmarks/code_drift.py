"""Representational drift of the SNN-STDP codes, and what each remedy does to place recognition.

**Drift** (``--sequence``, seq2 by default, seed 0 or ``--seed``): the fusion front-end learns over
the whole flight (1 s chunks, learning on); the input spikes of every ensemble in one fixed 1 s
window (``--window-s``, default [5 s, 6 s): a place first seen while the dictionaries are still
young) are kept, and the ensembles are copied at 10 s, 60 s and 280 s of learning (``--at-s``;
seq2 lasts 290 s).
Each copy re-encodes the window from rest (potentials and traces zero, learning off): the code
is its coding rates (Hz). The table gives, per ensemble and for the fusion code, the cosine of
the codes of every pair of snapshots, and of each snapshot with the code the window got when it
was first seen (``first``: the copy taken right after the window). 1 = the code did not move.
Rates are non-negative, so unrelated codes still have a cosine above 0: the ``scaled`` columns
repeat the first / last snapshot pair after each snapshot's own on-line scaler (the codes the proposer
compares).

**Place recognition** (``--auc-sequences``; presets or generalisation flights, named as in
``benchmarks/place_recognition.py``): for each option the fusion codes of every sequence
are scored as in ``benchmarks/place_recognition.py`` (its ground truth and AUC, imported), next
to the raw-input AUC of the same script (``input``).

Options (``--options``, comma-separated; each is modifiers joined by ``+``): ``default`` (the
config as shipped), ``paper`` (``frontend.preset: paper``), ``frozen`` (learning off after the
first 10 s: what a remedy that keeps learning competes with), ``consolN`` (per-atom consolidation
``consolidation_spikes = N`` in every ensemble; ``consol0`` switches it off), ``welford`` (the
scaler weighs all codes equally instead of the exponential window), ``nM`` (M coding neurons per
ensemble; ``dvsnM`` / ``radarnM`` in the DVS or the radar ensembles only), ``patchesRxC``
(``dvs_patches = (R, C)``), ``dvswX`` (``fusion_dvs_weight = X``), ``dvsetaX`` / ``radaretaX``
(the ensemble's coding rate ``eta_c = X``), ``epsX`` (the scaler's std floor ``scaling_eps = X``
Hz), ``reencodeX`` (re-encoding
of stored places, ``reencode_drift = X``; ``reencode`` alone is X = 0.01, ``reencode0`` switches
it off: ``default`` re-encodes at the config's 0.05) and ``spanS`` (its stored input span
``reencode_span_s = S`` s), ``rewma`` (the window codes scaled with an exponential window,
``reencode_scaling: ewma``, instead of Welford).

With re-encoding every 10 Hz code is a stored place of a ``ReencodingProposer`` run during the
flight, and each code's similarities are those the proposer computed when the code arrived (the
stored codes as last re-encoded, the query encoded by the same dictionaries); the AUC is then
scored on these similarities. The figures add per sequence the number of re-encodings, their mean
wall time (ms, all stored places at once) and the stored input per place (bytes).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit_json, print_table  # noqa: E402
from place_recognition import (  # noqa: E402
    INPUT_POOL_PX,
    evaluate,
    revisit_matrix,
    scaled_inputs,
    sequence_path,
)
from snn_speed import radar_period_us  # noqa: E402

from fusion_slam.config.frontend import FrontendConfig  # noqa: E402
from fusion_slam.frontends.proposals import LoopProposer  # noqa: E402

FROZEN_AFTER_S = 10.0


def _both(cfg: FrontendConfig, **changes) -> FrontendConfig:
    """``cfg`` with ``changes`` applied to the DVS and the radar ensembles."""
    return dataclasses.replace(
        cfg,
        dvs=dataclasses.replace(cfg.dvs, **changes),
        radar=dataclasses.replace(cfg.radar, **changes),
    )


def option_config(name: str, seed: int) -> FrontendConfig:
    """The front-end config of option ``name``: modifiers joined by ``+`` (module docstring)."""
    cfg = FrontendConfig(seed=seed)
    for part in name.split("+"):
        if part in ("default", "frozen"):
            continue
        if part == "paper":
            cfg = dataclasses.replace(cfg, preset="paper")
        elif part == "welford":
            cfg = dataclasses.replace(cfg, scaling="welford")
        elif part.startswith("consol"):
            cfg = _both(cfg, consolidation_spikes=float(part[6:]))
        elif part.startswith("reencode"):
            cfg = dataclasses.replace(cfg, reencode_drift=float(part[8:] or 0.01))
        elif part == "rewma":
            cfg = dataclasses.replace(cfg, reencode_scaling="ewma")
        elif part.startswith("span"):
            cfg = dataclasses.replace(cfg, reencode_span_s=float(part[4:]))
        elif part.startswith("dvsw"):
            cfg = dataclasses.replace(cfg, fusion_dvs_weight=float(part[4:]))
        elif part.startswith(("dvseta", "radareta")):
            name, value = part.split("eta", 1)
            changed = dataclasses.replace(getattr(cfg, name), eta_c=float(value))
            cfg = dataclasses.replace(cfg, **{name: changed})
        elif part.startswith("eps"):
            cfg = dataclasses.replace(cfg, scaling_eps=float(part[3:]))
        elif part.startswith("patches") and "x" in part:
            rows, cols = (int(v) for v in part[7:].split("x"))
            cfg = dataclasses.replace(cfg, dvs_patches=(rows, cols))
        elif part.startswith("n") and part[1:].isdigit():
            cfg = _both(cfg, n_coding=int(part[1:]))
        elif part.startswith(("dvsn", "radarn")) and part.split("n", 1)[1].isdigit():
            name, n = part.split("n", 1)
            changed = dataclasses.replace(getattr(cfg, name), n_coding=int(n))
            cfg = dataclasses.replace(cfg, **{name: changed})
        else:
            raise SystemExit(f"unknown option '{part}' in '{name}'")
    return cfg


class WindowTap:
    """Keeps the spike lists an ensemble receives during chunk ``chunk_index`` (1 s chunks)."""

    def __init__(self, ensemble) -> None:
        self.run_ensemble = ensemble.run
        self.record = False
        self.window: tuple[np.ndarray, np.ndarray] | None = None
        self.learning_override: bool | None = None
        ensemble.run = self.run

    def run(self, indptr: np.ndarray, indices: np.ndarray, learning: bool | None = None):
        if self.record:
            self.window = (indptr.copy(), indices.copy())
        if self.learning_override is not None:
            learning = self.learning_override
        return self.run_ensemble(indptr, indices, learning)


class SimilarityRecorder:
    """A :class:`ReencodingProposer` fed every code of the flight as it arrives (every code a
    stored place); keeps each code's similarities with the codes stored before it, as the
    proposer computed them then."""

    def __init__(self, fe, cfg: FrontendConfig) -> None:
        from fusion_slam.frontends.proposals import ReencodingProposer

        self.proposer = ReencodingProposer(
            encoder=fe,
            reencode_drift=cfg.reencode_drift,
            theta=cfg.theta_fusion,
            exclude_recent_s=cfg.exclude_recent_s,
            top_k=cfg.top_k,
            sequence_length=1,
            sequence_slopes=cfg.sequence_slopes,
        )
        self.rows: list[np.ndarray] = []

    def add(self, code) -> None:
        """Store ``code`` (a ``PlaceCode`` with its window) and keep its similarity row."""
        i = len(self.rows)
        self.proposer.add(i, code.t_us, code.code, propose=False, window=code.window)
        row = self.proposer.similarities(self.proposer.last_code)[:i]
        self.rows.append(row.astype(np.float32))

    def matrix(self) -> np.ndarray:
        """(n, n) float32: row i holds code i's similarities with codes 0 .. i-1."""
        n = len(self.rows)
        sims = np.zeros((n, n), dtype=np.float32)
        for i, row in enumerate(self.rows):
            sims[i, :i] = row
        return sims


class ReplayProposer(LoopProposer):
    """A :class:`LoopProposer` whose 'codes' are indices into a recorded similarity matrix."""

    def __init__(self, sims: np.ndarray, **settings) -> None:
        super().__init__(**settings)
        self.sims = sims

    def _prepare(self, code: np.ndarray, dim: int) -> np.ndarray:
        return code

    def _scores(self, rows: np.ndarray, prepared: np.ndarray) -> np.ndarray:
        return self.sims[int(prepared[0]), rows[:, 0].astype(np.int64)].astype(np.float64)


def reencode(ensemble, window: tuple[np.ndarray, np.ndarray], bin_s: float) -> np.ndarray:
    """Coding rates (Hz) of ``window`` through a copy of ``ensemble`` started from rest."""
    spikes = ensemble.at_rest().run(window[0], window[1], learning=False)
    return spikes.sum(axis=0) / (spikes.shape[0] * bin_s)


def run_flight(path: Path, cfg: FrontendConfig, option: str, drift: dict | None = None) -> dict:
    """Codes (and optionally drift snapshots and the input reference) of one flight."""
    from fusion_slam.frontends.frontend import SnnFrontend
    from fusion_slam.frontends.windows import InputWindows, raw_input_vector
    from fusion_slam.io.sequence import SequenceReader

    with SequenceReader(path) as reader:
        meta = reader.meta
        fe = SnnFrontend(
            cfg, "fusion", meta.sensor_width, meta.sensor_height, radar_period_us(reader)
        )
        windows = InputWindows(
            cfg,
            sensor_width=meta.sensor_width,
            sensor_height=meta.sensor_height,
            radar_frame_period_us=radar_period_us(reader),
            radar_to_body=np.asarray(meta.radar_to_body, dtype=np.float64),
            points_window_s=0.5,
            uses_dvs=True,
        )
        wins = []
        taps = {n: WindowTap(e) for n, e in fe.ensembles.items()}
        snaps: dict[str, tuple] = {}
        codes = []
        recorder = SimilarityRecorder(fe, cfg) if cfg.reencode_drift > 0 else None
        started = time.perf_counter()
        for k, chunk in enumerate(reader.iter_chunks(1_000_000)):
            t_s = k + 1.0  # learning time after this chunk
            rec = drift is not None and k == int(drift["window_s"])
            for tap in taps.values():
                tap.record = rec
                if "frozen" in option.split("+") and t_s > FROZEN_AFTER_S:
                    tap.learning_override = False
            wins.extend(windows.process(chunk))
            new = fe.process(chunk)
            codes.extend(new)
            if recorder is not None:
                for code in new:
                    recorder.add(code)
            if drift is not None:
                wanted = [("first", rec)] + [(f"{a:g}s", t_s == a) for a in drift["at_s"]]
                for label, now in wanted:
                    if now:
                        snaps[label] = (
                            {n: _snapshot(e) for n, e in fe.ensembles.items()},
                            copy.deepcopy(fe.scaler),
                        )
        wall = time.perf_counter() - started
        gt = reader.read_ground_truth()
    t_us = np.array([c.t_us for c in codes], dtype=np.int64)
    idx = np.clip(np.searchsorted(gt["t_us"], t_us, side="right") - 1, 0, gt.size - 1)
    if [w.t_us for w in wins[: len(codes)]] != [int(t) for t in t_us]:
        raise SystemExit("internal: code and input windows are not aligned")
    out = {
        "codes": np.array([c.code for c in codes]),
        "t_us": t_us,
        "poses": gt[idx],
        "inputs": np.array(
            [raw_input_vector(w, "fusion", INPUT_POOL_PX) for w in wins[: len(codes)]]
        ),
        "wall_s": wall,
    }
    if recorder is not None:
        p = recorder.proposer
        out["sims"] = recorder.matrix()
        out["reencodes"] = p.n_reencodes
        out["reencode_ms"] = 1e3 * p.reencode_s / max(p.n_reencodes, 1)
        out["bytes_per_place"] = p.window_bytes / max(len(p), 1)
    if drift is not None:
        out["drift"] = drift_figures(fe, taps, snaps, cfg)
    return out


def _snapshot(ensemble):
    """A deep copy of an ensemble (without a tap's ``run`` wrapper)."""
    run = ensemble.__dict__.pop("run", None)
    try:
        return copy.deepcopy(ensemble)
    finally:
        if run is not None:
            ensemble.run = run


def drift_figures(fe, taps: dict, snaps: dict, cfg: FrontendConfig) -> dict:
    """Cosines of the window's codes between snapshots, per ensemble and fused."""
    bin_s = cfg.bin_us * 1e-6
    rates: dict[str, dict[str, np.ndarray]] = {}
    for label, (states, _) in snaps.items():
        rates[label] = {}
        for name in fe.ensembles:
            rates[label][name] = reencode(states[name], taps[name].window, bin_s)
        rates[label]["fusion"] = np.concatenate([rates[label][n] for n in fe.names])
    labels = [lab for lab in snaps if lab != "first"]
    pairs = [("first", lab) for lab in labels]
    pairs += [(a, b) for i, a in enumerate(labels) for b in labels[i + 1 :]]
    out: dict = {}
    for name in [*fe.names, "fusion"]:
        row = {}
        for a, b in pairs:
            if a in rates and b in rates:
                row[f"{a}-{b}"] = _cos(rates[a][name], rates[b][name])
        out[name] = row
    if len(labels) >= 2:  # scaled: each snapshot's code through its own scaler
        a, b = labels[0], labels[-1]
        sa = snaps[a][1].transform(rates[a]["fusion"]) * fe._block_weights
        sb = snaps[b][1].transform(rates[b]["fusion"]) * fe._block_weights
        out["fusion"][f"scaled {a}-{b}"] = _cos(sa, sb)
    return out


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(a @ b / (na * nb)) if na > 0 and nb > 0 else 0.0


def auc_of(flight: dict, cfg: FrontendConfig) -> tuple[float, float]:
    """(fusion-code AUC, raw-input AUC) with place_recognition's ground truth."""
    truth = revisit_matrix(flight["t_us"], flight["poses"], cfg.exclude_recent_s)
    if "sims" in flight:  # re-encoding: the similarities the proposer computed on line

        def replay(theta: float, top_k: int) -> ReplayProposer:
            return ReplayProposer(
                flight["sims"], theta=theta, top_k=top_k, exclude_recent_s=cfg.exclude_recent_s
            )

        index = np.arange(flight["sims"].shape[0], dtype=np.float64)[:, None]
        code_auc = evaluate(index, flight["t_us"], truth, cfg, cfg.theta_fusion, 1, None, replay)
        code_auc = code_auc["auc"]
    else:
        code_auc = evaluate(flight["codes"], flight["t_us"], truth, cfg, cfg.theta_fusion)["auc"]
    raw = scaled_inputs(flight["inputs"], cfg)
    input_auc = evaluate(raw, flight["t_us"], truth, cfg, cfg.theta_fusion)["auc"]
    return code_auc, input_auc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON last")
    parser.add_argument("--seed", type=int, default=0, help="simulator and network seed")
    parser.add_argument("--sequence", default="seq2", help="the drift sequence")
    parser.add_argument("--window-s", type=float, default=5.0, help="start of the fixed window")
    parser.add_argument("--at-s", default="10,60,280", help="snapshot times (s of learning)")
    parser.add_argument("--auc-sequences", default="seq1,seq2,seq3,seq3_lit")
    parser.add_argument("--options", default="default,paper,frozen,consol50")
    args = parser.parse_args()
    drift_cfg = {"window_s": args.window_s, "at_s": [float(v) for v in args.at_s.split(",")]}
    options = args.options.split(",")
    sequences = [s for s in args.auc_sequences.split(",") if s]
    figures: dict = {"seed": args.seed, "drift_sequence": args.sequence}
    drift_rows = []
    auc: dict[str, dict[str, float]] = {o: {} for o in options}
    input_auc: dict[str, float] = {}
    for seq in dict.fromkeys([args.sequence, *sequences]):
        path = sequence_path(seq, args.seed)
        for option in options:
            cfg = option_config(option, args.seed)
            drift = drift_cfg if seq == args.sequence else None
            flight = run_flight(path, cfg, option, drift)
            if "drift" in flight:
                for name, row in flight["drift"].items():
                    drift_rows.append([option, name, *(row.get(k, "") for k in _keys(drift_cfg))])
                    for pair, value in row.items():
                        figures[f"{option}_{name}_cos_{pair.replace(' ', '_')}"] = value
            if seq in sequences:
                auc[option][seq], input_auc[seq] = auc_of(flight, cfg)
                figures[f"{option}_{seq}_fusion_auc"] = auc[option][seq]
                figures[f"{seq}_input_fusion_auc"] = input_auc[seq]
                figures[f"{option}_{seq}_frontend_wall_s"] = flight["wall_s"]
                for key in ("reencodes", "reencode_ms", "bytes_per_place"):
                    if key in flight:
                        figures[f"{option}_{seq}_{key}"] = flight[key]
            done = {k: v for k, v in figures.items() if k.startswith(f"{option}_")}
            print(f"# {seq} {option}: {json.dumps(done)}", file=sys.stderr, flush=True)
    auc_rows = []
    for option in options:
        a = auc[option]
        if "seq3" in a and "seq3_lit" in a:
            drop = 1.0 - a["seq3"] / max(a["seq3_lit"], 1e-12)
            figures[f"{option}_light_auc_drop"] = drop
        auc_rows.append([option, *(a.get(s, "") for s in sequences)])
    auc_rows.append(["input", *(input_auc.get(s, "") for s in sequences)])
    print_table(
        f"code drift: window [{args.window_s:g} s, {args.window_s + 1:g} s) of {args.sequence} "
        f"(seed {args.seed}) re-encoded by the ensembles at each time; cosine",
        ["option", "ensemble", *_keys(drift_cfg)],
        drift_rows,
    )
    print_table(
        f"fusion-code AUC (benchmarks/place_recognition.py ground truth, seed {args.seed})",
        ["option", *sequences],
        auc_rows,
    )
    if args.json:
        emit_json(figures)


def _keys(drift_cfg: dict) -> list[str]:
    labels = [f"{a:g}s" for a in drift_cfg["at_s"]]
    keys = [f"first-{lab}" for lab in labels]
    keys += [f"{a}-{b}" for i, a in enumerate(labels) for b in labels[i + 1 :]]
    return keys + [f"scaled {labels[0]}-{labels[-1]}"]


if __name__ == "__main__":
    main()
