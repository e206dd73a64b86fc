"""DVS pooling / polarity split and radar quantisation / holding."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_slam.frontends.encoding import (
    RadarEncoder,
    _sorted_unique,
    encode_dvs,
    pool_index,
    radar_image_indices,
)
from fusion_slam.frontends.errors import FrontendError
from fusion_slam.types import EVENT_DTYPE, RADAR_DETECTION_DTYPE, RadarFrame


def _events(rows: list[tuple[int, int, int, int]]) -> np.ndarray:
    return np.array(rows, dtype=EVENT_DTYPE)


def _bin(csr, k: int) -> list[int]:
    indptr, indices = csr
    return indices[indptr[k] : indptr[k + 1]].tolist()


def _detections(xy: list[tuple[float, float]]) -> np.ndarray:
    det = np.zeros(len(xy), dtype=RADAR_DETECTION_DTYPE)
    if xy:
        det["x_m"], det["y_m"] = np.array(xy, dtype=np.float32).T
    return det


def test_identity_pooling_for_the_sim_sensor() -> None:
    x, y = np.meshgrid(np.arange(86), np.arange(65))
    idx = pool_index(x.ravel(), y.ravel(), 86, 65, 65, 86)
    np.testing.assert_array_equal(idx, y.ravel() * 86 + x.ravel())


@pytest.mark.parametrize(("width", "height"), [(86, 65), (240, 180), (320, 240), (346, 260)])
def test_pooling_covers_the_grid_for_any_sensor(width: int, height: int) -> None:
    x, y = np.meshgrid(np.arange(width), np.arange(height))
    idx = pool_index(x.ravel(), y.ravel(), width, height, 65, 86)
    assert idx.min() == 0 and idx.max() == 65 * 86 - 1
    assert np.unique(idx).size == 65 * 86  # every pooled pixel has a block
    # integer scaling keeps order: the corners land on the grid corners
    assert pool_index(np.array([width - 1]), np.array([0]), width, height, 65, 86)[0] == 85
    assert pool_index(np.array([0]), np.array([height - 1]), width, height, 65, 86)[0] == 64 * 86


def test_block_spikes_once_per_bin_and_polarities_split() -> None:
    # DAVIS 240 x 180: pixels (0, 0) and (1, 1) share block (0, 0); bins of 5 ms from t0 = 1000
    ev = _events(
        [
            (1000, 0, 0, 1),
            (1500, 1, 1, 1),  # same block, same bin, same polarity -> one spike
            (2000, 1, 1, -1),  # same block, OFF
            (6000, 239, 179, 1),  # bin 1, last block
            (999, 5, 5, 1),  # before t0: ignored
            (11000, 5, 5, 1),  # after the 2 bins: ignored
        ]
    )
    on, off = encode_dvs(ev, 1000, 2, 5000, 240, 180, 65, 86)
    assert _bin(on, 0) == [0]
    assert _bin(off, 0) == [0]
    assert _bin(on, 1) == [65 * 86 - 1]
    assert _bin(off, 1) == []
    assert on[0].tolist() == [0, 1, 2] and off[0].tolist() == [0, 1, 1]


def test_events_outside_the_sensor_are_dropped() -> None:
    ev = _events([(0, 86, 0, 1), (0, 0, 65, -1), (0, 3, 2, 1)])
    on, off = encode_dvs(ev, 0, 1, 5000, 86, 65, 65, 86)
    assert _bin(on, 0) == [2 * 86 + 3]
    assert _bin(off, 0) == []


def test_radar_quantisation_of_known_points() -> None:
    w, h = 15, 30
    cases = {
        (-5.0, 0.0): (0, 0),  # lower-left corner
        (0.0, 5.0): (7, 14),  # x = 0 -> floor(14 * 0.5) = 7; y = 5 -> floor(29 * 0.5) = 14
        (-0.01, 5.0): (6, 14),  # just left of the centre
        (4.99, 9.99): (13, 28),  # the last lit column / row (eq. (6) `quantrad`: W_r - 1, H_r - 1)
        (2.5, 1.0): (10, 2),  # floor(14 * 0.75) = 10, floor(29 * 0.1) = 2
    }
    for (x, y), (qx, qy) in cases.items():
        got = radar_image_indices(_detections([(x, y)]), w, h, 10.0, 10.0)
        assert got.tolist() == [qy * w + qx], (x, y)


def test_radar_points_outside_are_dropped_and_duplicates_merged() -> None:
    det = _detections([(5.0, 1.0), (-5.01, 1.0), (0.0, -0.1), (0.0, 10.0), (1.0, 1.0), (1.1, 1.02)])
    got = radar_image_indices(det, 15, 30, 10.0, 10.0)
    assert got.tolist() == [2 * 15 + 8]  # only (1.0, 1.0) and its duplicate pixel


def test_radar_image_held_for_the_frame_period() -> None:
    bin_us = 5000
    for rate_hz, steps in ((20, 10), (25, 8)):
        period = 1_000_000 // rate_hz
        enc = RadarEncoder(15, 30, 10.0, 10.0, bin_us, period)
        frames = [RadarFrame(0, _detections([(0.0, 5.0)]))]
        indptr, indices = enc.encode(frames, 0, 30)
        counts = np.diff(indptr)
        assert counts[:steps].tolist() == [1] * steps  # shown `steps` bins ...
        assert counts[steps:].sum() == 0  # ... and not held beyond the period
        assert set(indices.tolist()) == {14 * 15 + 7}


def test_radar_image_replaced_by_the_next_frame_across_calls() -> None:
    enc = RadarEncoder(15, 30, 10.0, 10.0, 5000, 50_000)
    f0 = RadarFrame(2_000, _detections([(0.0, 5.0)]))  # inside bin 0
    f1 = RadarFrame(50_000, _detections([(-5.0, 0.0), (0.0, 5.0)]))  # starts bin 10
    a = enc.encode([f0], 0, 7)  # the frame period is split over two calls
    b = enc.encode([f1], 35_000, 10)  # bins 7..16
    assert np.diff(a[0]).tolist() == [1] * 7
    assert np.diff(b[0]).tolist() == [1, 1, 1] + [2] * 7
    assert _bin(b, 3) == [0, 14 * 15 + 7]


def test_radar_without_period_holds_until_the_next_frame() -> None:
    enc = RadarEncoder(15, 30, 10.0, 10.0, 5000, None)
    indptr, _ = enc.encode([RadarFrame(0, _detections([(0.0, 5.0)]))], 0, 40)
    assert np.diff(indptr).tolist() == [1] * 40


def test_radar_period_must_be_positive() -> None:
    with pytest.raises(FrontendError, match="radar_frame_period_us"):
        RadarEncoder(15, 30, 10.0, 10.0, 5000, 0)


def test_sorted_unique_is_numpy_unique():
    rng = np.random.default_rng(3)
    for n in (0, 1, 2, 7, 1000):
        keys = rng.integers(0, max(n // 3, 1), n, dtype=np.int64)
        got = _sorted_unique(keys)
        np.testing.assert_array_equal(got, np.unique(keys))
        assert got.dtype == np.int64
