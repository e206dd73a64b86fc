"""The orchestrator: read a sequence, step the SLAM algorithm, show progress, write results.

``run_sequence(path, out_dir, config)`` writes into ``out_dir``:

- ``trajectory.tum`` (every node/keyframe) and ``trajectory_odometry.tum`` (dense EKF);
- ``ground_truth.tum`` and ``world_segments.json`` when the sequence has them;
- ``graph.g2o`` (the final pose / experience graph);
- ``loop_closures.csv`` (every proposal with its score and verdict);
- ``obstacles.ply`` (the Open3D obstacle cloud) and ``similarity.npy`` (node code similarities);
- ``config.yaml`` (the full config used) and ``run_info.json`` (timing, ``complete`` flag);
- ``metrics.json`` when ground truth exists, and PNG plots.

The run is written into a temporary folder beside ``out_dir`` and renamed into place at the end (an
``out_dir`` with earlier results is an error unless ``overwrite=True``). The three logs that grow
with the flight time (dense odometry, closure verdicts, re-use rows) are streamed to their
temporary files as the run goes (``fusion_slam.io.run_log``), so that the run's memory does not
grow with them. A run interrupted by Ctrl-C still writes what it has, with ``complete: false`` in
``run_info.json``.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fusion_slam.arguments import (
    require_bool,
    require_callable,
    require_instance,
    require_number,
    require_path,
)
from fusion_slam.atomic import atomic_path, staged_dir
from fusion_slam.config import SlamConfig, save_yaml
from fusion_slam.io.run_log import CLOSURES_FILE, ODOMETRY_FILE, RunLogWriter
from fusion_slam.io.sequence import SequenceReader
from fusion_slam.memory import release_free_memory
from fusion_slam.run_record import run_record
from fusion_slam.slam import Slam, SlamError, check_streams

log = logging.getLogger(__name__)

CHUNK_US = 100_000  # stream the sequence in 100 ms windows
TRIM_EVERY_CHUNKS = 300  # hand freed heap pages back every 30 s of flight (fusion_slam.memory)
MAX_SIMILARITY_NODES = 1000  # side of the saved / plotted code similarity matrix


@dataclass
class RunResult:
    """Summary of a finished (or interrupted) run."""

    out_dir: Path
    complete: bool
    sequence_duration_s: float
    wall_time_s: float
    realtime_factor: float
    n_nodes: int
    n_closures_accepted: int
    backend_time_s: float
    metrics: dict | None


def _radar_period_us(reader: SequenceReader) -> int:
    t = reader.radar_frame_t_us
    return int(np.median(np.diff(t))) if t.size > 1 else 50_000


def run_sequence(
    sequence_path: str | Path,
    out_dir: str | Path,
    config: SlamConfig | None = None,
    progress: bool = False,
    plots: bool = True,
    max_duration_s: float | None = None,
    on_chunk: Callable[[float], None] | None = None,
    overwrite: bool = False,
) -> RunResult:
    """Run SLAM on a sequence file and write every output into ``out_dir``. ``on_chunk`` (for
    progress reporting) is called after every 100 ms chunk with the flight seconds done.

    The run is written into a temporary folder beside ``out_dir`` that replaces it at the end
    (``fusion_slam.atomic.staged_dir``): a folder holding earlier results is an error unless
    ``overwrite``, and a run that fails leaves it as it was. A wrong argument type is an
    :class:`~fusion_slam.arguments.ArgumentTypeError` naming it."""
    require_path("sequence_path", sequence_path)
    require_path("out_dir", out_dir)
    require_instance("config", config, SlamConfig, optional=True)
    require_number("max_duration_s", max_duration_s, optional=True)
    require_callable("on_chunk", on_chunk, optional=True)
    for name, flag in (("progress", progress), ("plots", plots), ("overwrite", overwrite)):
        require_bool(name, flag)
    if max_duration_s is not None and not (math.isfinite(max_duration_s) and max_duration_s > 0):
        raise SlamError(f"the duration to process must be > 0 seconds, got {max_duration_s}")
    final_dir = Path(out_dir)
    with staged_dir(final_dir, overwrite) as work_dir:
        result = _run_into(
            sequence_path,
            work_dir,
            config or SlamConfig(),
            progress,
            plots,
            max_duration_s,
            on_chunk,
        )
    return dataclasses.replace(result, out_dir=final_dir)


def _run_into(
    sequence_path: str | Path,
    out_dir: Path,
    config: SlamConfig,
    progress: bool,
    plots: bool,
    max_duration_s: float | None,
    on_chunk: Callable[[float], None] | None,
) -> RunResult:
    """:func:`run_sequence` writing into the (temporary) folder ``out_dir``, in named steps:
    open the sequence, build the algorithm, run the loop, write the outputs, evaluate, plot."""
    with SequenceReader(sequence_path) as reader:
        _open(reader, config, out_dir)
        slam = _build(reader, config)
        window = _Window.of(reader, max_duration_s)
        logs = RunLogWriter(out_dir, reuse_log=config.backend.reuses_places)
        wall_start = time.perf_counter()
        complete = _loop(slam, reader, logs, window, progress, on_chunk, wall_start)
        wall_s = time.perf_counter() - wall_start
        release_free_memory()  # before the outputs: the batch pass's temporaries
        last_us = logs.last_odometry_t_us
        processed_s = (
            window.duration_s if complete or last_us is None else (last_us - window.t0_us) * 1e-6
        )
        n_ground_truth = _write_ground_truth(reader, out_dir / "ground_truth.tum")
        world_segments = reader.meta.extra.get("world_segments_m")
        info = _run_info(sequence_path, reader, config, slam, complete, window, processed_s, wall_s)
        # what `fusion-slam eval` must find again (a damaged folder is an error, not quietly
        # thinner metrics)
        info["ground_truth_poses"] = n_ground_truth
        info["has_world_segments"] = bool(world_segments)
        info["record"] = run_record(sequence_path)  # version, commit, command, input SHA-256
    similarity = _write_outputs(slam, out_dir, world_segments, info)
    plot_data = _PlotData.of(slam, similarity) if plots else None
    backend_time_s = slam.backend_time_s
    # the evaluation re-reads the outputs: release the SLAM state (graph, map, codes) first, so
    # that its memory, not more, serves the evaluation of a long flight
    del slam
    gc.collect()
    release_free_memory()
    has_ground_truth = n_ground_truth > 0
    metrics = _evaluate(out_dir) if has_ground_truth and complete else None
    if plot_data is not None:
        from fusion_slam.io.tum import read_tum

        ground_truth = read_tum(out_dir / "ground_truth.tum") if has_ground_truth else None
        _write_plots(plot_data, out_dir, ground_truth, world_segments)
    return RunResult(
        out_dir=out_dir,
        complete=complete,
        sequence_duration_s=window.duration_s,
        wall_time_s=wall_s,
        realtime_factor=info["realtime_factor"],
        n_nodes=info["n_nodes"],
        n_closures_accepted=logs.n_accepted,
        backend_time_s=backend_time_s,
        metrics=metrics,
    )


@dataclass(frozen=True)
class _Window:
    """The flight time a run processes: ``[t0_us, t1_us]`` (µs), ``duration_s`` long."""

    t0_us: int
    t1_us: int

    @classmethod
    def of(cls, reader: SequenceReader, max_duration_s: float | None) -> _Window:
        t0_us, t1_us = reader.time_range_us()
        if max_duration_s is not None:
            t1_us = min(t1_us, t0_us + int(max_duration_s * 1e6))
        return cls(t0_us, t1_us)

    @property
    def duration_s(self) -> float:
        return (self.t1_us - self.t0_us) * 1e-6


def _open(reader: SequenceReader, config: SlamConfig, out_dir: Path) -> None:
    """Check that the sequence has every stream the run needs; write ``config.yaml``."""
    summary = reader.summary()
    check_streams(
        config,
        reader.meta,
        {
            "gyro": summary.n_gyro,
            "events": summary.n_events,
            "radar": summary.n_radar_frames,
            "radar_detections": summary.n_radar_detections,
            "frames": summary.n_frames,
        },
    )
    save_yaml(config, out_dir / "config.yaml")


def _build(reader: SequenceReader, config: SlamConfig) -> Slam:
    """The algorithm for this sequence, streaming its logs (no history kept)."""
    return Slam(config, reader.meta, _radar_period_us(reader), keep_history=False)


def _loop(
    slam: Slam,
    reader: SequenceReader,
    logs: RunLogWriter,
    window: _Window,
    progress: bool,
    on_chunk: Callable[[float], None] | None,
    wall_start: float,
) -> bool:
    """Step ``slam`` over the window's 100 ms chunks and finish it, streaming the logs; False
    when Ctrl-C stopped it (the logs so far are kept), True when it ran to the end."""
    complete = True
    bar = _progress_bar(window.duration_s) if progress else None
    try:
        chunks = reader.iter_chunks(CHUNK_US, window.t0_us, window.t1_us + 1)
        for k, chunk in enumerate(chunks, 1):
            step = slam.step(chunk)
            logs.write(step.odometry, step.decisions, step.reuses)
            if k % TRIM_EVERY_CHUNKS == 0:
                release_free_memory()
            sim_s = (chunk.t_end_us - window.t0_us) * 1e-6
            if on_chunk is not None:
                on_chunk(sim_s)
            if bar is not None:
                elapsed = time.perf_counter() - wall_start
                # the last chunk may end past the rounded total: never fill beyond it
                bar.update(round(min(sim_s, bar.total) - bar.n, 3))
                bar.set_postfix(rtf=f"{sim_s / max(elapsed, 1e-9):.1f}x", refresh=False)
        step = slam.finish()
        logs.write(step.odometry, step.decisions, step.reuses)
    except KeyboardInterrupt:
        complete = False
        log.warning("interrupted: writing the outputs so far, marked incomplete")
    except BaseException:
        logs.abort()
        raise
    finally:
        if bar is not None:
            bar.close()
    logs.close()
    return complete


def _run_info(
    sequence_path: str | Path,
    reader: SequenceReader,
    config: SlamConfig,
    slam: Slam,
    complete: bool,
    window: _Window,
    processed_s: float,
    wall_s: float,
) -> dict:
    """The timing and size figures of ``run_info.json``."""
    n_nodes = int(slam.backend.node_poses().shape[0])
    return {
        "sequence": str(Path(sequence_path).resolve()),
        "sequence_name": reader.meta.name,
        "modality": config.modality,
        "backend": config.backend,
        "complete": complete,
        "sequence_duration_s": window.duration_s,
        "processed_s": processed_s,
        "wall_time_s": wall_s,
        "realtime_factor": processed_s / wall_s if wall_s > 0 else float("inf"),
        "n_nodes": n_nodes,
        "n_places": int(getattr(slam.backend, "n_places", n_nodes)),
        "backend_time_s": slam.backend_time_s,
        "radar_updates": slam.n_radar_updates,
        "radar_updates_without_velocity": slam.n_radar_rejected,
    }


def _evaluate(out_dir: Path) -> dict:
    """metrics.json of the finished run folder (``fusion_slam.eval.report.evaluate_run``)."""
    from fusion_slam.eval.report import evaluate_run

    return evaluate_run(out_dir)


def _progress_bar(duration_s: float):
    from tqdm import tqdm

    return tqdm(
        total=round(duration_s, 1),
        desc="sim time",
        leave=False,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s "
        "[{elapsed}<{remaining}{postfix}]",
    )


def _write_json(path: Path, payload: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(payload, indent=2, default=float) + "\n")


def _write_outputs(
    slam: Slam, out_dir: Path, world_segments: list | None, info: dict
) -> tuple[np.ndarray, int]:
    """Write the output files that hold the final state (the streamed logs are written
    already); returns the saved similarity matrix and its node step."""
    from fusion_slam.io.g2o import write_g2o
    from fusion_slam.io.tum import write_tum

    def tum(path: Path, traj: np.ndarray) -> None:
        write_tum(path, traj["t_us"], traj["x_m"], traj["y_m"], traj["yaw_rad"])

    tum(out_dir / "trajectory.tum", slam.node_trajectory())
    if world_segments:
        _write_json(out_dir / "world_segments.json", {"world_segments_m": world_segments})
    graph = slam.backend.to_pose_graph()
    if graph.ids.size:
        write_g2o(graph, out_dir / "graph.g2o")
    slam.obstacle_map.export(out_dir / "obstacles.ply")
    similarity, step = similarity_for_plot(slam)
    with atomic_path(out_dir / "similarity.npy") as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, similarity)
    _write_json(out_dir / "run_info.json", info)
    return similarity, step


def _write_ground_truth(reader: SequenceReader, path: Path) -> int:
    """Write the sequence's ground truth (if any) as TUM; the number of poses. The poses are not
    kept: the evaluation and the plots read the file back, so a long flight's ground truth is not
    held twice."""
    from fusion_slam.io.tum import write_tum

    truth = reader.read_ground_truth()
    if truth.size:
        write_tum(path, truth["t_us"], truth["x_m"], truth["y_m"], truth["yaw_rad"])
    return int(truth.size)


@dataclass(frozen=True)
class _PlotData:
    """What the plots need from a finished run's state (kept when the SLAM state is released;
    the streamed odometry and closure log are read back from the run folder)."""

    estimate: np.ndarray  # POSE2 keyframe trajectory
    map_xy: np.ndarray  # (n, 2) obstacle cloud as exported
    similarity: np.ndarray  # as saved in similarity.npy: rows are every step-th code
    step: int
    code_nodes: np.ndarray  # node id of each code row (keyframes that re-used a place have none)

    @classmethod
    def of(cls, slam: Slam, similarity: tuple[np.ndarray, int]) -> _PlotData:
        matrix, step = similarity
        return cls(
            slam.node_trajectory(),
            np.asarray(slam.obstacle_map.point_cloud().points)[:, :2].copy(),
            matrix,
            step,
            slam.proposer.node_ids,
        )

    def closures_as_rows(self, closures: list) -> list:
        """The closure log with query / match as rows of ``similarity``."""
        rows = self.code_nodes
        return [
            dataclasses.replace(
                d,
                query=int(np.searchsorted(rows, d.query)) // self.step,
                match=int(np.searchsorted(rows, d.match)) // self.step,
            )
            for d in closures
        ]


def _write_plots(
    data: _PlotData, out_dir: Path, ground_truth: np.ndarray | None, world_segments: list | None
) -> None:
    from fusion_slam.eval import plots
    from fusion_slam.eval.report import read_closures
    from fusion_slam.io.tum import read_tum

    metrics_path = out_dir / "metrics.json"
    alignment = odometry_alignment = None
    if metrics_path.exists():
        metrics = json.loads(metrics_path.read_text())
        alignment, odometry_alignment = metrics.get("alignment"), metrics.get("odometry_alignment")
    odometry = read_tum(out_dir / ODOMETRY_FILE)
    plots.plot_trajectories(
        out_dir / "trajectory.png",
        data.estimate,
        odometry,
        ground_truth,
        alignment=alignment,
        odometry_alignment=odometry_alignment,
        world_segments=world_segments,
    )
    plots.plot_xy_yaw(
        out_dir / "xy_yaw.png", data.estimate, ground_truth, odometry, alignment, odometry_alignment
    )
    plots.plot_obstacle_map(
        out_dir / "obstacle_map.png",
        data.map_xy,
        data.estimate,
        world_segments,
        alignment=alignment,
    )
    logged = read_closures(out_dir / CLOSURES_FILE)
    revisits = None
    if ground_truth is not None and ground_truth.size:
        node_t_us = data.estimate["t_us"]
        plots.plot_trajectory_error(
            out_dir / "trajectory_error.png", data.estimate, ground_truth, alignment, world_segments
        )
        plots.plot_errors_over_time(
            out_dir / "error_over_time.png", data.estimate, ground_truth, alignment
        )
        curve = plots.closure_pr_curve(logged, ground_truth, node_t_us)
        plots.plot_closure_pr(out_dir / "loop_closure_pr.png", curve)
        row_t_us = node_t_us[data.code_nodes[:: data.step]]  # node time of each similarity row
        revisits = plots.revisit_pairs(row_t_us, ground_truth)
    closures = data.closures_as_rows(logged)
    plots.plot_similarity_matrix(
        out_dir / "similarity.png", data.similarity, closures, revisits=revisits
    )


def similarity_for_plot(slam: Slam, max_nodes: int = MAX_SIMILARITY_NODES) -> tuple:
    """(float32 similarity matrix of every ``step``-th node's code, ``step``): bounded in size
    however long the flight (a 10 Hz RatSLAM run makes 18,000 nodes in 30 minutes)."""
    step = max(1, -(-len(slam.proposer) // max_nodes))
    return slam.proposer.similarity_matrix(step), step
