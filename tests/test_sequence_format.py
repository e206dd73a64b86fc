"""The HDF5 sequence format: round trip, streaming windows, validation."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_slam.io.sequence import SequenceFormatError, SequenceReader, SequenceWriter
from fusion_slam.types import EVENT_DTYPE, RADAR_DETECTION_DTYPE, SequenceMeta


def _events(t_us: np.ndarray) -> np.ndarray:
    ev = np.zeros(t_us.size, dtype=EVENT_DTYPE)
    ev["t_us"] = t_us
    ev["x"] = t_us % 86
    ev["y"] = t_us % 65
    ev["p"] = np.where(t_us % 2 == 0, 1, -1)
    return ev


def _write(path, n_windows=20):
    rng = np.random.default_rng(0)
    with SequenceWriter(path, SequenceMeta(name="t", sensor_width=86, sensor_height=65)) as w:
        for k in range(n_windows):
            w.append_events(_events(np.sort(rng.integers(k * 50_000, (k + 1) * 50_000, 500))))
            det = np.zeros(k % 4, dtype=RADAR_DETECTION_DTYPE)
            det["y_m"] = 3.0
            w.append_radar_frame(k * 50_000, det)
        w.append_imu(np.arange(1000) * 1000, np.zeros((1000, 3)))
        w.append_ground_truth(np.arange(100) * 10_000, np.zeros(100), np.zeros(100), np.zeros(100))


def test_round_trip_and_chunks(tmp_path):
    path = tmp_path / "s.h5"
    _write(path)
    with SequenceReader(path) as r:
        s = r.summary()
        assert s.n_events == 10_000 and s.n_radar_frames == 20 and s.n_gyro == 1000
        assert s.has_ground_truth and s.sensor_width == 86
        total, last = 0, -1
        for chunk in r.iter_chunks(5000):
            t = chunk.events["t_us"]
            assert np.all((t >= chunk.t_start_us) & (t < chunk.t_end_us))
            assert t.size == 0 or t[0] >= last
            last = t[-1] if t.size else last
            total += t.size
        assert total == s.n_events
        assert sum(f.detections.size for f in r.iter_radar_frames()) == s.n_radar_detections
        window = r.read_events(123_457, 654_321)
        assert window["t_us"].min() >= 123_457 and window["t_us"].max() < 654_321


def test_unsorted_and_nan_rejected(tmp_path):
    with pytest.raises(SequenceFormatError, match="not sorted"):
        with SequenceWriter(tmp_path / "a.h5", SequenceMeta()) as w:
            w.append_events(_events(np.array([5, 3, 4])))
    assert not (tmp_path / "a.h5").exists()
    with pytest.raises(SequenceFormatError, match="NaN"):
        with SequenceWriter(tmp_path / "b.h5", SequenceMeta()) as w:
            w.append_imu(np.array([0, 1]), np.array([[0, 0, np.nan], [0, 0, 0]]))


def test_failed_write_keeps_previous_file(tmp_path):
    path = tmp_path / "s.h5"
    _write(path)
    before = path.read_bytes()
    with pytest.raises(SequenceFormatError):
        with SequenceWriter(path, SequenceMeta()) as w:
            w.append_events(_events(np.array([9, 1])))
    assert path.read_bytes() == before


def test_truncated_and_foreign_files(tmp_path):
    path = tmp_path / "s.h5"
    _write(path)
    truncated = tmp_path / "cut.h5"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 3])
    for bad in (truncated, tmp_path / "missing.h5"):
        with pytest.raises(SequenceFormatError):
            SequenceReader(bad)
    text = tmp_path / "x.h5"
    text.write_text("hello")
    with pytest.raises(SequenceFormatError, match="not a readable HDF5"):
        SequenceReader(text)


def test_chunks_hold_every_imu_sample_and_pose_once(tmp_path):
    """Streamed IMU times and ground truth (searched through one time per chunk) partition the
    recording exactly like slicing the loaded arrays."""
    path = tmp_path / "s.h5"
    _write(path)
    with SequenceReader(path) as r:
        imu_t, gt = r.imu_t_us, r.read_ground_truth()
        chunks = list(r.iter_chunks(7_000))
    assert np.array_equal(np.concatenate([c.imu.t_us for c in chunks]), imu_t)
    assert np.array_equal(np.concatenate([c.ground_truth for c in chunks]), gt)


@pytest.mark.parametrize("group, message", [("imu", "imu"), ("ground_truth", "ground truth")])
def test_unsorted_stream_in_a_file_is_rejected(tmp_path, group, message):
    import h5py

    path = tmp_path / "s.h5"
    _write(path)
    with h5py.File(path, "r+") as f:
        t = f[f"{group}/t_us"]
        t[5], t[6] = int(t[6]), int(t[5])
    with pytest.raises(SequenceFormatError, match=f"{message} timestamps are not sorted"):
        with SequenceReader(path) as r:
            list(r.iter_chunks(100_000))
