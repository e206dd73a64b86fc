"""Re-encoding stored places with the current dictionaries (frontend.reencode_drift, issue 19):
the batched kernel against its numpy twin and the ensemble's own run, the recorded input
windows, the proposer's stored codes before and after learning, and the memory per place."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fusion_slam.config import ConfigError, FrontendConfig
from fusion_slam.config.frontend import EnsembleConfig
from fusion_slam.frontends.errors import FrontendError
from fusion_slam.frontends.frontend import CodeWindow, PlaceCode, SnnFrontend
from fusion_slam.frontends.kernels import TRACE_FLOOR, _encode_windows
from fusion_slam.frontends.proposals import ReencodingProposer
from fusion_slam.frontends.snn import PatchEnsembles, SnnEnsemble
from fusion_slam.types import (
    EVENT_DTYPE,
    POSE2_DTYPE,
    RADAR_DETECTION_DTYPE,
    ImuSamples,
    RadarFrame,
    SensorChunk,
)

T0 = 1_000_000
W, H = 86, 65


def _period(seed: int = 0) -> tuple[np.ndarray, list[tuple[int, np.ndarray]]]:
    """One second of a bar sweeping across the sensor (events, times from 0) and 20 Hz radar
    detections of moving points."""
    rng = np.random.default_rng(seed)
    n = 30_000
    t = np.sort(rng.integers(0, 1_000_000, n))
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["t_us"] = t
    phase = (t * 1e-6) % 1.0
    ev["x"] = np.clip(phase * W + rng.normal(0, 2, n), 0, W - 1).astype(np.uint16)
    ev["y"] = rng.integers(0, H, n)
    ev["p"] = np.where(rng.random(n) < 0.5, 1, -1)
    frames = []
    for k in range(20):
        det = np.zeros(3, dtype=RADAR_DETECTION_DTYPE)
        det["x_m"] = [np.sin(k / 3.0) * 4.0, -2.0, 1.0]
        det["y_m"] = [5.0 + np.cos(k / 2.0) * 3.0, 8.0, 2.0 + (k % 5)]
        frames.append((k * 50_000 + 1234, det))
    return ev, frames


def _chunks(seconds: int, start_s: int = 0, period_seed: int | None = None):
    """1 s chunks; with ``period_seed`` every second repeats the same input (periodic)."""
    for s in range(start_s, start_s + seconds):
        ev, frames = _period(s if period_seed is None else period_seed)
        ev = ev.copy()
        a = T0 + s * 1_000_000
        ev["t_us"] += a
        yield SensorChunk(
            t_start_us=a,
            t_end_us=a + 1_000_000,
            events=ev,
            radar_frames=[RadarFrame(a + t, d) for t, d in frames],
            imu=ImuSamples(a + np.arange(0, 1_000_000, 5_000, dtype=np.int64), np.zeros((200, 3))),
            ground_truth=np.zeros(0, dtype=POSE2_DTYPE),
        )


def _config(**changes) -> FrontendConfig:
    # faster learning than the default, so that a few seconds move the dictionaries measurably
    fast = {"eta_d": 3e-3}
    cfg = FrontendConfig(reencode_drift=0.01, reencode_span_s=0.3)
    cfg = dataclasses.replace(
        cfg,
        dvs=dataclasses.replace(cfg.dvs, **fast),
        radar=dataclasses.replace(cfg.radar, **fast),
    )
    return dataclasses.replace(cfg, **changes)


def _proposer(fe: SnnFrontend, drift: float) -> ReencodingProposer:
    return ReencodingProposer(
        encoder=fe,
        reencode_drift=drift,
        theta=-1.0,
        exclude_recent_s=0.0,
        top_k=4,
        sequence_length=1,
        sequence_slopes=(1.0,),
    )


def _process(fe: SnnFrontend, chunks) -> list[PlaceCode]:
    out: list[PlaceCode] = []
    for chunk in chunks:
        out.extend(fe.process(chunk))
    return out


def _unit_rows(codes: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(codes, axis=1, keepdims=True)
    return np.where(norms > 0, codes / np.where(norms > 0, norms, 1.0), 0.0)


def _fresh_codes(fe: SnnFrontend, windows: list[CodeWindow]) -> np.ndarray:
    """Scaled codes of ``windows`` by each ensemble's own ``at_rest().run(learning=False)``."""
    cfg = fe.config
    rows = []
    for win in windows:
        parts = []
        for e, name in enumerate(fe.names):
            indptr = np.concatenate([[0], np.cumsum(win.bin_counts[e].astype(np.int64))])
            spikes = fe.ensembles[name].at_rest().run(indptr, win.indices[e], learning=False)
            parts.append(spikes[-cfg.window_bins :].sum(axis=0) / cfg.average_window_s)
        rows.append(np.concatenate(parts))
    return fe.window_scaler.transform(np.array(rows)) * fe._block_weights


# -- the kernel ------------------------------------------------------------------------------------
def _naive_encode(indptr, indices, k_bins, count_from, phi, w, decay_m, threshold, eta_c):
    """Numpy twin of ``kernels._encode_windows`` (true weights ``phi``, the rule of ``snn``)."""
    n_win = (indptr.shape[0] - 1) // k_bins
    n, m = phi.shape
    counts = np.zeros((n_win, m), dtype=np.int64)
    for p in range(n_win):
        v = np.zeros(m)
        c = np.zeros(m)
        for kk in range(k_bins):
            k = p * k_bins + kk
            s = np.zeros(n)
            s[indices[indptr[k] : indptr[k + 1]]] = 1.0
            v = decay_m * v + (1.0 - decay_m) * (eta_c * (phi.T @ s + w @ c))
            v[np.abs(v) < TRACE_FLOOR] = 0.0
            fired = v >= threshold
            v[fired] = 0.0
            c = fired.astype(np.float64)
            if kk >= count_from:
                counts[p] += fired
    return counts


def _random_windows(rng, n_inputs: int, n_win: int, k_bins: int, rate: float, hold: int = 1):
    """Random spike lists; with ``hold`` > 1 each bin's set repeats ``hold`` times (a held
    radar image)."""
    lists = [np.flatnonzero(rng.random(n_inputs) < rate) for _ in range(n_win * k_bins)]
    lists = [lists[k - k % hold] for k in range(len(lists))]
    indptr = np.concatenate([[0], np.cumsum([a.size for a in lists])]).astype(np.int64)
    return indptr, np.concatenate(lists).astype(np.int64)


@pytest.mark.parametrize("hold", [1, 7])
def test_kernel_matches_numpy_twin_and_the_ensemble_run(hold: int) -> None:
    rng = np.random.default_rng(3)
    cfg = EnsembleConfig(n_coding=24, threshold=0.05, tau_m_s=0.02)
    ens = SnnEnsemble(60, cfg, 0.005, seed=1)
    ens.run(*_random_windows(rng, 60, 1, 300, 0.1))  # learn: a dictionary that is not the initial
    n_win, k_bins, count_from = 12, 90, 70  # 1,080 steps
    indptr, indices = _random_windows(rng, 60, n_win, k_bins, 0.12, hold)
    got = np.zeros((n_win, 24), dtype=np.int64)
    _encode_windows(
        indptr,
        indices.astype(np.uint16),
        k_bins,
        count_from,
        ens._phi,
        ens._w,
        ens._scale,
        ens._decay_m,
        cfg.threshold,
        cfg.eta_c,
        got,
    )
    assert got.sum() > 100  # the windows do drive the coding neurons
    want = _naive_encode(
        indptr, indices, k_bins, count_from, ens.phi, ens.w, ens._decay_m, 0.05, 1.0
    )
    np.testing.assert_array_equal(got, want)
    # the same as the ensemble's own run from rest, window by window, and its state is untouched
    before = (ens.phi, ens.w, ens.v_c.copy(), ens.n_steps)
    for p in range(n_win):
        lo, hi = indptr[p * k_bins], indptr[(p + 1) * k_bins]
        ptr = indptr[p * k_bins : (p + 1) * k_bins + 1] - lo
        spikes = ens.at_rest().run(ptr, indices[lo:hi], learning=False)
        np.testing.assert_array_equal(got[p], spikes[count_from:].sum(axis=0))
    np.testing.assert_array_equal(ens.encode_windows(indptr, indices, k_bins, count_from), got)
    assert np.array_equal(before[0], ens.phi) and np.array_equal(before[2], ens.v_c)
    assert ens.n_steps == before[3]
    with pytest.raises(FrontendError, match="whole windows"):
        ens.encode_windows(indptr[:-1], indices[: indptr[-2]], k_bins, count_from)


def test_patch_ensembles_encode_like_their_run() -> None:
    rng = np.random.default_rng(5)
    cfg = EnsembleConfig(n_coding=8, threshold=0.05, tau_m_s=0.02, init="smooth")
    ens = PatchEnsembles(10, 12, (2, 3), cfg, 0.005, seed=2)
    indptr, indices = _random_windows(rng, 120, 4, 40, 0.1)
    got = ens.encode_windows(indptr, indices, 40, 20)
    assert got.shape == (4, 48) and got.sum() > 0
    for p in range(4):
        lo, hi = indptr[p * 40], indptr[(p + 1) * 40]
        spikes = ens.at_rest().run(indptr[p * 40 : (p + 1) * 40 + 1] - lo, indices[lo:hi], False)
        np.testing.assert_array_equal(got[p], spikes[20:].sum(axis=0))


# -- the front-end's windows -----------------------------------------------------------------------
def test_windows_hold_the_span_of_input_whatever_the_chunking() -> None:
    cfg = _config()
    fe = SnnFrontend(cfg, "fusion", W, H, 50_000)
    whole = _process(fe, _chunks(2))
    assert len(whole) == 20
    # every code's window updates the window codes' scaler (Welford: the mean of all of them,
    # each encoded by the dictionaries of its time: frozen here, so the last ones)
    assert fe.window_scaler.method == "welford" and fe.window_scaler.count == 20
    frozen = SnnFrontend(
        dataclasses.replace(
            cfg,
            dvs=dataclasses.replace(cfg.dvs, learning=False),
            radar=dataclasses.replace(cfg.radar, learning=False),
        ),
        "fusion",
        W,
        H,
        50_000,
    )
    codes = _process(frozen, _chunks(2))
    rates = frozen._window_rates([c.window for c in codes])
    assert rates.sum() > 0
    np.testing.assert_allclose(frozen.window_scaler.mean, rates.mean(axis=0), atol=1e-9)
    span = cfg.reencode_span_bins
    for code in whole:
        assert all(c.size == span and c.dtype == np.uint16 for c in code.window.bin_counts)
        assert all(
            int(c.sum()) == i.size for c, i in zip(code.window.bin_counts, code.window.indices)
        )
    # the first codes' spans start before the first chunk: empty bins
    assert whole[0].window.bin_counts[0][: span - cfg.window_bins].sum() == 0
    assert whole[0].window.bin_counts[0][-cfg.window_bins :].sum() > 0
    # 100 ms chunks give the same windows (the tail carries over between calls)
    fe = SnnFrontend(cfg, "fusion", W, H, 50_000)
    small = []
    for chunk in _chunks(2):
        for a in range(chunk.t_start_us, chunk.t_end_us, 100_000):
            sel = (chunk.events["t_us"] >= a) & (chunk.events["t_us"] < a + 100_000)
            small += fe.process(
                dataclasses.replace(
                    chunk,
                    t_start_us=a,
                    t_end_us=a + 100_000,
                    events=chunk.events[sel],
                    radar_frames=[f for f in chunk.radar_frames if a <= f.t_us < a + 100_000],
                )
            )
    for a, b in zip(whole, small, strict=True):
        for x, y in zip(
            (*a.window.bin_counts, *a.window.indices), (*b.window.bin_counts, *b.window.indices)
        ):
            np.testing.assert_array_equal(x, y)
    # off (the paper preset): no windows, and no cost
    off = _process(
        SnnFrontend(FrontendConfig(reencode_drift=0.0), "fusion", W, H, 50_000), _chunks(1)
    )
    assert all(c.window is None for c in off)


def test_memory_per_place_does_not_grow_with_the_flight() -> None:
    """With an input that repeats every second, a place stored after 1.5 s and one stored after
    5.5 s keep identical windows (no history), and the proposer's window memory is linear in
    the places."""
    cfg = _config()
    fe = SnnFrontend(cfg, "fusion", W, H, 50_000)
    codes = _process(fe, _chunks(6, period_seed=0))
    early, late = codes[14], codes[54]
    assert late.t_us - early.t_us == 4_000_000
    for x, y in zip(
        (*early.window.bin_counts, *early.window.indices),
        (*late.window.bin_counts, *late.window.indices),
    ):
        np.testing.assert_array_equal(x, y)
    assert early.window.nbytes == late.window.nbytes > 0
    proposer = _proposer(fe, 1e9)
    for j, code in enumerate(codes[10:]):
        proposer.add(j, code.t_us, code.code, window=code.window)
    per_place = proposer.window_bytes / len(proposer)
    assert per_place == pytest.approx(early.window.nbytes, rel=0.2)
    # bounded by the span: at most every input in every bin, uint16
    bound = 2 * sum(cfg.reencode_span_bins * (1 + e.n_inputs) for e in fe.ensembles.values())
    assert early.window.nbytes < bound


# -- the proposer --------------------------------------------------------------------------------
def test_unchanged_dictionary_reproduces_the_stored_codes_exactly() -> None:
    fe = SnnFrontend(_config(), "fusion", W, H, 50_000)
    codes = _process(fe, _chunks(3))
    proposer = _proposer(fe, 1e9)
    for j, code in enumerate(codes):
        proposer.add(j, code.t_us, code.code, window=code.window)
    stored = proposer._codes[: len(proposer)].copy()
    assert proposer.n_reencodes == 0  # the threshold is never reached
    np.testing.assert_allclose(
        stored, _unit_rows(_fresh_codes(fe, [c.window for c in codes])), atol=1e-12
    )
    proposer.reencode()
    assert proposer.n_reencodes == 1 and proposer.dictionary_drift() == 0.0
    np.testing.assert_array_equal(proposer._codes[: len(proposer)], stored)
    # the codes are the windows' own: close to, but not the live codes (warm-up from rest)
    live = _unit_rows(np.array([c.code for c in codes]))
    cos = np.sum(live[10:] * stored[10:], axis=1)
    assert np.median(cos) > 0.5


def test_after_learning_the_stored_codes_are_a_fresh_encode_of_their_input() -> None:
    fe = SnnFrontend(_config(), "fusion", W, H, 50_000)
    first = _process(fe, _chunks(2))
    proposer = _proposer(fe, 1e9)
    for j, code in enumerate(first):
        proposer.add(j, code.t_us, code.code, window=code.window)
    before = proposer._codes[: len(proposer)].copy()
    _process(fe, _chunks(4, start_s=2))  # learning moves the dictionaries
    drift = proposer.dictionary_drift()
    assert drift > 1e-3
    proposer.reencode()
    after = proposer._codes[: len(proposer)]
    fresh = _unit_rows(_fresh_codes(fe, [c.window for c in first]))
    np.testing.assert_allclose(after, fresh, atol=1e-12)
    assert np.abs(after - before).max() > 1e-3  # they did change
    # a threshold below the drift re-encodes on the next code by itself, one above does not
    nxt = _process(fe, _chunks(1, start_s=6))[0]
    lazy = _proposer(fe, 10 * drift)
    eager = _proposer(fe, 0.1 * drift)
    for p in (lazy, eager):
        for j, code in enumerate(first):
            p.add(j, code.t_us, code.code, window=code.window)
    _process(fe, _chunks(3, start_s=7))
    moved = eager.dictionary_drift()
    assert 0.1 * drift < moved < 10 * drift
    for p in (lazy, eager):
        p.add(99, nxt.t_us + 10_000_000, nxt.code, window=nxt.window)
    assert (lazy.n_reencodes, eager.n_reencodes) == (0, 1)
    assert eager.reencoded_codes == len(first) and eager.reencode_s > 0


def test_the_proposer_needs_windows_and_a_threshold() -> None:
    fe = SnnFrontend(_config(), "fusion", W, H, 50_000)
    with pytest.raises(FrontendError, match="reencode_drift"):
        _proposer(fe, 0.0)
    code = _process(fe, _chunks(1))[0]
    with pytest.raises(FrontendError, match="input window"):
        _proposer(fe, 0.1).add(0, code.t_us, code.code)


def test_config_reencoding_is_off_by_default_and_in_the_paper_preset() -> None:
    assert FrontendConfig().reencode_drift == 0.0
    assert FrontendConfig().reencode_scaling == "welford"
    assert FrontendConfig(preset="paper", reencode_drift=0.05).reencode_drift == 0.0
    # the span holds at least the code window
    assert FrontendConfig(reencode_span_s=0.05).reencode_span_bins == 20
    assert FrontendConfig(reencode_span_s=0.3).reencode_span_bins == 60
    with pytest.raises(ConfigError, match="reencode_drift"):
        FrontendConfig(reencode_drift=-1.0)


@pytest.mark.parametrize("backend", ["gtsam", "ratslam"])
def test_slam_hands_the_windows_to_the_reencoding_proposer(backend: str) -> None:
    from fusion_slam.config import SlamConfig
    from fusion_slam.frontends.proposals import LoopProposer
    from fusion_slam.slam import Slam
    from fusion_slam.types import SequenceMeta

    meta = SequenceMeta(sensor_width=W, sensor_height=H)
    off = FrontendConfig(reencode_drift=0.0)
    plain = Slam(SlamConfig(backend=backend, frontend=off), meta, 50_000)
    assert type(plain.proposer) is LoopProposer
    slam = Slam(SlamConfig(backend=backend, frontend=_config()), meta, 50_000)
    assert isinstance(slam.proposer, ReencodingProposer) and slam.proposer.encoder is slam.frontend
    for chunk in _chunks(2):
        slam.step(chunk)
    assert len(slam.proposer) >= 1
    assert slam.proposer.window_bytes > 0 and slam.proposer.last_code is not None
