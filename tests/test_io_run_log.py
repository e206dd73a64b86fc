"""The streamed run logs: odometry, closure verdicts and re-use rows appended while a run goes."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_slam.eval.report import read_closures, read_place_reuses
from fusion_slam.io.closures_csv import write_closures_csv
from fusion_slam.io.run_log import CLOSURES_FILE, ODOMETRY_FILE, REUSE_FILE, RunLogWriter
from fusion_slam.io.tum import read_tum
from fusion_slam.types import PLACE_REUSE_DTYPE, POSE2_DTYPE, ClosureDecision


def _odometry(t0: int, n: int) -> np.ndarray:
    out = np.zeros(n, dtype=POSE2_DTYPE)
    out["t_us"] = t0 + 50_000 * np.arange(n)
    out["x_m"], out["y_m"] = 0.1 * np.arange(n), -0.05 * np.arange(n)
    out["yaw_rad"] = np.linspace(-3.0, 3.0, n)
    return out


def _decision(q: int, accepted: bool) -> ClosureDecision:
    reason = "ok" if accepted else "gate, far"  # (a comma: CSV quoting)
    return ClosureDecision(
        q, 0, q * 1000, 0, 0.7, accepted, reason, 0.9, 0.05, 1, -2, 0.1, 0.2, 0.5,
        sigma_across_m=0.12, sigma_along_m=0.4, ridge_yaw_rad=0.3,
        sigma_yaw_rad=0.05, yaw_spread_rad=0.07,
    )  # fmt: skip


def _reuse(t_us: int) -> np.ndarray:
    return np.array([(t_us, 3, 300, 0.1, -0.2, 0.01, 0)], dtype=PLACE_REUSE_DTYPE)


def test_streamed_logs_read_back_whole(tmp_path):
    odo = [_odometry(0, 7), _odometry(350_000, 0), _odometry(350_000, 5)]
    decisions = [[_decision(1, True)], [], [_decision(2, False), _decision(3, True)]]
    reuses = [_reuse(100), _reuse(200)[:0], _reuse(300)]
    with RunLogWriter(tmp_path) as logs:
        for o, d, r in zip(odo, decisions, reuses):
            logs.write(o, d, r)
        assert not (tmp_path / ODOMETRY_FILE).exists()  # in place only when closed
    assert logs.n_odometry == 12 and logs.n_decisions == 3 and logs.n_accepted == 2
    assert logs.last_odometry_t_us == 350_000 + 4 * 50_000
    back = read_tum(tmp_path / ODOMETRY_FILE)
    expected = np.concatenate(odo)
    assert np.array_equal(back["t_us"], expected["t_us"])
    for f in ("x_m", "y_m", "yaw_rad"):
        np.testing.assert_allclose(back[f], expected[f], atol=1e-8)
    assert read_closures(tmp_path / CLOSURES_FILE) == [d for ds in decisions for d in ds]
    whole = tmp_path / "whole.csv"  # the same rows as the one-shot writer's
    write_closures_csv(whole, [d for ds in decisions for d in ds])
    assert whole.read_text() == (tmp_path / CLOSURES_FILE).read_text()
    assert np.array_equal(read_place_reuses(tmp_path / REUSE_FILE), np.concatenate(reuses))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [ODOMETRY_FILE, CLOSURES_FILE, REUSE_FILE, "whole.csv"]
    )


def test_an_error_keeps_the_earlier_run(tmp_path):
    (tmp_path / CLOSURES_FILE).write_text("earlier run\n")
    with pytest.raises(RuntimeError), RunLogWriter(tmp_path, reuse_log=False) as logs:
        logs.write(_odometry(0, 3), [_decision(1, True)])
        raise RuntimeError("the run failed")
    assert (tmp_path / CLOSURES_FILE).read_text() == "earlier run\n"
    assert [p.name for p in tmp_path.iterdir()] == [CLOSURES_FILE]  # no temporary left


def test_without_a_reuse_log_no_reuse_file(tmp_path):
    with RunLogWriter(tmp_path, reuse_log=False) as logs:
        logs.write(_odometry(0, 2), [], _reuse(5))
    assert not (tmp_path / REUSE_FILE).exists() and logs.n_reuses == 0
