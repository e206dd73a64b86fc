"""The front-end API the pipeline uses: SnnFrontend / make_frontend, chunking, errors, config."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_slam.config import ConfigError, FrontendConfig, SlamConfig, from_dict
from fusion_slam.config.frontend import EnsembleConfig
from fusion_slam.frontends.errors import FrontendError
from fusion_slam.frontends.frontend import PlaceCode, SnnFrontend, make_frontend
from fusion_slam.types import (
    EVENT_DTYPE,
    POSE2_DTYPE,
    RADAR_DETECTION_DTYPE,
    ImuSamples,
    RadarFrame,
    SensorChunk,
)

T0 = 1_000_000  # the sequence clock does not start at 0


def _sequence(duration_s: float, width: int = 86, height: int = 65, seed: int = 0):
    """Events of a bar sweeping across the sensor and 20 Hz radar frames of two moving points."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * 40_000)
    t = np.sort(rng.integers(T0, T0 + int(duration_s * 1e6), n))
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["t_us"] = t
    phase = ((t - T0) * 1e-6 * 0.7) % 1.0
    ev["x"] = np.clip(phase * width + rng.normal(0, 2, n), 0, width - 1).astype(np.uint16)
    ev["y"] = rng.integers(0, height, n)
    ev["p"] = np.where(rng.random(n) < 0.5, 1, -1)
    frames = []
    for k in range(int(duration_s * 20)):
        det = np.zeros(3, dtype=RADAR_DETECTION_DTYPE)
        det["x_m"] = [np.sin(k / 10.0) * 4.0, -2.0, 1.0]
        det["y_m"] = [5.0 + np.cos(k / 7.0) * 3.0, 8.0, 2.0 + (k % 5)]
        frames.append(RadarFrame(T0 + k * 50_000 + 1234, det))
    return ev, frames


def _chunks(events, frames, t_end: int, cuts: list[int]):
    edges = [T0, *cuts, t_end]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (events["t_us"] >= a) & (events["t_us"] < b)
        yield SensorChunk(
            t_start_us=a,
            t_end_us=b,
            events=events[sel],
            radar_frames=[f for f in frames if a <= f.t_us < b],
            imu=ImuSamples(np.zeros(0, dtype=np.int64), np.zeros((0, 3))),
            ground_truth=np.zeros(0, dtype=POSE2_DTYPE),
        )


def _run(frontend: SnnFrontend, events, frames, t_end: int, cuts: list[int]) -> list[PlaceCode]:
    out: list[PlaceCode] = []
    for chunk in _chunks(events, frames, t_end, cuts):
        out.extend(frontend.process(chunk))
    return out


@pytest.mark.parametrize(("modality", "size"), [("fusion", 192), ("dvs", 128), ("radar", 64)])
def test_codes_at_10_hz_independent_of_chunking(modality: str, size: int) -> None:
    events, frames = _sequence(2.0)
    t_end = T0 + 2_000_000
    cfg = FrontendConfig()
    runs = []
    for cuts in (
        list(range(T0 + 100_000, t_end, 100_000)),  # 100 ms chunks
        [T0 + 1_000_000],  # 1 s chunks
        list(range(T0 + 37_000, t_end, 37_000)),  # odd chunks cutting bins
    ):
        fe = make_frontend(cfg, modality, 86, 65, 50_000)
        assert fe.code_size == size
        runs.append(_run(fe, events, frames, t_end, cuts))
    ref = runs[0]
    assert [c.t_us for c in ref] == [T0 + 100_000 * j for j in range(1, 21)]
    assert all(c.code.dtype == np.float64 and c.code.shape == (size,) for c in ref)
    assert np.abs(np.array([c.code for c in ref])).sum() > 0
    for other in runs[1:]:
        assert [c.t_us for c in other] == [c.t_us for c in ref]
        for a, b in zip(ref, other, strict=True):
            np.testing.assert_array_equal(a.code, b.code)


def test_dvs_sensor_sizes_pool_to_the_same_grid() -> None:
    events, frames = _sequence(0.5, 240, 180)
    fe = SnnFrontend(FrontendConfig(), "dvs", 240, 180)
    codes = _run(fe, events, frames, T0 + 500_000, [T0 + 250_000])
    assert len(codes) == 5 and fe.ensembles["dvs+"].n_inputs == 65 * 86


def test_modality_needing_events_without_a_sensor() -> None:
    with pytest.raises(FrontendError, match="needs DVS events"):
        SnnFrontend(FrontendConfig(), "dvs", 0, 0)
    with pytest.raises(FrontendError, match="needs DVS events"):
        make_frontend(FrontendConfig(), "fusion", 0, 0, 50_000)
    SnnFrontend(FrontendConfig(), "radar", 0, 0, 50_000)  # radar alone needs no camera


def test_bad_modality_and_sizes() -> None:
    with pytest.raises(FrontendError, match="modality"):
        SnnFrontend(FrontendConfig(), "rgb", 86, 65)
    with pytest.raises(FrontendError, match="dvs_cols x dvs_rows"):
        SnnFrontend(FrontendConfig(), "dvs", 40, 30)
    with pytest.raises(FrontendError, match="radar_frame_period_us"):
        SnnFrontend(FrontendConfig(), "radar", 0, 0, -5)


@pytest.mark.parametrize(
    ("section", "key", "value", "message"),
    [
        ("dvs", "tau_m_s", 0.0, "tau_m_s must be > 0"),
        ("radar", "tau_p_s", -0.01, "tau_p_s must be > 0"),
        ("dvs", "tau_n_s", 0.0, "tau_n_s must be > 0"),
        ("dvs", "error_tau_m_s", 0.0, "error_tau_m_s must be > 0"),
        ("dvs", "threshold", -0.3, "threshold must be > 0"),
        ("dvs", "n_coding", 0, "n_coding must be > 0"),
        ("dvs", "eta_d", -1e-3, "eta_d must be >= 0"),
        (None, "bin_us", 0, "bin_us must be > 0"),
        (None, "dvs_rows", -1, "dvs_rows must be > 0"),
        (None, "radar_width", 0, "radar_width must be > 0"),
        (None, "average_window_s", 0.0123, "average_window_s must span a whole number"),
        (None, "scaling", "minmax", "scaling must be one of"),
        (None, "theta_fusion", 1.5, "theta_fusion must be in"),
        (None, "fusion_dvs_weight", 0.0, "fusion_dvs_weight must be > 0"),
        (None, "sequence_length", 0, "sequence_length must be > 0"),
        (None, "sequence_slopes", [1.0, -0.5], "sequence_slopes must be positive"),
        (None, "sequence_slopes", [], "sequence_slopes must be positive"),
    ],
)
def test_bad_configuration_names_the_parameter(section, key, value, message) -> None:
    data = {"frontend": {section: {key: value}} if section else {key: value}}
    with pytest.raises(ConfigError, match=message):
        from_dict(SlamConfig, data)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"frontend": {"sequence_slopes": 1.0}}, "sequence_slopes' must be a list, got 1.0"),
        ({"frontend": {"sequence_slopes": "abc"}}, "sequence_slopes' must be a list"),
        ({"frontend": {"sequence_slopes": [1, "x"]}}, "sequence_slopes' must be a number, got 'x'"),
        ({"frontend": {"sequence_length": 2.5}}, "sequence_length' must be an integer, got 2.5"),
        ({"frontend": {"top_k": True}}, "top_k' must be a number, got True"),
        ({"frontend": {"theta_fusion": "high"}}, "theta_fusion' must be a number"),
    ],
)
def test_mistyped_configuration_names_the_parameter(data, message) -> None:
    with pytest.raises(ConfigError, match=message):
        from_dict(SlamConfig, data)


def test_configuration_numbers_are_converted() -> None:
    config = from_dict(
        SlamConfig,
        {"frontend": {"sequence_length": 3.0, "sequence_slopes": [1, 2], "bin_us": 5000}},
    )
    assert config.frontend.sequence_length == 3 and isinstance(config.frontend.sequence_length, int)
    assert config.frontend.sequence_slopes == (1.0, 2.0)
    assert all(isinstance(v, float) for v in config.frontend.sequence_slopes)


def test_learning_off_in_the_frontend_keeps_weights() -> None:
    events, frames = _sequence(0.5)
    cfg = FrontendConfig(
        dvs=EnsembleConfig(learning=False), radar=EnsembleConfig(learning=False, threshold=0.03)
    )
    fe = SnnFrontend(cfg, "fusion", 86, 65, 50_000)
    before = {k: e.phi for k, e in fe.ensembles.items()}
    _run(fe, events, frames, T0 + 500_000, [])
    for k, e in fe.ensembles.items():
        np.testing.assert_array_equal(e.phi, before[k])


@pytest.mark.parametrize("dvs_weight", [FrontendConfig().fusion_dvs_weight, 1.0, 0.25])
def test_single_modality_codes_are_slices_of_the_fusion_code(dvs_weight: float) -> None:
    # each ensemble has its own seed and the scaling is per element (benchmarks rely on this);
    # in the fusion code the DVS blocks are scaled by fusion_dvs_weight, the radar block is not
    events, frames = _sequence(1.0)
    t_end = T0 + 1_000_000
    cuts = [T0 + 500_000]
    cfg = FrontendConfig(fusion_dvs_weight=dvs_weight)
    fusion = _run(SnnFrontend(cfg, "fusion", 86, 65, 50_000), events, frames, t_end, cuts)
    dvs = _run(SnnFrontend(cfg, "dvs", 86, 65, 50_000), events, frames, t_end, cuts)
    radar = _run(SnnFrontend(cfg, "radar", 86, 65, 50_000), events, frames, t_end, cuts)
    assert len(fusion) == 10
    for f, d, r in zip(fusion, dvs, radar, strict=True):
        np.testing.assert_array_equal(f.code[:128], d.code * dvs_weight)
        np.testing.assert_array_equal(f.code[128:], r.code)
