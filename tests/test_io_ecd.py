"""Event Camera Dataset text: the real slices, a folder recording, bad text through the CLI."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_file

from fusion_slam.cli import main
from fusion_slam.io.convert import ConversionError, ConvertOptions, convert, detect_format
from fusion_slam.io.ecd import iter_event_text, read_event_text
from fusion_slam.io.sequence import SequenceReader

SLICES = [
    "boxes_rotation",
    "boxes_translation",
    "poster_rotation",
    "poster_translation",
    "shapes_rotation",
    "shapes_translation",
]


@pytest.mark.parametrize("name", SLICES)
def test_real_slices(shared_data, tmp_path, name):
    src = shared_file(shared_data, f"events/ecd/{name}_events.txt")
    assert detect_format(src) == "ecd"
    s = convert(src, tmp_path / "e.h5")
    assert s.n_events == 30_000 and (s.sensor_width, s.sensor_height) == (240, 180)
    with SequenceReader(tmp_path / "e.h5") as r:
        ev = r.read_events(0, 2**62)
        intrinsics = r.meta.extra["camera_intrinsics"]
    assert np.all(np.diff(ev["t_us"]) >= 0)
    assert ev["x"].max() < 240 and ev["y"].max() < 180
    assert set(np.unique(ev["p"]).tolist()) == {-1, 1}
    first = src.read_text().split("\n", 1)[0].split()
    assert ev["t_us"][0] == round(float(first[0]) * 1e6)
    assert (ev["x"][0], ev["y"][0], ev["p"][0]) == (
        int(first[1]),
        int(first[2]),
        2 * int(first[3]) - 1,
    )
    assert intrinsics["fx"] == pytest.approx(199.092366542)  # calib_davis240c.txt beside it


def test_streaming_blocks_match_whole_read(shared_data):
    src = shared_file(shared_data, "events/ecd/shapes_rotation_events.txt")
    whole = read_event_text(src)
    blocks = list(iter_event_text(src, block=7001))
    assert len(blocks) == 5
    np.testing.assert_array_equal(np.concatenate(blocks), whole)


def _folder(tmp_path, events_text: str):
    d = tmp_path / "rec"
    d.mkdir()
    (d / "events.txt").write_text(events_text)
    (d / "imu.txt").write_text("0.0 0 0 9.81 0 0 0.5\n0.001 0 0 9.81 0 0 0.6\n")
    (d / "groundtruth.txt").write_text("0.0 1 2 3 0 0 0 1\n0.01 1.5 2 3 0 0 0.7071068 0.7071068\n")
    (d / "calib.txt").write_text("200 200 120 90 0 0 0 0 0\n")
    return d


def test_folder_recording(tmp_path):
    d = _folder(tmp_path, "0.000001 1 2 1\n0.0000015 3 4 0\n0.002 239 179 1\n")
    assert detect_format(d) == "ecd"
    s = convert(d, tmp_path / "f.h5")
    assert s.n_events == 3 and s.n_gyro == 2 and s.has_ground_truth
    with SequenceReader(tmp_path / "f.h5") as r:
        ev = r.read_events(0, 10**9)
        imu = r.read_imu()
        gt = r.read_ground_truth()
    assert ev["t_us"].tolist() == [1, 2, 2000] and ev["p"].tolist() == [1, -1, 1]
    np.testing.assert_allclose(imu.gyro_rad_s[:, 2], [0.5, 0.6])
    np.testing.assert_allclose(imu.accel_m_s2[:, 2], 9.81)
    np.testing.assert_allclose(gt["yaw_rad"], [0.0, np.pi / 2], atol=1e-6)


def test_sensor_size_grows_past_davis240c(tmp_path):
    src = tmp_path / "big_events.txt"
    src.write_text("0.1 300 10 1\n0.2 5 200 0\n")
    s = convert(src, tmp_path / "b.h5")
    assert (s.sensor_width, s.sensor_height) == (301, 201)
    with pytest.raises(ConversionError, match="outside the 100x100 sensor"):
        convert(src, tmp_path / "c.h5", options=ConvertOptions(sensor_size=(100, 100)))


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("0.1 1 2 1\n0.2 nan 2 0\n", "NaN or infinite value on line 2"),
        ("0.1 1 2 1\n0.3 1 2 0\n0.2 1 2 0\n", "go back in time on line 3"),
        ("0.1 1 2 1\n0.2 1 2\n", "malformed line 2: 3 columns instead of 4"),
        ("0.1 1 2 1\n0.2 x 2 1\n", "malformed line 2: 'x' in column 2 is not a number"),
        ("0.1 1 2 1\n0.2 1 2 5\n", "polarity must be 0 or 1 on line 2"),
        ("0.1 1.5 2 1\n", "not non-negative integers on line 1"),
        ("", "holds no events"),
    ],
    ids=["nan", "unsorted", "truncated", "text", "polarity", "coordinate", "empty"],
)
def test_bad_text_through_cli(tmp_path, capsys, text, expect):
    src = tmp_path / "bad_events.txt"
    src.write_text(text)
    out = tmp_path / "o.h5"
    out.write_bytes(b"previous good file")
    # even with --overwrite, a conversion that fails leaves the earlier file as it was
    assert main(["convert", str(src), "--out", str(out), "--format", "ecd", "--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and expect in err[0], err
    assert out.read_bytes() == b"previous good file"
    assert not list(tmp_path.glob(".o.h5.tmp*"))


def test_unsorted_across_blocks(tmp_path):
    src = tmp_path / "u_events.txt"
    src.write_text("".join(f"{t:.6f} 1 1 1\n" for t in [0.1, 0.2, 0.3, 0.25, 0.4]))
    with pytest.raises(ConversionError, match="line 4"):
        list(iter_event_text(src, block=3))
