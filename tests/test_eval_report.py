"""evaluate_run on a tiny synthetic run folder; errors naming the file; Table II formatting."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fusion_slam.eval import report
from fusion_slam.eval.report import (
    EvaluationError,
    evaluate_run,
    format_table_csv,
    format_table_markdown,
    read_closures,
    write_table,
)
from fusion_slam.types import POSE2_DTYPE, wrap_angle

COLUMNS = (
    "query,match,query_t_us,match_t_us,score,accepted,reason,fitness,rmse_m,dx_m,dy_m,dyaw_rad"
).split(",")
WALLS = [[-6.0, -6.0, 6.0, -6.0], [6.0, -6.0, 6.0, 6.0], [6.0, 6.0, -6.0, 6.0]]


def _circle(n: int, dt_us: int, laps: float = 2.0) -> np.ndarray:
    th = np.linspace(0.0, 2 * math.pi * laps, n)
    out = np.zeros(n, dtype=POSE2_DTYPE)
    out["t_us"] = 1_000_000 + np.arange(n) * dt_us
    out["x_m"], out["y_m"] = 5 * np.cos(th), 5 * np.sin(th)
    out["yaw_rad"] = wrap_angle(th + math.pi / 2)
    return out


def _write_tum(path: Path, poses: np.ndarray) -> None:
    with open(path, "w") as fh:
        fh.write("# t x y z qx qy qz qw\n")
        for p in poses:
            h = 0.5 * p["yaw_rad"]
            fh.write(
                f"{p['t_us'] / 1e6:.6f} {p['x_m']:.9f} {p['y_m']:.9f} 0 0 0 "
                f"{math.sin(h):.12f} {math.cos(h):.12f}\n"
            )


def _write_ply(path: Path, xy: np.ndarray) -> None:
    lines = ["ply", "format ascii 1.0", f"element vertex {len(xy)}"]
    lines += ["property double x", "property double y", "property double z", "end_header"]
    lines += [f"{x:.6f} {y:.6f} 0" for x, y in xy]
    path.write_text("\n".join(lines) + "\n")


def make_run(
    root: Path, ground_truth: bool = True, rotation: float = 0.3, shift=(2.0, -1.0)
) -> Path:
    """A run folder in the pipeline's layout: estimate = rotated/shifted GT (+0.1 m in x)."""
    root.mkdir(parents=True, exist_ok=True)
    gt = _circle(2000, 10_000)  # 20 s at 100 Hz
    c, s = math.cos(rotation), math.sin(rotation)

    def move(p: np.ndarray) -> np.ndarray:
        out = p.copy()
        out["x_m"] = c * p["x_m"] - s * p["y_m"] + shift[0]
        out["y_m"] = s * p["x_m"] + c * p["y_m"] + shift[1]
        out["yaw_rad"] = wrap_angle(p["yaw_rad"] + rotation)
        return out

    est = move(gt[::20])
    est["x_m"] += 0.1
    _write_tum(root / "trajectory.tum", est)
    _write_tum(root / "trajectory_odometry.tum", move(gt[::5]))
    if ground_truth:
        _write_tum(root / "ground_truth.tum", gt)
        (root / "world_segments.json").write_text(json.dumps({"world_segments_m": WALLS}))
    t = est["t_us"]
    rows = [
        [60, 10, t[60], t[10], 0.91, 1, "accepted", 0.8, 0.05, 0, 0, 0],  # true (same place)
        [70, 45, t[70], t[45], 0.70, 1, "accepted", 0.6, 0.09, 0, 0, 0],  # false
        [80, 30, t[80], t[30], 0.62, 0, "icp_fitness", 0.1, 0.4, "", "", ""],
    ]
    with open(root / "loop_closures.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(COLUMNS)
        writer.writerows(rows)
    wall = np.column_stack([np.linspace(-6, 6, 50), np.full(50, -6.1)])  # 0.1 m off the wall
    m = np.array([[c, -s], [s, c]])
    _write_ply(root / "obstacles.ply", wall @ m.T + np.asarray(shift) + [0.1, 0.0])
    info = {
        "realtime_factor": 4.2,
        "complete": True,
        "sequence": "/data/seq1_seed0.h5",
        "sequence_name": "seq1",
        "modality": "fusion",
        "backend": "gtsam",
        "ground_truth_poses": int(gt.size) if ground_truth else 0,
        "has_world_segments": ground_truth,
    }
    (root / "run_info.json").write_text(json.dumps(info))
    (root / "config.yaml").write_text("modality: fusion\nbackend: gtsam\n")
    return root


def test_evaluate_run_writes_metrics(tmp_path):
    run = make_run(tmp_path / "run")
    metrics = evaluate_run(run)
    on_disk = json.loads((run / "metrics.json").read_text())
    assert on_disk == metrics
    assert metrics["has_ground_truth"] is True
    assert metrics["mae_l_m"] < 0.01  # the 0.1 m x offset is aligned away
    assert metrics["odometry_mae_l_m"] < 1e-3
    assert metrics["alignment"]["rotation_rad"] == pytest.approx(0.3, abs=1e-3)
    # 0.1 m off a wall turned by 0.3 rad: the L1 distance to a line is d / ||normal||_inf
    assert metrics["obstacle_mae_m_m"] == pytest.approx(0.1 / math.cos(0.3), abs=0.005)
    assert metrics["loop_closures_proposed"] == 3 and metrics["loop_closures_accepted"] == 2
    assert metrics["loop_closures_false"] == 1 and metrics["loop_closure_precision"] == 0.5
    assert metrics["realtime_factor"] == 4.2
    assert metrics["modality"] == "fusion" and metrics["sequence_name"] == "seq1"
    assert not list(run.glob(".metrics.json.tmp*"))


def test_evaluate_run_without_ground_truth(tmp_path, caplog):
    run = make_run(tmp_path / "run", ground_truth=False)
    metrics = evaluate_run(run)
    assert metrics["has_ground_truth"] is False
    assert "mae_l_m" not in metrics and "loop_closures_false" not in metrics
    assert metrics["loop_closures_accepted"] == 2
    assert "no ground truth" in caplog.text


def test_run_trajectory_reader_round_trip(tmp_path):
    gt = _circle(50, 10_000)
    _write_tum(tmp_path / "a.tum", gt)
    back = report.read_trajectory(tmp_path / "a.tum")
    np.testing.assert_array_equal(back["t_us"], gt["t_us"])
    np.testing.assert_allclose(back["yaw_rad"], gt["yaw_rad"], atol=1e-9)
    np.testing.assert_allclose(back["x_m"], gt["x_m"], atol=1e-8)


@pytest.mark.parametrize(
    "name",
    [
        "run_info.json",
        "trajectory.tum",
        "trajectory_odometry.tum",
        "loop_closures.csv",
        "ground_truth.tum",
        "world_segments.json",
        "obstacles.ply",
    ],
)
def test_missing_file_is_named(tmp_path, name):
    run = make_run(tmp_path / "run")
    evaluate_run(run)
    earlier = (run / "metrics.json").read_text()
    (run / name).unlink()
    with pytest.raises(EvaluationError, match=name):
        evaluate_run(run)
    assert (run / "metrics.json").read_text() == earlier  # not replaced by thinner metrics


def test_folder_from_before_the_run_info_keys(tmp_path):
    """A run folder written before run_info.json recorded its outputs: the earlier metrics.json
    says whether it had ground truth."""
    run = make_run(tmp_path / "run")
    info = json.loads((run / "run_info.json").read_text())
    del info["ground_truth_poses"], info["has_world_segments"]
    (run / "run_info.json").write_text(json.dumps(info))
    evaluate_run(run)
    (run / "ground_truth.tum").unlink()
    with pytest.raises(EvaluationError, match="ground_truth.tum is missing"):
        evaluate_run(run)


def test_cut_ground_truth_is_an_error(tmp_path):
    run = make_run(tmp_path / "run")
    lines = (run / "ground_truth.tum").read_text().splitlines(keepends=True)
    (run / "ground_truth.tum").write_text("".join(lines[:1001]))  # the header and 1000 poses
    with pytest.raises(EvaluationError, match="holds 1000 poses, but the run wrote 2000"):
        evaluate_run(run)


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("trajectory.tum", "0.0 1 2 3\n"),
        ("loop_closures.csv", "query,match\n1,2\n"),
        ("run_info.json", "{not json"),
        ("obstacles.ply", "this is not a ply file\n"),
        ("world_segments.json", '{"world_segments_m": [[1, 2, 3]]}'),
    ],
)
def test_unreadable_file_is_named(tmp_path, name, text):
    run = make_run(tmp_path / "run")
    (run / name).write_text(text)
    with pytest.raises(EvaluationError, match=name):
        evaluate_run(run)
    assert not (run / "metrics.json").exists()


def test_missing_run_folder(tmp_path):
    with pytest.raises(EvaluationError, match="not found"):
        evaluate_run(tmp_path / "nothing")


def test_read_closures_accepts_blank_optional_cells(tmp_path):
    run = make_run(tmp_path / "run")
    closures = read_closures(run / "loop_closures.csv")
    assert [c.accepted for c in closures] == [True, True, False]
    assert math.isnan(closures[2].dx_m) and closures[2].reason == "icp_fitness"


def _row(seq, modality, backend, l, m, ate, odo_l=2.0, odo_m=1.0):
    return {
        "sequence": seq,
        "modality": modality,
        "backend": backend,
        "mae_l_m": l,
        "mae_m_m": m,
        "ate_rmse_m": ate,
        "odometry_mae_l_m": odo_l,
        "odometry_mae_m_m": odo_m,
        "odometry_ate_rmse_m": 2.5,
    }


def test_table_layout(tmp_path):
    rows = [
        _row("seq1", "radar", "ratslam", 0.68, 0.28, 0.9),
        _row("seq1", "fusion", "ratslam", 0.51, 0.17, 0.7),
        _row("seq2", "radar", "ratslam", 0.98, 0.64, 1.2),
        _row("seq2", "fusion", "ratslam", 0.80, 0.46, 1.0),
        _row("seq2", "fusion", "ratslam", 0.82, 0.44, 1.0),  # a second seed: averaged
        {"sequence": "seq1", "method": "ORB features", "mae_l_m": 0.46, "mae_m_m": 0.17},
    ]
    md = format_table_markdown(rows)
    lines = md.strip().splitlines()
    assert lines[0].split("|")[1:-1] == [
        " method ",
        " seq1 (L) ",
        " seq1 (M) ",
        " seq1 ATE ",
        " seq2 (L) ",
        " seq2 (M) ",
        " seq2 ATE ",
    ]
    assert lines[2].startswith("| Odometry only | 2.00 | 1.00 | 2.50 |")
    assert "| DVS-Radar / ratslam | 0.51 | **0.17** | **0.70** | **0.81** | **0.45** |" in md
    assert "| ORB features | **0.46** | **0.17** | - | - | - | - |" in md
    text = format_table_csv(rows, include_ate=False)
    parsed = list(csv.reader(text.splitlines()))
    assert parsed[0] == ["method", "seq1 (L)", "seq1 (M)", "seq2 (L)", "seq2 (M)"]
    assert parsed[2][0] == "Radar / ratslam" and float(parsed[2][1]) == 0.68
    assert parsed[-1] == ["ORB features", "0.46", "0.17", "", ""]
    path = write_table(tmp_path / "t.md", rows)
    assert path.read_text() == md


def test_evaluate_run_without_the_tum_module(tmp_path, monkeypatch):
    """The private TUM reader takes over when fusion_slam.io.tum cannot be imported."""
    import sys

    run = make_run(tmp_path / "run")
    expected = evaluate_run(run, write=False)
    monkeypatch.setitem(sys.modules, "fusion_slam.io.tum", None)
    got = evaluate_run(run, write=False)
    assert got["mae_l_m"] == pytest.approx(expected["mae_l_m"], abs=1e-9)
    assert got["loop_closures_false"] == expected["loop_closures_false"]


def test_empty_obstacle_cloud(tmp_path):
    run = make_run(tmp_path / "run")
    (run / "obstacles.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty double x\nproperty double y\n"
        "property double z\nend_header\n"
    )
    metrics = evaluate_run(run, write=False)
    assert metrics["n_map_points"] == 0 and metrics["obstacle_mae_m_m"] is None
