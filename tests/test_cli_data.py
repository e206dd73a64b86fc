"""``fusion-slam convert`` and ``fusion-slam info``: smoke tests on real files, one-line errors."""

from __future__ import annotations

import json

import pytest
from conftest import shared_file
from helpers import one_error_line

from fusion_slam.cli import main

INFO_KEYS = {
    "duration_s",
    "n_events",
    "n_radar_frames",
    "n_radar_detections",
    "n_gyro",
    "has_ground_truth",
    "sensor_width",
    "sensor_height",
}


def test_convert_bag_then_info_json(shared_data, tmp_path, capsys):
    bag = shared_file(shared_data, "radar/ti_mmwave_rio_demo.bag")
    calib = shared_file(shared_data, "radar/ti_mmwave_rio_calib.yaml")
    out = tmp_path / "demo.h5"
    argv = ["convert", str(bag), "--out", str(out), "--extrinsics", str(calib), "--json"]
    assert main(argv) == 0
    converted = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert converted["n_radar_frames"] == 412
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert INFO_KEYS <= info.keys()
    assert info["n_radar_frames"] == 412 and info["n_radar_detections"] == 17_872
    assert info["n_gyro"] == 8270 and info["n_events"] == 0 and not info["has_ground_truth"]
    assert 40.3 < info["duration_s"] < 40.5
    assert main(["info", str(out)]) == 0
    assert "412" in capsys.readouterr().out


def test_convert_aedat4_info(shared_data, tmp_path, capsys):
    src = shared_file(shared_data, "events/dvxplorer_sample.aedat4")
    out = tmp_path / "a.h5"
    assert main(["convert", str(src), "-o", str(out), "--format", "aedat4"]) == 0
    assert "111954 events" in capsys.readouterr().out
    assert main(["info", "--json", str(out)]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (info["n_events"], info["n_gyro"]) == (111_954, 475)
    assert (info["sensor_width"], info["sensor_height"]) == (320, 240)


def test_info_on_truncated_and_foreign_files(tmp_path, capsys, shared_data):
    src = shared_file(shared_data, "events/ecd/boxes_rotation_events.txt")
    good = tmp_path / "g.h5"
    assert main(["convert", str(src), "--out", str(good)]) == 0
    cut = tmp_path / "cut.h5"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    assert "cut.h5" in one_error_line(capsys, ["info", str(cut)])
    assert "not found" in one_error_line(capsys, ["info", str(tmp_path / "none.h5")])
    assert "cut.h5" in one_error_line(capsys, ["info", "--json", str(cut)])


@pytest.mark.parametrize(
    ("name", "content", "expect"),
    [
        ("x.unknown", "hello", "cannot tell the format"),
        ("x.txt", "1 2 3\n", "3 columns"),
    ],
)
def test_convert_undetectable_input(tmp_path, capsys, name, content, expect):
    src = tmp_path / name
    src.write_text(content)
    assert expect in one_error_line(capsys, ["convert", str(src), "--out", str(tmp_path / "o.h5")])
    assert not (tmp_path / "o.h5").exists()


def test_convert_bad_options(tmp_path, capsys, shared_data):
    src = shared_file(shared_data, "events/ecd/boxes_rotation_events.txt")
    out = str(tmp_path / "o.h5")
    assert "not found" in one_error_line(capsys, ["convert", str(tmp_path / "no.bag"), "-o", out])
    msg = one_error_line(capsys, ["convert", str(src), "-o", out, "--extrinsics", str(src)])
    assert "extrinsics" in msg
    yaml = tmp_path / "calib.yaml"
    yaml.write_text("l_b_r_x: 0.1\nl_b_r_y: 0\nl_b_r_z: 0\n")
    assert "q_b_r_x" in one_error_line(capsys, ["convert", str(src), "-o", out, "--extrinsics", str(yaml)])  # fmt: skip
    msg = one_error_line(capsys, ["convert", str(src), "-o", out, "--sensor-size", "big"])
    assert "--sensor-size" in msg
    msg = one_error_line(capsys, ["convert", str(src), "-o", out, "--format", "mp4"])
    assert "unknown format 'mp4'" in msg and "rosbag" in msg
    msg = one_error_line(capsys, ["convert", str(src), "-o", out, "--radar-frame", "enu"])
    assert "unknown radar frame 'enu'" in msg
    assert not (tmp_path / "o.h5").exists()


def test_convert_does_not_overwrite_its_input(tmp_path, capsys, shared_data):
    src = shared_file(shared_data, "events/ecd/boxes_rotation_events.txt")
    out = tmp_path / "e.h5"
    assert main(["convert", str(src), "--out", str(out)]) == 0
    capsys.readouterr()
    msg = one_error_line(capsys, ["convert", str(out), "--out", str(out), "--format", "tum"])
    assert "overwrite the input" in msg
