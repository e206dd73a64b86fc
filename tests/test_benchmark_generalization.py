"""benchmarks/generalization.py: the flight table, the recall counting re-uses, and one very
short simulated flight through the measurement code."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import generalization as gen  # noqa: E402

RUN_KEYS = {"world", "pattern", "seed", "set", "backend", "mae_l_m", "odometry_mae_l_m", "ratio",
            "loop_closure_recall", "loop_closures_false", "realtime_factor"}  # fmt: skip
CLOSURE_HEADER = (
    "query,match,query_t_us,match_t_us,score,accepted,reason,fitness,rmse_m,dx_m,dy_m,"
    "dyaw_rad,correction_m,ambiguity,heading_only\n"
)


def test_flight_table_splits_seeds_and_covers_every_world():
    tuning, evaluation = gen.flights("tuning"), gen.flights("eval")
    assert {f.seed for f in tuning} == {0, 1} and {f.seed for f in evaluation} == {2, 3, 4}
    for subset in (tuning, evaluation):
        assert {f.world for f in subset} == {"warehouse", "office", "hall", "garage"}
        assert all(100 <= f.duration_s <= 300 for f in subset)
        for world in gen.WORLDS:  # 2-3 patterns per world
            assert 2 <= len({f.pattern for f in subset if f.world == world}) <= 3
    assert gen.flights("both") == tuning + evaluation
    quick = gen.flights("both", quick=True)
    assert 0 < len(quick) < len(tuning) and {f.set_name for f in quick} == {"tuning", "eval"}
    with pytest.raises(ValueError):
        gen.flights("test")
    part = gen.flights("eval", patterns=("figure-eight",), seeds=(2,))
    assert part and all(f.pattern == "figure-eight" and f.seed == 2 for f in part)
    assert {f.world for f in part} == set(gen.WORLDS)


@pytest.mark.parametrize(
    "args, message",
    [(["--patterns", "spiral"], "--patterns must be among"), (["--seeds", "two"], "integers")],
)
def test_bad_flight_filters_exit_with_one_line(args, message, capsys):
    with pytest.raises(SystemExit) as exc:
        gen.main(["--set", "eval", *args])
    assert exc.value.code == 2 and message in capsys.readouterr().err


def _circle(t_s: np.ndarray, radius_m: float = 3.0, period_s: float = 40.0):
    phase = 2 * math.pi * t_s / period_s
    return radius_m * np.cos(phase), radius_m * np.sin(phase), phase + math.pi / 2


def _run_folder(path: Path, reuse_offset_error_m: float) -> Path:
    """Two laps of a circle (40 s each); keyframes every second; one true and one false closure,
    one re-use at 65.5 s (no node there) registered ``reuse_offset_error_m`` off the truth."""
    from fusion_slam.io.tum import write_tum

    path.mkdir()
    t = np.arange(0, 80.0, 0.01)
    x, y, yaw = _circle(t)
    write_tum(path / "ground_truth.tum", np.round(t * 1e6).astype(np.int64), x, y, yaw)
    nodes = np.arange(0, 80.0, 1.0)
    write_tum(path / "trajectory.tum", (nodes * 1e6).astype(np.int64), *_circle(nodes))
    rows = [
        "1,0,60000000,20000000,0.9,1,ok,1,0.1,0,0,0,0,0,0",  # true: one lap apart
        "2,1,70000000,50000000,0.9,1,ok,1,0.1,0,0,0,0,0,0",  # false: 6 m apart
        "3,1,75000000,35000000,0.9,0,rmse,1,0.1,0,0,0,0,0,0",
    ]  # true but rejected
    (path / "loop_closures.csv").write_text(CLOSURE_HEADER + "\n".join(rows) + "\n")
    (xa, ya, ta), (xb, yb, _) = _circle(np.array([25.5])), _circle(np.array([65.5]))
    c, s = math.cos(ta[0]), math.sin(ta[0])
    dx, dy = xb[0] - xa[0], yb[0] - ya[0]
    local = (c * dx + s * dy + reuse_offset_error_m, -s * dx + c * dy)
    (path / "place_reuse.csv").write_text(
        "t_us,place,place_t_us,dx_m,dy_m,dyaw_rad,new_place\n"
        f"65500000,1,25500000,{local[0]},{local[1]},0,0\n"
    )
    return path


def test_recall_counts_true_closures_and_true_reuses(tmp_path):
    good = gen.recall_with_reuse(_run_folder(tmp_path / "good", 0.0))
    n_rev = good["gt_revisit_keyframes"]
    # the second lap's keyframes (~40 s .. 79 s) and the re-using keyframe at 65.5 s
    assert 38 <= n_rev <= 44
    assert good["revisits_joined"] == 2 and good["place_reuse_true"] == 1
    assert good["loop_closure_recall"] == pytest.approx(2 / n_rev)
    bad = gen.recall_with_reuse(_run_folder(tmp_path / "bad", 2.0))  # re-use 2 m off: false
    assert bad["revisits_joined"] == 1 and bad["place_reuse_true"] == 0
    assert bad["loop_closure_recall"] == pytest.approx(1 / bad["gt_revisit_keyframes"])


def test_one_short_flight_through_the_measurement(tmp_path, monkeypatch):
    monkeypatch.setattr(gen, "CACHE", tmp_path / "cache")
    flight = gen.Flight("eval", "office", "loop", 2, 8.0)  # 2 s at rest, then the flight
    rows = gen.measure_flight(flight, ("gtsam",), str(tmp_path / "runs"))
    assert len(rows) == 1
    row = rows[0]
    assert RUN_KEYS <= set(row)
    assert (row["world"], row["pattern"], row["seed"], row["set"], row["backend"]) == (
        "office", "loop", 2, "eval", "gtsam")  # fmt: skip
    assert row["duration_s"] == pytest.approx(8.0, abs=0.2)
    assert row["mae_l_m"] > 0 and row["odometry_mae_l_m"] > 0
    assert row["ratio"] == pytest.approx(row["mae_l_m"] / row["odometry_mae_l_m"])
    assert row["realtime_factor"] > 0 and row["loop_closures_false"] == 0
    assert row["gt_revisit_keyframes"] == 0 and row["loop_closure_recall"] is None  # 4 s: none
    summary = gen.summary_keys(rows, ("gtsam",))
    assert summary["eval_median_ratio"] == summary["eval_worst_ratio"] == row["ratio"]
    assert summary["eval_false_closures"] == 0 and "tuning_median_ratio" not in summary
    json.dumps({"runs": rows, **summary})  # the --json object serialises
