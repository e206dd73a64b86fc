"""The SNN-STDP front-end (paper Fig. 2): sensor chunks in, scaled place codes at 10 Hz out.

Pipeline per 5 ms bin: DVS events -> ON / OFF spike vectors (65 x 86), radar frames -> held
15 x 30 spike images (:mod:`~fusion_slam.frontends.encoding`); each vector drives its SNN-STDP
ensemble (:mod:`~fusion_slam.frontends.snn`), which learns continually; the coding spikes are
concatenated in the order ``[dvs+, dvs-, radar]`` (the ensembles of the modality only), averaged
over ``average_window_s`` and sampled every ``1 / code_rate_hz`` (eq. (8) `averaged`), then
standard scaled on line (eq. (9) `stdscaling`; :mod:`~fusion_slam.frontends.codes`). In a fusion
code each DVS block is then multiplied by ``fusion_dvs_weight`` (default 1/sqrt(2)): every scaled
element has unit variance, so without it the camera's two blocks would weigh twice the radar's
one in the cosine similarity; with it both sensors weigh the same (1 is plain concatenation).
With other code sizes (``n_coding``, ``dvs_patches``: one ensemble per patch of the DVS grid, ours)
the factor is ``fusion_dvs_weight * sqrt(2 n_radar / n_dvs)`` (n_*: code elements per sensor), so
the two sensors keep the weights they have at the paper's sizes.

Bins are ``[t0 + k bin_us, t0 + (k + 1) bin_us)`` with ``t0`` the first chunk's ``t_start_us``. A
bin is processed once a chunk with ``t_end_us >= `` its end has arrived; data of incomplete bins
is buffered, so the codes do not depend on how the sequence is cut into chunks. A code's
``t_us`` is the end of the bin that completes its period (``t0 + j * 100 ms``, j >= 1). Data
older than the next unprocessed bin (out of order across chunks) is dropped with a warning.

Re-encodable codes (ours, ``frontend.reencode_drift > 0``). Each code then also carries its
:class:`CodeWindow`: every ensemble's input spikes of the last ``reencode_span_s`` (the
``average_window_s`` code window and the warm-up before it; empty bins before the first chunk),
as per-bin spike counts and active input indices (uint16 when the ensemble has at most 65,535
inputs). :meth:`SnnFrontend.encode_windows` turns windows into codes with the current
dictionaries: each ensemble is run over the whole span from rest with learning off (the
ensembles' own state is untouched), its coding spikes in the last ``average_window_s`` are the
rates. They are standard scaled by a second on-line scaler (``window_scaler``: method
``reencode_scaling``, Welford by default, the live scaler's alpha and eps) that every code's
window updates as it is produced, encoded by the dictionaries of that moment, so its statistics
are those of window codes (from rest, a warm-up short of the live network's whole history) and not
of the live codes; then weighted like the live codes. Measured (``benchmarks/code_drift.py``,
seq1, seed 0): with an exponential window for the window codes re-encoding lowers seq1's AUC
(0.625 -> 0.589: every old place re-scaled by the last seconds' statistics), with Welford it
does not (0.629). The
warm-up lets the slow radar neurons (tau 0.17 s) settle. The proposer
(``frontends.proposals.ReencodingProposer``) uses these codes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from fusion_slam.config.frontend import FrontendConfig
from fusion_slam.frontends.codes import CodeAverager, OnlineScaler
from fusion_slam.frontends.encoding import RadarEncoder, encode_dvs
from fusion_slam.frontends.errors import FrontendError
from fusion_slam.frontends.snn import PatchEnsembles, SnnEnsemble
from fusion_slam.types import RadarFrame, SensorChunk, empty_events

log = logging.getLogger(__name__)

MODALITY_ENSEMBLES = {
    "dvs": ("dvs+", "dvs-"),
    "radar": ("radar",),
    "fusion": ("dvs+", "dvs-", "radar"),
}
_BLOCK_BINS = 200  # bins simulated per kernel call (bounds the temporary spike lists)


@dataclass(frozen=True)
class CodeWindow:
    """The input spikes of one code's span (see the module docstring), per ensemble of the
    modality in code order: ``bin_counts[e]`` the active inputs per bin (span bins), and
    ``indices[e]`` the active input indices, bin after bin."""

    bin_counts: tuple[np.ndarray, ...]
    indices: tuple[np.ndarray, ...]

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays."""
        return sum(a.nbytes for a in (*self.bin_counts, *self.indices))


@dataclass(frozen=True)
class PlaceCode:
    """A scaled fused place code ``code`` (float64, ``code_size``) at time ``t_us`` (µs); with
    re-encoding on, ``window`` is the input it can be encoded again from."""

    t_us: int
    code: np.ndarray
    window: CodeWindow | None = None


class SnnFrontend:
    """DVS / radar / fusion SNN-STDP front-end; all state (weights, traces, potentials) inside.

    ``modality`` is ``"dvs"`` (DVS+ and DVS- ensembles), ``"radar"`` or ``"fusion"`` (all three).
    ``sensor_width`` x ``sensor_height`` is the event camera's size (pixels; 0 when absent),
    ``radar_frame_period_us`` the radar frame period (None: hold each image until the next).
    """

    def __init__(
        self,
        config: FrontendConfig,
        modality: str,
        sensor_width: int,
        sensor_height: int,
        radar_frame_period_us: int | None = None,
    ) -> None:
        if modality not in MODALITY_ENSEMBLES:
            raise FrontendError(
                f"modality must be one of {tuple(MODALITY_ENSEMBLES)}, got '{modality}'"
            )
        self.config = config
        self.modality = modality
        self.names = MODALITY_ENSEMBLES[modality]
        self.uses_dvs = "dvs+" in self.names
        self.uses_radar = "radar" in self.names
        self.sensor_width = int(sensor_width)
        self.sensor_height = int(sensor_height)
        if self.uses_dvs:
            if self.sensor_width <= 0 or self.sensor_height <= 0:
                raise FrontendError(
                    f"modality '{modality}' needs DVS events, but the sensor size is "
                    f"{sensor_width} x {sensor_height} (no event camera in this sequence)"
                )
            if config.dvs_cols > self.sensor_width or config.dvs_rows > self.sensor_height:
                raise FrontendError(
                    f"frontend.dvs_cols x dvs_rows = {config.dvs_cols} x {config.dvs_rows} is "
                    f"larger than the {sensor_width} x {sensor_height} sensor (pooling only reduces)"
                )
        self.radar_encoder = RadarEncoder.from_config(config, radar_frame_period_us)
        bin_s = config.bin_us * 1e-6
        n_dvs = config.dvs_rows * config.dvs_cols
        sizes = {"dvs+": n_dvs, "dvs-": n_dvs, "radar": self.radar_encoder.n_inputs}
        ens_cfg = {"dvs+": config.dvs, "dvs-": config.dvs, "radar": config.radar}
        seeds = {"dvs+": 0, "dvs-": 1, "radar": 2}
        grids = {
            "dvs+": (config.dvs_rows, config.dvs_cols),
            "dvs-": (config.dvs_rows, config.dvs_cols),
            "radar": (config.radar_height, config.radar_width),  # row = Q_y, col = Q_x
        }
        self.ensembles = {
            name: SnnEnsemble(
                sizes[name],
                ens_cfg[name],
                bin_s,
                seed=config.seed * 3 + seeds[name],
                name=name,
                grid_shape=grids[name],
            )
            if name == "radar" or tuple(config.dvs_patches) == (1, 1)
            else PatchEnsembles(
                config.dvs_rows,
                config.dvs_cols,
                tuple(config.dvs_patches),
                config.dvs,
                bin_s,
                seed=config.seed * 3 + seeds[name],
                name=name,
            )
            for name in self.names
        }
        self._code_size = sum(e.n_coding for e in self.ensembles.values())
        self.averager = CodeAverager(
            self._code_size, config.window_bins, config.code_period_bins, config.bin_us
        )
        self.scaler = OnlineScaler(
            self._code_size, config.scaling, config.scaling_ewma_alpha, config.scaling_eps
        )
        self._block_weights = np.ones(self._code_size)
        if modality == "fusion":  # the DVS blocks come first: [dvs+, dvs-, radar]
            n_dvs_codes = self.ensembles["dvs+"].n_coding + self.ensembles["dvs-"].n_coding
            n_radar_codes = self.ensembles["radar"].n_coding
            balance = (2.0 * n_radar_codes / n_dvs_codes) ** 0.5  # 1 at the paper's sizes
            self._block_weights[:n_dvs_codes] = config.fusion_dvs_weight * balance
        self._t0: int | None = None
        self._bins_done = 0
        self._events = empty_events()
        self._frames: list[RadarFrame] = []
        self._warned_outside = False
        # re-encodable codes: the last reencode_span_bins bins of input, per ensemble
        self.records_windows = config.reencode_drift > 0
        self.window_scaler = OnlineScaler(
            self._code_size, config.reencode_scaling, config.scaling_ewma_alpha, config.scaling_eps
        )
        self._tail = {name: (np.zeros(0, np.int64), np.zeros(0, np.int64)) for name in self.names}
        self._index_dtype = {
            name: np.uint16 if self.ensembles[name].n_inputs <= 65535 else np.uint32
            for name in self.names
        }

    @property
    def code_size(self) -> int:
        """Length of a place code: 64 per ensemble of the modality."""
        return self._code_size

    @property
    def t_next_bin_us(self) -> int | None:
        """Start of the next bin to process (None before the first chunk)."""
        return None if self._t0 is None else self._t0 + self._bins_done * self.config.bin_us

    def process(self, chunk: SensorChunk) -> list[PlaceCode]:
        """Consume ``chunk``; return the codes of every 100 ms period it completes (in order)."""
        bin_us = self.config.bin_us
        if self._t0 is None:
            self._t0 = int(chunk.t_start_us)
        t_next = self._t0 + self._bins_done * bin_us
        if self.uses_dvs and chunk.events.size:
            events = chunk.events
            late = events["t_us"] < t_next
            if late.any():
                log.warning("dropping %d events older than the next bin", int(late.sum()))
                events = events[~late]
            outside = (events["x"] >= self.sensor_width) | (events["y"] >= self.sensor_height)
            if outside.any() and not self._warned_outside:
                log.warning(
                    "events outside the %d x %d sensor are dropped",
                    self.sensor_width,
                    self.sensor_height,
                )
                self._warned_outside = True
            self._events = np.concatenate([self._events, events]) if self._events.size else events
        if self.uses_radar and chunk.radar_frames:
            for frame in chunk.radar_frames:
                if frame.t_us < t_next:
                    log.warning("dropping a radar frame older than the next bin")
                    continue
                self._frames.append(frame)
        n_new = max(0, (int(chunk.t_end_us) - t_next) // bin_us)
        codes: list[PlaceCode] = []
        while n_new > 0:
            n = min(n_new, _BLOCK_BINS)
            codes.extend(self._run_bins(n))
            n_new -= n
        return codes

    def _run_bins(self, n_bins: int) -> list[PlaceCode]:
        cfg = self.config
        t_start = self._t0 + self._bins_done * cfg.bin_us
        t_stop = t_start + n_bins * cfg.bin_us
        inputs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        if self.uses_dvs:
            cut = int(np.searchsorted(self._events["t_us"], t_stop, side="left"))
            if cut and not np.all(np.diff(self._events["t_us"][:cut]) >= 0):
                raise FrontendError("events are not in time order")
            now, self._events = self._events[:cut], self._events[cut:]
            inputs["dvs+"], inputs["dvs-"] = encode_dvs(
                now,
                t_start,
                n_bins,
                cfg.bin_us,
                self.sensor_width,
                self.sensor_height,
                cfg.dvs_rows,
                cfg.dvs_cols,
            )
        if self.uses_radar:
            j = 0
            while j < len(self._frames) and self._frames[j].t_us < t_stop:
                j += 1
            now_frames, self._frames = self._frames[:j], self._frames[j:]
            inputs["radar"] = self.radar_encoder.encode(now_frames, t_start, n_bins)
        counts = np.concatenate(
            [self.ensembles[name].run(*inputs[name]) for name in self.names], axis=1
        )
        bins_before = self._bins_done
        self._bins_done += n_bins
        samples = self.averager.push(counts)
        windows = self._windows(inputs, bins_before, [b for b, _ in samples])
        if self.records_windows and windows:
            for rates in self._window_rates(windows):
                self.window_scaler.update(rates)
        out = []
        for (bins_seen, rates), window in zip(samples, windows):
            t_us = self._t0 + bins_seen * cfg.bin_us
            code = self.scaler(rates) * self._block_weights
            out.append(PlaceCode(int(t_us), code, window))
        return out

    def _windows(self, inputs: dict, bins_before: int, ends: list[int]) -> list[CodeWindow | None]:
        """The :class:`CodeWindow` of each code ending after bin ``ends[j]`` (global bin
        counts) of the block that started at bin ``bins_before``; keeps the input tail."""
        if not self.records_windows:
            return [None] * len(ends)
        span = self.config.reencode_span_bins
        per_code: list[tuple[list, list]] = [([], []) for _ in ends]
        for name in self.names:
            indptr, indices = inputs[name]
            tail_counts, tail_idx = self._tail[name]
            bin_counts = np.concatenate([tail_counts, np.diff(indptr)])
            all_idx = np.concatenate([tail_idx, indices.astype(np.int64)])
            ptr = np.zeros(bin_counts.size + 1, dtype=np.int64)
            np.cumsum(bin_counts, out=ptr[1:])
            base = bins_before - tail_counts.size  # global bin of bin_counts[0]
            dtype = self._index_dtype[name]
            for j, end in enumerate(ends):
                e = end - base
                s = max(e - span, 0)
                pad = np.zeros(span - (e - s), dtype=dtype)
                per_code[j][0].append(np.concatenate([pad, bin_counts[s:e].astype(dtype)]))
                per_code[j][1].append(all_idx[ptr[s] : ptr[e]].astype(dtype))
            keep = max(bin_counts.size - span, 0)
            self._tail[name] = (bin_counts[keep:], all_idx[ptr[keep] :])
        return [CodeWindow(tuple(c), tuple(i)) for c, i in per_code]

    def encode_windows(self, windows: list[CodeWindow]) -> np.ndarray:
        """Scaled codes (P, code_size) of ``windows`` with the current dictionaries and window
        scaler (see the module docstring); nothing of the front-end's state changes."""
        rates = self._window_rates(windows)
        return self.window_scaler.transform(rates) * self._block_weights

    def _window_rates(self, windows: list[CodeWindow]) -> np.ndarray:
        """Coding rates (P, code_size), Hz, of ``windows`` encoded from rest, learning off."""
        span = self.config.reencode_span_bins
        count_from = span - self.config.window_bins
        if not windows:
            return np.zeros((0, self._code_size))
        blocks = []
        for e, name in enumerate(self.names):
            bin_counts = np.concatenate([w.bin_counts[e] for w in windows])
            if bin_counts.size != span * len(windows):
                raise FrontendError(f"a code window does not span {span} bins")
            indptr = np.zeros(bin_counts.size + 1, dtype=np.int64)
            np.cumsum(bin_counts, out=indptr[1:])
            indices = np.concatenate([w.indices[e] for w in windows])
            blocks.append(self.ensembles[name].encode_windows(indptr, indices, span, count_from))
        return np.concatenate(blocks, axis=1) / self.config.average_window_s

    def dictionary_state(self) -> list[np.ndarray]:
        """Copies of every ensemble's ``[Phi, W]`` (what :meth:`encode_windows` depends on)."""
        return [a for name in self.names for a in self.ensembles[name].dictionary_state()]


def make_frontend(
    config: FrontendConfig,
    modality: str,
    sensor_width: int,
    sensor_height: int,
    radar_frame_period_us: int | None = None,
) -> SnnFrontend:
    """Factory used by the pipeline: the SNN-STDP front-end of ``modality``."""
    return SnnFrontend(config, modality, sensor_width, sensor_height, radar_frame_period_us)
