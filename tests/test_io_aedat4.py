"""AEDAT4: the real DVXplorer sample (events + IMU), truncated and foreign files."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_file
from helpers import one_error_line

from fusion_slam.io.convert import convert
from fusion_slam.io.sequence import SequenceReader

SAMPLE = "events/dvxplorer_sample.aedat4"


@pytest.fixture(scope="module")
def sample(shared_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("aedat") / "sample.h5"
    convert(shared_file(shared_data, SAMPLE), out)
    return out


def test_sample_events(sample):
    with SequenceReader(sample) as r:
        s = r.summary()
        ev = r.read_events(0, 2**62)
    assert s.n_events == 111_954 and s.source == "aedat4"
    assert (s.sensor_width, s.sensor_height) == (320, 240)
    assert np.all(np.diff(ev["t_us"]) >= 0)
    assert ev["x"].max() < 320 and ev["y"].max() < 240
    assert set(np.unique(ev["p"]).tolist()) == {-1, 1}
    assert 0.55 < s.duration_s < 0.62


def test_sample_imu_units(sample):
    with SequenceReader(sample) as r:
        imu = r.read_imu()
    assert len(imu) == 475
    assert np.all(np.diff(imu.t_us) > 0)
    # gyro deg/s -> rad/s: the sample's camera is nearly still, |w| ~ 0.01 rad/s (~0.5 deg/s);
    # left in deg/s the values would be 57 times larger
    rate = np.linalg.norm(imu.gyro_rad_s, axis=1)
    assert rate.max() < 0.05 and 1e-3 < np.median(rate) < 0.02
    # accelerometer g -> m/s^2: about one gravity
    assert 8.5 < np.median(np.linalg.norm(imu.accel_m_s2, axis=1)) < 11.5


def test_truncated_and_foreign_files(shared_data, tmp_path, capsys):
    data = shared_file(shared_data, SAMPLE).read_bytes()
    cut = tmp_path / "cut.aedat4"
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / "o.h5"
    msg = one_error_line(capsys, ["convert", str(cut), "--out", str(out)])
    assert "cut.aedat4" in msg and "AEDAT4" in msg
    assert not out.exists() and not list(tmp_path.glob(".o.h5.tmp*"))
    foreign = tmp_path / "foreign.aedat4"
    foreign.write_text("#!AER-DAT2.0\nnot this format\n")
    msg = one_error_line(capsys, ["convert", str(foreign), "--out", str(out)])
    assert "not a readable AEDAT4 file" in msg or "truncated" in msg
    assert not out.exists()
