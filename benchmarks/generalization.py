"""Generalisation of the default config beyond the warehouse presets (issue 18, item 4).

    .venv/bin/python benchmarks/generalization.py [--set tuning|eval|both] [--quick]
        [--backend gtsam|ratslam|both] [--patterns P,...] [--seeds S,...] [--jobs N]
        [--real-bag] [--json]

Flights: every world of the simulator (warehouse, office, hall, garage) x three flight patterns
(loop and figure-eight twice round, a random walk that returns to its start) x seeds, in two
sets: the *tuning* set (seeds 0-1), on which defaults may be chosen, and the *evaluation* set
(seeds 2-4), on which none may be. :data:`FLIGHTS` is the one table of both (world, pattern,
seed, duration, laps); ``from generalization import flights`` gives other scripts the same
flights (importing this module has no side effects). Durations: the whole route, capped at
``duration_s`` (loop and figure-eight 240 s: 2 laps, 215-240 s in every world; random walk
300 s: 170-316 s routes, the longest cut before their return); every flight revisits its lanes
after 100-120 s. ``--quick``: one 140 s flight per world and set (the loop flown twice, cut
after the start of its second lap: ~20-35 s of revisits), seed 0 (tuning) or 2 (eval).
``--patterns`` / ``--seeds`` run a part of the table.
Sequences are simulated once into .benchmarks/ (keyed by world, pattern, seed, duration, laps
and a hash of the simulator's source and config).

Per run (``run`` with the default config, no per-world settings; the fusion modality, or with
``--modality radar`` the radar-only SLAM on sequences of only radar, IMU and ground truth,
which skip the camera's rendering: the same radar and gyro data at a fraction of the cost):

- ``mae_l_m`` / ``mae_m_m``: MAE of the SLAM estimate (m, :mod:`fusion_slam.eval.metrics`),
  ``odometry_mae_l_m`` the odometry's, ``ratio`` = ``mae_l_m / odometry_mae_l_m``;
- ``loop_closure_recall``: share of ground-truth revisit keyframes (an earlier keyframe at
  least 10 s older within 1 m and 30 degrees: :func:`fusion_slam.eval.closures.
  ground_truth_revisits`) joined to an old place by a true accepted closure or a true place
  re-use (its registered offset within 1 m of the ground truth's). The keyframes are the
  graph's nodes and the keyframes that re-used a place (those add no node);
- ``loop_closures_false`` (accepted closures whose two ground-truth positions are more than
  1 m apart) and ``place_reuse_false`` (re-uses whose offset is off by more than 1 m);
- ``realtime_factor``: the pipeline's own (flight seconds per wall second).

Per set and back-end: the median and worst (largest) ratio, the median recall and the sum of
false closures and false re-uses (``eval_median_ratio``, ``eval_worst_ratio``,
``eval_median_recall``, ``eval_false_closures``, the same with ``tuning_``; with both back-ends
the RatSLAM figures carry a ``ratslam_`` prefix, e.g. ``ratslam_eval_median_ratio``, and a
RatSLAM-vs-GTSAM table over the evaluation set is printed). The unprefixed keys are GTSAM's
(RatSLAM's when only it ran).

``--real-bag``: ``convert`` the TI radar bag of ../shared/data/radar (a hand-held loop of
23.5 m that ends where it started) and ``run --modality radar`` with both back-ends; prints the
end-to-start distance of the SLAM trajectory and of the odometry (issue target: <= 0.2 m).

The real-time factors are the pipeline's on whatever else the machine runs: on a shared,
loaded machine they are pessimistic.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CACHE, SHARED_DATA, _simulator_hash, emit_json, print_table  # noqa: E402

WORLDS = ("warehouse", "office", "hall", "garage")
PATTERNS = ("loop", "figure-eight", "random-walk")
SETS = {"tuning": (0, 1), "eval": (2, 3, 4)}
DURATION_S = {"loop": 240.0, "figure-eight": 240.0, "random-walk": 300.0}
QUICK_DURATION_S = 140.0
QUICK_SEED = {"tuning": 0, "eval": 2}
BACKENDS = ("gtsam", "ratslam")
MODALITY = "fusion"
CLOSURE_DISTANCE_M = 1.0  # as the run's metrics: a closure / re-use is true within 1 m
REVISIT_MAX_YAW_DEG = 30.0
REVISIT_MIN_GAP_S = 10.0
BAG = SHARED_DATA / "radar" / "ti_mmwave_rio_demo.bag"
CALIB = SHARED_DATA / "radar" / "ti_mmwave_rio_calib.yaml"
BAG_TARGET_M = 0.2
# Flight.name: world_pattern_s<seed>_<duration>s, e.g. office_loop_s0_140s
FLIGHT_NAME = re.compile(r"([a-z]+)_([a-z-]+)_s(\d+)_(\d+(?:\.\d+)?)s")


@dataclass(frozen=True)
class Flight:
    """One simulated flight: ``world`` x ``pattern`` at ``seed``, at most ``duration_s``
    seconds (the whole route when it is shorter), ``laps`` times round (loop, figure-eight)."""

    set_name: str
    world: str
    pattern: str
    seed: int
    duration_s: float
    laps: int = 2

    @property
    def name(self) -> str:
        return f"{self.world}_{self.pattern}_s{self.seed}_{self.duration_s:g}s"

    @classmethod
    def from_name(cls, name: str) -> Flight | None:
        """The flight :attr:`name` names (its set from its seed; ``laps`` the default), None
        when ``name`` does not have that form; ValueError for an unknown world or pattern."""
        match = FLIGHT_NAME.fullmatch(name)
        if match is None:
            return None
        world, pattern, seed, duration = match.groups()
        if world not in WORLDS or pattern not in PATTERNS:
            raise ValueError(
                f"unknown flight {name!r}: worlds {', '.join(WORLDS)}; patterns {', '.join(PATTERNS)}"
            )
        set_name = next((k for k, seeds in SETS.items() if int(seed) in seeds), "other")
        return cls(set_name, world, pattern, int(seed), float(duration))


# the one table of both sets (full mode): world x pattern x seed, tuning seeds 0-1, eval 2-4
FLIGHTS: tuple[Flight, ...] = tuple(
    Flight(set_name, world, pattern, seed, DURATION_S[pattern])
    for set_name, seeds in SETS.items()
    for world in WORLDS
    for pattern in PATTERNS
    for seed in seeds
)
# --quick: one flight per world and set, the loop cut 20-35 s into its second lap
QUICK_FLIGHTS: tuple[Flight, ...] = tuple(
    Flight(set_name, world, "loop", QUICK_SEED[set_name], QUICK_DURATION_S)
    for set_name in SETS
    for world in WORLDS
)


def flights(
    set_name: str,
    quick: bool = False,
    patterns: tuple[str, ...] | None = None,
    seeds: tuple[int, ...] | None = None,
) -> list[Flight]:
    """The flights of ``set_name`` (``tuning``, ``eval`` or ``both``), ``quick`` or full, only
    those of ``patterns`` / ``seeds`` when given (a part of the table)."""
    if set_name not in (*SETS, "both"):
        raise ValueError(f"set must be tuning, eval or both, got {set_name!r}")
    table = QUICK_FLIGHTS if quick else FLIGHTS
    return [
        f
        for f in table
        if (set_name == "both" or f.set_name == set_name)
        and (patterns is None or f.pattern in patterns)
        and (seeds is None or f.seed in seeds)
    ]


# -- sequences -------------------------------------------------------------------------------------
def sim_config(flight: Flight):
    """The simulator config of ``flight`` (``world_config`` with its laps)."""
    from fusion_slam.sim.config import world_config

    config = world_config(flight.world, flight.pattern, seed=flight.seed)
    config = dataclasses.replace(config, duration_s=flight.duration_s)
    return dataclasses.replace(
        config, trajectory=dataclasses.replace(config.trajectory, laps=flight.laps)
    )


def flight_sequence(flight: Flight, modality: str = "fusion") -> Path:
    """Simulate ``flight`` once into .benchmarks/ and reuse it; ``modality="radar"`` writes
    only its radar, IMU and ground truth (no rendering: the same data, a fraction of the
    cost), which the radar modality needs."""
    from fusion_slam.sim.simulate import simulate_sequence

    config = sim_config(flight)
    kind = "radar_" if modality == "radar" else ""
    path = CACHE / (
        f"gen_{kind}{flight.world}_{flight.pattern}_seed{flight.seed}_{flight.duration_s:g}s_"
        f"{flight.laps}laps_{_simulator_hash(config)}.h5"
    )
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        if modality == "radar":
            write_radar_sequence(config, path)
        else:
            simulate_sequence(config, path)
    return path


def write_radar_sequence(config, path: Path) -> Path:
    """Radar, IMU and ground truth of ``config`` (``simulate_radar_imu``) as a sequence file
    with the world's segments (for the obstacle map's error), written through a temporary
    file."""
    from fusion_slam.io.sequence import SequenceWriter
    from fusion_slam.sim.simulate import simulate_radar_imu
    from fusion_slam.types import SequenceMeta

    streams = simulate_radar_imu(config)
    world = streams.scene.world
    meta = SequenceMeta(
        name=f"sim_{config.preset}",
        source="fusion_slam.sim (radar, IMU, ground truth)",
        radar_to_body=streams.radar_to_body,
        extra={
            "preset": config.preset,
            "simulator": config.as_dict(),
            "world_segments_m": world.segment_list(),
            "world_bounds_m": list(world.bounds_m),
            "imu_truth": streams.imu_truth,
            "radar_truth": streams.radar_truth,
        },
    )
    tmp = path.with_name(f".{path.stem}.tmp.h5")
    gt = streams.ground_truth
    with SequenceWriter(tmp, meta) as writer:
        writer.append_ground_truth(gt["t_us"], gt["x_m"], gt["y_m"], gt["yaw_rad"])
        writer.append_imu(streams.imu_t_us, streams.gyro_rad_s, streams.accel_m_s2)
        for t_us, detections in streams.radar_frames:
            writer.append_radar_frame(t_us, detections)
    tmp.replace(path)
    return path


# -- measurement -----------------------------------------------------------------------------------
def recall_with_reuse(run_dir: Path) -> dict:
    """Loop-closure recall counting place re-uses (see the module docstring), from a run
    folder's trajectory.tum, loop_closures.csv, place_reuse.csv and ground_truth.tum."""
    from fusion_slam.eval.align import interpolate_poses, positions
    from fusion_slam.eval.closures import closure_table, ground_truth_revisits, gt_offset_xy
    from fusion_slam.eval.report import read_closures, read_place_reuses, read_trajectory

    gt = read_trajectory(run_dir / "ground_truth.tum")
    nodes_t = read_trajectory(run_dir / "trajectory.tum")["t_us"]
    reuse_path = run_dir / "place_reuse.csv"
    reuses = read_place_reuses(reuse_path) if reuse_path.exists() else None
    reuse_t = np.zeros(0, np.int64) if reuses is None else reuses["t_us"].astype(np.int64)
    keys_t = np.unique(np.concatenate([nodes_t.astype(np.int64), reuse_t]))
    keys_t = keys_t[(keys_t >= gt["t_us"][0]) & (keys_t <= gt["t_us"][-1])]
    revisit = ground_truth_revisits(
        keys_t, gt, CLOSURE_DISTANCE_M, REVISIT_MAX_YAW_DEG, REVISIT_MIN_GAP_S
    )
    joined_t = []
    table = closure_table(read_closures(run_dir / "loop_closures.csv"))
    acc = table[table["accepted"] & ~table["heading_only"]]
    if acc.size:
        q = positions(interpolate_poses(gt, acc["query_t_us"]))
        m = positions(interpolate_poses(gt, acc["match_t_us"]))
        true = np.hypot(*(q - m).T) <= CLOSURE_DISTANCE_M
        joined_t.append(np.maximum(acc["query_t_us"], acc["match_t_us"])[true])
    n_reuse_true = 0
    if reuses is not None and reuses.size:
        gt_x, gt_y = gt_offset_xy(gt, reuses["place_t_us"], reuses["t_us"])
        err = np.hypot(reuses["dx_m"] - gt_x, reuses["dy_m"] - gt_y)
        good = err <= CLOSURE_DISTANCE_M
        n_reuse_true = int(np.count_nonzero(good))
        joined_t.append(reuses["t_us"][good])
    found = np.zeros(keys_t.size, dtype=bool)
    later = np.concatenate(joined_t).astype(np.int64) if joined_t else np.zeros(0, np.int64)
    if later.size and keys_t.size:
        k = np.clip(np.searchsorted(keys_t, later), 0, keys_t.size - 1)
        k_prev = np.clip(k - 1, 0, keys_t.size - 1)
        k = np.where(np.abs(keys_t[k_prev] - later) < np.abs(keys_t[k] - later), k_prev, k)
        found[k] = True
    n_rev = int(np.count_nonzero(revisit))
    return {
        "gt_revisit_keyframes": n_rev,
        "revisits_joined": int(np.count_nonzero(found & revisit)),
        "place_reuse_true": n_reuse_true,
        "loop_closure_recall": float(np.count_nonzero(found & revisit) / n_rev) if n_rev else None,
    }


def run_row(metrics: dict, run_dir: Path, realtime_factor: float) -> dict:
    """The benchmark's figures of one finished run folder (``metrics``: its metrics.json)."""
    mae, odo = metrics.get("mae_l_m"), metrics.get("odometry_mae_l_m")
    ratio = mae / odo if isinstance(mae, int | float) and odo else None
    row = {
        "mae_l_m": mae,
        "mae_m_m": metrics.get("mae_m_m"),
        "odometry_mae_l_m": odo,
        "ratio": ratio,
        "loop_closures_accepted": metrics.get("loop_closures_accepted"),
        "loop_closures_false": int(metrics.get("loop_closures_false") or 0),
        "place_reuse_false": int(metrics.get("place_reuse_false") or 0),
        "keyframes_reused": metrics.get("keyframes_reused"),
        "realtime_factor": realtime_factor,
    }
    row.update(recall_with_reuse(run_dir))
    return row


def measure_flight(
    flight: Flight,
    backends: tuple[str, ...],
    out_root: str | None,
    modality: str = MODALITY,
    config_path: str | None = None,
) -> list[dict]:
    """Simulate (or reuse) ``flight`` and run it with every back-end (in a worker process);
    the run folders go under ``out_root`` (kept) or a temporary folder. ``config_path``: a YAML
    config instead of the defaults (for comparisons on the tuning set)."""
    from fusion_slam.config import load_config
    from fusion_slam.pipeline import run_sequence

    started = time.perf_counter()
    sequence = flight_sequence(flight, modality)
    sim_wall_s = time.perf_counter() - started
    rows = []
    with tempfile.TemporaryDirectory(prefix="gen_") as tmp:
        root = Path(out_root) if out_root else Path(tmp)
        for backend in backends:
            config = dataclasses.replace(
                load_config(config_path), modality=modality, backend=backend
            )
            run_dir = root / f"{flight.name}_{backend}"
            result = run_sequence(sequence, run_dir, config, plots=False, overwrite=True)
            row = {
                "world": flight.world,
                "pattern": flight.pattern,
                "seed": flight.seed,
                "set": flight.set_name,
                "backend": backend,
                "modality": modality,
                "duration_s": result.sequence_duration_s,
                "sim_wall_s": sim_wall_s,
            }
            row.update(run_row(result.metrics or {}, run_dir, result.realtime_factor))
            rows.append(row)
    return rows


# -- summaries -------------------------------------------------------------------------------------
def _finite(values) -> list[float]:
    return [float(v) for v in values if isinstance(v, int | float) and math.isfinite(v)]


def summarise(rows: list[dict], prefix: str) -> dict:
    """Median / worst ratio, median recall, false closures + re-uses of ``rows``, keys
    prefixed ``prefix`` (e.g. ``eval_``)."""
    ratios = _finite(r["ratio"] for r in rows)
    recalls = _finite(r["loop_closure_recall"] for r in rows)
    return {
        f"{prefix}runs": len(rows),
        f"{prefix}median_ratio": float(np.median(ratios)) if ratios else None,
        f"{prefix}worst_ratio": max(ratios) if ratios else None,
        f"{prefix}median_recall": float(np.median(recalls)) if recalls else None,
        f"{prefix}false_closures": sum(
            r["loop_closures_false"] + r["place_reuse_false"] for r in rows
        ),
        f"{prefix}min_realtime_factor": min(
            _finite(r["realtime_factor"] for r in rows), default=None
        ),
    }


def summary_keys(rows: list[dict], backends: tuple[str, ...]) -> dict:
    """The JSON summary: per set (``tuning_`` / ``eval_``), unprefixed for the main back-end
    (GTSAM when it ran), ``ratslam_`` prefixed for RatSLAM beside it."""
    out: dict = {}
    main_backend = "gtsam" if "gtsam" in backends else backends[0]
    for backend in backends:
        lead = "" if backend == main_backend else f"{backend}_"
        for set_name in SETS:
            sel = [r for r in rows if r["backend"] == backend and r["set"] == set_name]
            if sel:
                out.update(summarise(sel, f"{lead}{set_name}_"))
    return out


RUN_HEADER = ["world", "pattern", "seed", "backend", "MAE_L", "MAE_M", "odo MAE_L", "ratio",
              "recall", "revisits", "false cl.", "false re-use", "RTF"]  # fmt: skip


def run_cells(r: dict) -> list:
    return [r["world"], r["pattern"], r["seed"], r["backend"], r["mae_l_m"], r["mae_m_m"],
            r["odometry_mae_l_m"], r["ratio"], r["loop_closure_recall"],
            r["gt_revisit_keyframes"], r["loop_closures_false"], r["place_reuse_false"],
            r["realtime_factor"]]  # fmt: skip


def comparison_rows(rows: list[dict]) -> list[list]:
    """RatSLAM vs GTSAM on the same evaluation flights: ratio, recall, false, per flight and
    the medians."""
    out = []
    key = lambda r: (r["world"], r["pattern"], r["seed"])  # noqa: E731
    by = {(key(r), r["backend"]): r for r in rows if r["set"] == "eval"}
    flights_seen = list(dict.fromkeys(key(r) for r in rows if r["set"] == "eval"))
    for k in flights_seen:
        g, rs = by.get((k, "gtsam")), by.get((k, "ratslam"))
        if g is None or rs is None:
            continue
        out.append([*k, g["ratio"], rs["ratio"], g["loop_closure_recall"],
                    rs["loop_closure_recall"], g["loop_closures_false"] + g["place_reuse_false"],
                    rs["loop_closures_false"] + rs["place_reuse_false"]])  # fmt: skip
    if out:
        med = [float(np.median(_finite(c))) if _finite(c) else None for c in list(zip(*out))[3:7]]
        out.append(
            ["median", "(false:", "sum)", *med, sum(r[7] for r in out), sum(r[8] for r in out)]
        )
    return out


# -- the real bag ----------------------------------------------------------------------------------
def _cli(*args: str) -> str:
    """Run the fusion-slam CLI in a child process; its stdout."""
    code = "import sys; from fusion_slam.cli import main; sys.exit(main())"
    done = subprocess.run([sys.executable, "-c", code, *args], check=True, capture_output=True)
    return done.stdout.decode()


def end_to_start_m(path: Path) -> float:
    """Distance (m) between the first and the last pose of a TUM trajectory."""
    from fusion_slam.eval.report import read_trajectory

    poses = read_trajectory(path)
    return float(math.hypot(poses["x_m"][-1] - poses["x_m"][0], poses["y_m"][-1] - poses["y_m"][0]))


def real_bag(config_path: str | None = None) -> list[dict]:
    """``convert`` the TI bag (cached) and ``run --modality radar`` with both back-ends
    (``config_path``: a YAML config instead of the defaults)."""
    from fusion_slam.eval.report import read_closures, read_place_reuses

    sequence = CACHE / "ti_mmwave_rio_demo.h5"
    if not sequence.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        _cli("convert", str(BAG), "--out", str(sequence), "--extrinsics", str(CALIB))
    rows = []
    with tempfile.TemporaryDirectory(prefix="gen_bag_") as tmp:
        for backend in BACKENDS:
            out = Path(tmp) / backend
            extra = ["--config", str(config_path)] if config_path else []
            summary = json.loads(
                _cli("run", str(sequence), "--out", str(out), "--modality", "radar",
                     "--backend", backend, "--no-plots", "--json", *extra
                     ).strip().splitlines()[-1]
            )  # fmt: skip
            # no ground truth, so no metrics.json: the closures and re-uses from their files
            closures = read_closures(out / "loop_closures.csv")
            reuse_path = out / "place_reuse.csv"  # RatSLAM re-uses no keyframes: no file
            reuses = read_place_reuses(reuse_path) if reuse_path.exists() else None
            rows.append(
                {
                    "backend": backend,
                    "end_to_start_m": end_to_start_m(out / "trajectory.tum"),
                    "odometry_end_to_start_m": end_to_start_m(out / "trajectory_odometry.tum"),
                    "loop_closures_proposed": len(closures),
                    "loop_closures_accepted": sum(c.accepted for c in closures),
                    "keyframes_reused": (
                        0 if reuses is None else int(np.count_nonzero(reuses["new_place"] == 0))
                    ),
                    "realtime_factor": summary.get("realtime_factor"),
                }
            )
    return rows


# -- main ------------------------------------------------------------------------------------------
def run_flights(
    selected: list[Flight],
    backends: tuple[str, ...],
    jobs: int,
    out_root: str | None,
    modality: str = MODALITY,
    config_path: str | None = None,
) -> list[dict]:
    """Every flight with every back-end, ``jobs`` processes; rows in table order."""
    results: dict[int, list[dict]] = {}
    if jobs <= 1:
        for i, f in enumerate(selected):
            results[i] = measure_flight(f, backends, out_root, modality, config_path)
            _progress(f, results[i])
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(measure_flight, f, backends, out_root, modality, config_path): i
                       for i, f in enumerate(selected)}  # fmt: skip
            for future in as_completed(futures):
                i = futures[future]
                results[i] = future.result()
                _progress(selected[i], results[i])
    return [r for i in range(len(selected)) for r in results[i]]


def _progress(flight: Flight, rows: list[dict]) -> None:
    """One line per finished flight on stderr: its rows as JSON (partial results survive)."""
    print(f"  done {flight.name}: {json.dumps(rows, default=float)}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--set", choices=("tuning", "eval", "both"), default="both")
    parser.add_argument("--quick", action="store_true", help="one 140 s flight per world and set")
    parser.add_argument("--backend", choices=("gtsam", "ratslam", "both"), default="gtsam")
    parser.add_argument(
        "--modality",
        choices=("fusion", "radar"),
        default=MODALITY,
        help="fusion (default, the issue's targets) or radar (radar-only sequences: no rendering)",
    )
    parser.add_argument(
        "--patterns", default=None, help=f"only these, comma-separated ({', '.join(PATTERNS)})"
    )
    parser.add_argument("--seeds", default=None, help="only these seeds, comma-separated")
    parser.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--out", default=None, help="keep the run folders here")
    parser.add_argument("--real-bag", action="store_true", help="also the TI radar bag's loop")
    parser.add_argument("--no-flights", action="store_true", help="only --real-bag")
    parser.add_argument("--json", action="store_true", help="one JSON object last")
    parser.add_argument(
        "--config", default=None, help="a YAML config instead of the defaults (tuning set only)"
    )
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    patterns = tuple(args.patterns.split(",")) if args.patterns else None
    if patterns and not set(patterns) <= set(PATTERNS):
        parser.error(f"--patterns must be among {', '.join(PATTERNS)}, got {args.patterns}")
    try:
        seeds = tuple(int(v) for v in args.seeds.split(",")) if args.seeds else None
    except ValueError:
        parser.error(f"--seeds must be integers, got {args.seeds}")
    backends = BACKENDS if args.backend == "both" else (args.backend,)
    figures: dict = {
        "quick": args.quick,
        "set": args.set,
        "modality": args.modality,
        "backends": list(backends),
        "config": args.config or "defaults",
    }
    if args.config:
        from fusion_slam.config import ConfigError, load_config

        try:
            load_config(args.config)
        except (ConfigError, OSError) as exc:
            parser.error(f"--config {args.config}: {exc}")
    rows: list[dict] = []
    if not args.no_flights:
        selected = flights(args.set, args.quick, patterns, seeds)
        if not selected:
            parser.error("no flight of the table matches --set / --patterns / --seeds")
        started = time.perf_counter()
        rows = run_flights(selected, backends, args.jobs, args.out, args.modality, args.config)
        figures["wall_s"] = time.perf_counter() - started
        print_table(
            f"Generalisation runs ({args.modality}, "
            f"{'config ' + args.config if args.config else 'default config'}"
            f"{', quick' if args.quick else ''})",
            RUN_HEADER,
            [run_cells(r) for r in rows],
        )
        summary = summary_keys(rows, backends)
        print_table(
            "Per set and back-end",
            ["key", "value"],
            [[k, "-" if v is None else v] for k, v in summary.items()],
        )
        comparison = comparison_rows(rows)
        if comparison:
            print_table(
                "RatSLAM vs GTSAM over the evaluation set (ratio = MAE_L / odometry MAE_L)",
                [
                    "world",
                    "pattern",
                    "seed",
                    "ratio gtsam",
                    "ratio ratslam",
                    "recall gtsam",
                    "recall ratslam",
                    "false gtsam",
                    "false ratslam",
                ],  # fmt: skip
                comparison,
            )
        figures["runs"] = rows
        figures.update(summary)
    if args.real_bag:
        bag = real_bag(args.config)
        print_table(
            f"TI radar bag (hand-held loop, ends at its start; target <= {BAG_TARGET_M} m)",
            [
                "backend",
                "end-to-start (m)",
                "odometry end-to-start (m)",
                "proposed",
                "accepted",
                "re-used",
                "RTF",
            ],
            [
                [
                    b["backend"],
                    b["end_to_start_m"],
                    b["odometry_end_to_start_m"],
                    b["loop_closures_proposed"],
                    b["loop_closures_accepted"],
                    b["keyframes_reused"],
                    b["realtime_factor"],
                ]
                for b in bag
            ],
        )
        figures["real_bag"] = bag
    if args.json:
        emit_json(figures)


if __name__ == "__main__":
    main()
