"""The comparison matrix runs the same through local processes and a Dask cluster."""

from __future__ import annotations

import pytest

from fusion_slam.experiments import ExperimentError, RunSpec, run_matrix, write_tables


def test_dask_scheduler_gives_the_local_result(short_seq1, tmp_path):
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed")
    spec = RunSpec(str(short_seq1), str(short_seq1), "radar", "gtsam", seed=0)
    local = run_matrix([spec], tmp_path / "local", jobs=1)
    with distributed.LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster:
        remote = run_matrix([spec], tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert local[0]["mae_l_m"] == pytest.approx(remote[0]["mae_l_m"], abs=1e-9)
    tables = write_tables(local + remote, tmp_path)
    assert "Radar / gtsam" in tables["markdown"].read_text()
    assert tables["mae_plot"].stat().st_size > 0  # the MAE_L bar chart


def test_unreachable_scheduler_is_one_clear_error(tmp_path):
    pytest.importorskip("distributed", reason="dask.distributed not installed")
    with pytest.raises(ExperimentError, match="cannot reach the Dask scheduler"):
        run_matrix([], tmp_path, scheduler="tcp://127.0.0.1:9")
