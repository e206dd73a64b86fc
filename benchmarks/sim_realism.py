"""How realistic is the warehouse simulator? Its figures next to the real recordings'.

    .venv/bin/python benchmarks/sim_realism.py [--json] [--duration S] [--seed N]

Simulates seq1 (the whole flight, or its first S seconds) into a temporary file, timing it (the
numba kernels are compiled or loaded from the cache by a short warm-up run first), and converts
the real files in ../shared/data with ``fusion_slam.io.convert`` (the ``fusion-slam convert``
code path): the TI mmWave bag (radar: ROS frame -> TI frame, rio calibration as radar_to_body),
the DVXplorer AEDAT4 sample and the Event Camera Dataset slices (DAVIS240C, 240x180).

Figures, side by side:

- radar detections per scan (min / median / max) and median range of a detection;
- RANSAC ego-velocity fit per frame (``fusion_slam.graph.radar_velocity``, 3D fit, 0.15 m/s
  threshold, the same settings for both) over the frames where the sensor moves faster than
  0.2 m/s (at rest every Doppler is quantised to 0 and the fit is trivially perfect): mean and
  median inlier ratio, median Doppler residual RMS;
- events per pixel per second (events / (width x height) / duration) for the simulator and for
  each real event file;
- radar-gyro odometry drift (:class:`fusion_slam.graph.ekf.RadarGyroEkf`, default settings, RANSAC
  3D and 2D ego-velocity): how far the dense odometry ends from its start over its path length, on
  the bag (a closed hand-held loop, no ground truth) and on simulated seq1 (a closed loop flown
  twice); for the simulator also the end-point error against the ground truth (start-anchored)
  over the ground-truth path length and the odometry-only MAE_L, on the simulated seq1 and on
  ``--drift-seeds`` more seeds (radar and IMU only, the same streams as a full run). The same
  figures with the gyro bias at the start removed (bag: the EKF's 1 s static initialisation;
  simulator: the true bias at t = 0 from the metadata) separate the turn-on bias from the rest;
- simulation speed: real-time factor (simulated seconds per wall-clock second);
- per world x pattern (``--world-duration`` seconds of radar + IMU, seed ``--seed``; the
  warehouse both with today's radar / gyro and with ``--realism``'s environment returns and MEMS
  gyro; the room is built around ../shared/data/trajectories/poster_6dof_handheld.csv): median /
  p10 / min / max detections per scan, share of scans with < 5 detections, the per-scan share
  of *level* detections (elevation within +-10 degrees of the radar's boresight: objects near the
  sensor's height rather than the floor or the ceiling; p10 / median / p90), median range, RANSAC
  inlier ratio and Doppler residual, the odometry's end error over its path and its heading error
  after 40 s (or at the end of a shorter flight). ``--worlds-only`` prints just that table (and
  the bag's radar figures); ``--no-worlds`` skips it;
- the gyro: heading error after 40 s of the radar-gyro odometry over ``--heading-seeds`` seeds
  of each world's loop (median, 90th percentile of its magnitude; the end error over the path
  too), the warehouse with today's gyro and with the MEMS model.

With ``--json`` the last line is one JSON object of these figures (the per-world rows under
``worlds``).
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import SHARED_DATA, emit_json, print_table  # noqa: E402

BAG = SHARED_DATA / "radar" / "ti_mmwave_rio_demo.bag"
CALIB = SHARED_DATA / "radar" / "ti_mmwave_rio_calib.yaml"
AEDAT = SHARED_DATA / "events" / "dvxplorer_sample.aedat4"
ECD_DIR = SHARED_DATA / "events" / "ecd"
ROOM_TRAJECTORY = SHARED_DATA / "trajectories" / "poster_6dof_handheld.csv"
MOVING_M_S = 0.2
HEADING_AT_S = 40.0


LEVEL_DEG = 10.0  # "level" detections: elevation within +-this of the radar's boresight


def level_shares(frames: list[np.ndarray]) -> np.ndarray:
    """Per scan with detections, the share of its detections within +-:data:`LEVEL_DEG` of the
    radar's boresight in elevation (radar frame): returns of objects near the sensor's height,
    not of the floor or the ceiling."""
    out = []
    for d in frames:
        if d.size:
            r = np.sqrt(d["x_m"] ** 2 + d["y_m"] ** 2 + d["z_m"] ** 2)
            el_deg = np.degrees(np.arcsin(d["z_m"] / np.maximum(r, 1e-9)))
            out.append(float(np.mean(np.abs(el_deg) < LEVEL_DEG)))
    return np.array(out)


def radar_figures(frames: list[np.ndarray], radar_to_body: np.ndarray) -> dict:
    """Detections per scan, the share of level ones, median range, RANSAC inlier ratio and
    residual over frames."""
    from fusion_slam.config import OdometryConfig
    from fusion_slam.graph.radar_velocity import RadarVelocityEstimator

    odometry = OdometryConfig(velocity_fit_3d=True, ransac_iterations=100)
    est = RadarVelocityEstimator.from_config(odometry, radar_to_body)
    counts = np.array([d.size for d in frames])
    ranges = np.concatenate(
        [np.sqrt(d["x_m"] ** 2 + d["y_m"] ** 2 + d["z_m"] ** 2) for d in frames if d.size]
    )
    fits = [m for m in (est(d) for d in frames) if m is not None]
    # a still sensor sees every Doppler quantised to 0: judge the fit on moving frames only
    fits = [m for m in fits if np.linalg.norm(m.velocity_radar_m_s) > MOVING_M_S]
    level = level_shares(frames)
    return {
        "frames": int(counts.size),
        "det_min": int(counts.min()),
        "det_p10": float(np.percentile(counts, 10)),
        "det_below_5": float(np.mean(counts < 5)),
        "det_median": float(np.median(counts)),
        "det_max": int(counts.max()),
        "range_median_m": float(np.median(ranges)),
        "level_share_median": float(np.median(level)),
        "level_share_p10": float(np.percentile(level, 10)),
        "level_share_p90": float(np.percentile(level, 90)),
        "fitted_frames": len(fits),
        "inlier_ratio": float(np.mean([m.inlier_ratio for m in fits])),
        "inlier_ratio_median": float(np.median([m.inlier_ratio for m in fits])),
        "residual_m_s": float(np.median([m.residual_rms_m_s for m in fits])),
    }


def sequence_figures(path: Path) -> tuple[dict, float]:
    """Radar figures and events per pixel per second of a sequence file."""
    from fusion_slam.io.sequence import SequenceReader

    with SequenceReader(path) as r:
        s = r.summary()
        frames = [f.detections for f in r.iter_radar_frames()]
        radar = radar_figures(frames, r.meta.radar_to_body) if frames else {}
    rate = s.n_events / (s.sensor_width * s.sensor_height) / s.duration_s if s.n_events else 0.0
    return radar, rate


ODOMETRY_FITS = {"RANSAC 3D": True, "RANSAC 2D (pipeline default)": False}


def odometry_config(fit_3d: bool, static_init_s: float = 0.0):
    """The EKF settings of the drift figures: defaults, RANSAC ego-velocity in 3D or 2D."""
    import dataclasses

    from fusion_slam.config import OdometryConfig

    base = OdometryConfig()
    return dataclasses.replace(
        base, velocity_estimator="ransac", velocity_fit_3d=fit_3d, static_init_s=static_init_s
    )


def run_odometry(streams: dict, config, initial_bias_rad_s: float | None = None) -> np.ndarray:
    """Dense EKF odometry (POSE2 array, one pose per radar frame) over ``streams`` (radar
    ``frames`` [(t_us, detections)], ``gyro_t_us``, ``gyro_z``, ``radar_to_body``)."""
    from fusion_slam.graph.ekf import IBIAS, RadarGyroEkf
    from fusion_slam.types import POSE2_DTYPE

    ekf = RadarGyroEkf(config, streams["radar_to_body"])
    if initial_bias_rad_s is not None:
        ekf.x[IBIAS, 0] = initial_bias_rad_s
    gyro_t, gyro_z = streams["gyro_t_us"], streams["gyro_z"]
    out = np.zeros(len(streams["frames"]), dtype=POSE2_DTYPE)
    g0 = 0
    for k, (t_us, det) in enumerate(streams["frames"]):
        g1 = int(np.searchsorted(gyro_t, t_us, side="left"))
        if g1 > g0:
            ekf.predict_gyro(gyro_t[g0:g1], gyro_z[g0:g1])
            g0 = g1
        ekf.update_radar(t_us, det)
        out[k] = (t_us, *ekf.pose_xyyaw)
    return out


def drift_figures(poses: np.ndarray, ground_truth: np.ndarray | None = None) -> dict:
    """End-to-start distance over path length of the odometry ``poses``; with a ground truth
    also the end-point error (ground truth anchored at the odometry's start pose), the ground
    truth's path length and the odometry MAE_L (``fusion_slam.eval.metrics``)."""
    xy = np.stack([poses["x_m"], poses["y_m"]], axis=1)
    path = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    end_to_start = float(np.hypot(*(xy[-1] - xy[0])))
    out = {
        "path_m": path,
        "end_to_start_m": end_to_start,
        "end_to_start_pct": 100.0 * end_to_start / path,
        "end_yaw_deg": float(np.degrees(poses["yaw_rad"][-1])),
    }
    if ground_truth is not None and ground_truth.size:
        from fusion_slam.eval.metrics import trajectory_metrics

        t = poses["t_us"].astype(np.float64)
        gt_t = ground_truth["t_us"].astype(np.float64)
        gx, gy = (np.interp(t, gt_t, ground_truth[k]) for k in ("x_m", "y_m"))
        gyaw = np.interp(t, gt_t, np.unwrap(ground_truth["yaw_rad"]))
        c, s = np.cos(-gyaw[0]), np.sin(-gyaw[0])
        ox, oy = c * (gx - gx[0]) - s * (gy - gy[0]), s * (gx - gx[0]) + c * (gy - gy[0])
        err = np.hypot(xy[:, 0] - xy[0, 0] - ox, xy[:, 1] - xy[0, 1] - oy)
        gt_path = float(np.sum(np.hypot(np.diff(gx), np.diff(gy))))
        out.update(
            {
                "gt_path_m": gt_path,
                "gt_end_to_start_m": float(np.hypot(gx[-1] - gx[0], gy[-1] - gy[0])),
                "end_error_m": float(err[-1]),
                "end_error_pct": 100.0 * float(err[-1]) / gt_path,
                "max_error_m": float(err.max()),
                "mae_l_m": float(trajectory_metrics(poses, ground_truth)["mae_l_m"]),
            }
        )
    return out


def sequence_streams(path: Path) -> dict:
    """Radar frames, gyro z, extrinsic, ground truth and (simulator) gyro bias at t = 0."""
    from fusion_slam.io.sequence import SequenceReader

    with SequenceReader(path) as r:
        imu = r.read_imu()
        truth = r.meta.extra.get("imu_truth", {}).get("gyro_bias_rad_s")
        return {
            "frames": [(f.t_us, f.detections) for f in r.iter_radar_frames()],
            "gyro_t_us": np.asarray(imu.t_us, dtype=np.int64),
            "gyro_z": np.asarray(imu.gyro_rad_s[:, 2], dtype=np.float64),
            "radar_to_body": np.asarray(r.meta.radar_to_body, dtype=np.float64),
            "ground_truth": r.read_ground_truth(),
            "bias_z_rad_s": None if truth is None else float(truth[2]),
        }


def radar_imu_streams(seed: int, duration_s: float | None) -> dict:
    """The radar, gyro and ground-truth streams of simulated seq1 without the camera
    (:func:`fusion_slam.sim.simulate_radar_imu`: the same data as a full run's file)."""
    from fusion_slam.sim import preset_config, simulate_radar_imu

    run = simulate_radar_imu(preset_config("seq1", seed=seed, duration_s=duration_s))
    return {
        "frames": run.radar_frames,
        "gyro_t_us": run.imu_t_us,
        "gyro_z": run.gyro_rad_s[:, 2],
        "radar_to_body": run.radar_to_body,
        "ground_truth": run.ground_truth,
        "bias_z_rad_s": float(run.imu_truth["gyro_bias_rad_s"][2]),
    }


def odometry_figures(streams: dict) -> dict:
    """Drift figures per ego-velocity fit, raw and with the gyro bias at the start removed."""
    out = {}
    gt = streams.get("ground_truth")
    for name, fit_3d in ODOMETRY_FITS.items():
        raw = drift_figures(run_odometry(streams, odometry_config(fit_3d)), gt)
        if streams.get("bias_z_rad_s") is not None:  # simulator: the true bias at t = 0
            poses = run_odometry(streams, odometry_config(fit_3d), streams["bias_z_rad_s"])
        else:  # real bag: it starts at rest, the EKF's static initialisation finds the bias
            poses = run_odometry(streams, odometry_config(fit_3d, static_init_s=1.0))
        out[name] = {"raw": raw, "bias_removed": drift_figures(poses, gt)}
    return out


def simulate(seed: int, duration_s: float | None, tmp: Path) -> tuple[Path, float, float]:
    """Simulate seq1; return the file, simulated seconds and wall-clock seconds."""
    from fusion_slam.sim import preset_config, run_simulation

    run_simulation(preset_config("seq1", seed=seed, duration_s=0.5), tmp / "warmup.h5")
    path, stats = run_simulation(
        preset_config("seq1", seed=seed, duration_s=duration_s), tmp / "seq1.h5"
    )
    return path, stats.duration_s, stats.wall_time_s


def convert_real(tmp: Path) -> tuple[dict | None, dict[str, float], str, dict | None]:
    """Radar figures of the bag, events/pixel/s of each real event file, the bag's odometry."""
    from fusion_slam.io.convert import ConvertOptions, convert, read_radar_extrinsics

    radar, odometry = None, None
    if BAG.exists():
        opts = ConvertOptions()
        if CALIB.exists():
            ext = read_radar_extrinsics(CALIB)
            opts = ConvertOptions(
                radar_to_body=ext.radar_to_body, radar_frame_ms=ext.radar_frame_ms
            )
        convert(BAG, tmp / "bag.h5", options=opts)
        radar, _ = sequence_figures(tmp / "bag.h5")
        odometry = odometry_figures(sequence_streams(tmp / "bag.h5"))
    rates: dict[str, float] = {}
    if AEDAT.exists():
        convert(AEDAT, tmp / "aedat.h5")
        rates[AEDAT.name] = sequence_figures(tmp / "aedat.h5")[1]
    for txt in sorted(ECD_DIR.glob("*_events.txt")):
        out = tmp / f"{txt.stem}.h5"
        convert(txt, out, fmt="ecd", options=ConvertOptions(sensor_size=(240, 180)))
        rates[txt.name] = sequence_figures(out)[1]
    return radar, rates, "fusion_slam.io.convert", odometry


def heading_error_deg(poses: np.ndarray, ground_truth: np.ndarray, at_s: float) -> float:
    """Odometry heading change minus the ground truth's from the start to ``at_s`` (or the end),
    degrees."""
    t = poses["t_us"].astype(np.float64)
    k = min(int(np.searchsorted(t, t[0] + at_s * 1e6)), t.size - 1)
    gyaw = np.interp(t[: k + 1], ground_truth["t_us"], np.unwrap(ground_truth["yaw_rad"]))
    oyaw = np.unwrap(poses["yaw_rad"][: k + 1])
    return float(np.degrees((oyaw[-1] - oyaw[0]) - (gyaw[-1] - gyaw[0])))


def world_cases() -> list[tuple[str, str, bool | None]]:
    """(world, pattern, realism) of the per-world table: every world x pattern, the warehouse
    also with the environment returns and the MEMS gyro on, the room around the hand-held
    trajectory."""
    from fusion_slam.sim.config import PATTERNS

    cases = []
    for world in ("warehouse", "office", "hall", "garage"):
        for pattern in PATTERNS:
            cases.append((world, pattern, None))
            if world == "warehouse":
                cases.append((world, pattern, True))
    if ROOM_TRAJECTORY.exists():
        cases.append(("room", "file", None))
    return cases


def world_figures(world: str, pattern: str, realism, seed: int, duration_s: float) -> dict:
    """Radar and odometry figures of ``duration_s`` of one world x pattern (radar + IMU only)."""
    from fusion_slam.sim import simulate_radar_imu
    from fusion_slam.sim.config import world_config

    traj = ROOM_TRAJECTORY if world == "room" else None
    cfg = world_config(world, pattern, seed, duration_s, trajectory_file=traj, realism=realism)
    t0 = time.perf_counter()
    run = simulate_radar_imu(cfg)
    wall = time.perf_counter() - t0
    radar = radar_figures([d for _, d in run.radar_frames], run.radar_to_body)
    streams = {
        "frames": run.radar_frames,
        "gyro_t_us": run.imu_t_us,
        "gyro_z": run.gyro_rad_s[:, 2],
        "radar_to_body": run.radar_to_body,
    }
    poses = run_odometry(streams, odometry_config(False))
    drift = drift_figures(poses, run.ground_truth)
    return {
        "world": world,
        "pattern": pattern,
        "realism": bool(cfg.radar.environment_returns),
        "gyro_model": cfg.imu.gyro_model,
        "seed": seed,
        "duration_s": float(run.scene.duration_s),
        "radar": radar,
        "end_error_pct": drift["end_error_pct"],
        "heading_error_deg": heading_error_deg(poses, run.ground_truth, HEADING_AT_S),
        "gyro_bias_z_deg_s": float(np.degrees(run.imu_truth["gyro_bias_rad_s"][2])),
        "radar_imu_wall_s": wall,
    }


def heading_figures(seeds: int, duration_s: float = HEADING_AT_S + 1.0) -> list[dict]:
    """|Heading error| after 40 s and end error / path over seeds 0..seeds-1 of each world's loop
    (warehouse: today's gyro and the MEMS model)."""
    rows = []
    cases = [("warehouse", None), ("warehouse", True), ("office", None), ("hall", None)]
    for world, realism in [*cases, ("garage", None)]:
        figs = [world_figures(world, "loop", realism, s, duration_s) for s in range(seeds)]
        heading = np.abs([f["heading_error_deg"] for f in figs])
        rows.append(
            {
                "world": world,
                "gyro_model": figs[0]["gyro_model"],
                "seeds": seeds,
                "heading_abs_median_deg": float(np.median(heading)),
                "heading_abs_p90_deg": float(np.percentile(heading, 90)),
                "end_error_pct_median": float(np.median([f["end_error_pct"] for f in figs])),
                "bias_z_abs_median_deg_s": float(
                    np.median(np.abs([f["gyro_bias_z_deg_s"] for f in figs]))
                ),
            }
        )
    return rows


def print_heading_table(rows: list[dict]) -> None:
    table = [
        [
            r["world"],
            r["gyro_model"],
            r["heading_abs_median_deg"],
            r["heading_abs_p90_deg"],
            r["bias_z_abs_median_deg_s"],
            f"{r['end_error_pct_median']:.2f} %",
        ]
        for r in rows
    ]
    table.append(
        ["real TI bag", "ADIS16448", "~35 (issue 18)", "n/a", "n/a", "1.7-2.3 % (end-start)"]
    )
    n = rows[0]["seeds"] if rows else 0
    print_table(
        f"Gyro: radar-gyro odometry heading error after {HEADING_AT_S:.0f} s, loop, seeds 0-{n - 1}",
        ["world", "gyro", "|heading| median (deg)", "p90", "|bias z| median (deg/s)",
         "end err / path"],
        table,
    )  # fmt: skip


def print_world_table(rows: list[dict], real_radar: dict | None) -> None:
    """The per-world x pattern table, the bag's figures last."""
    table = []
    for r in rows:
        f = r["radar"]
        table.append(
            [
                r["world"] + (" +realism" if r["world"] == "warehouse" and r["realism"] else ""),
                r["pattern"],
                f"{f['det_median']:.0f}",
                f"{f['det_p10']:.0f}",
                f"{f['det_min']} / {f['det_max']}",
                f"{100 * f['det_below_5']:.1f} %",
                _level(f),
                f["range_median_m"],
                f["inlier_ratio"],
                f["residual_m_s"],
                f"{r['end_error_pct']:.2f} %",
                f"{r['heading_error_deg']:+.1f}",
            ]
        )
    if real_radar:
        f = real_radar
        table.append(
            ["real TI bag", "hand-held loop", f"{f['det_median']:.0f}", f"{f['det_p10']:.0f}",
             f"{f['det_min']} / {f['det_max']}", f"{100 * f['det_below_5']:.1f} %", _level(f),
             f["range_median_m"], f["inlier_ratio"], f["residual_m_s"], "n/a", "~35 (issue 18)"]
        )  # fmt: skip
    dur = rows[0]["duration_s"] if rows else 0.0
    print_table(
        f"Radar per world x pattern (first {dur:.0f} s, seed {rows[0]['seed'] if rows else 0};"
        f" radar-gyro EKF, RANSAC 2D; heading error after {HEADING_AT_S:.0f} s)",
        ["world", "pattern", "det median", "p10", "min / max", "< 5 det",
         f"level (+-{LEVEL_DEG:g} deg) p10 / median / p90", "range (m)", "inliers", "residual",
         "end err / path", "heading (deg)"],
        table,
    )  # fmt: skip


def _level(fig: dict) -> str:
    """The per-scan share of level detections: p10 / median / p90."""
    return " / ".join(f"{fig[f'level_share_{k}']:.2f}" for k in ("p10", "median", "p90"))


def _pct(fig: dict | None, key: str) -> str:
    return "n/a" if not fig or key not in fig else f"{fig[key]:.2f} %"


def _spread(values: list[float]) -> str:
    if not values:
        return "n/a"
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return f"{med:.2f} % (IQR {q1:.2f}-{q3:.2f}, mean {np.mean(values):.2f}, n={len(values)})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--duration", type=float, default=None, help="simulate the first S s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--drift-seeds",
        type=int,
        default=8,
        help="odometry drift also on seeds 0..N-1 (radar + IMU only; 0 = only --seed)",
    )
    parser.add_argument(
        "--world-duration", type=float, default=45.0, help="seconds per world x pattern run"
    )
    parser.add_argument("--worlds-only", action="store_true", help="only the per-world table")
    parser.add_argument("--no-worlds", action="store_true", help="skip the per-world table")
    parser.add_argument(
        "--heading-seeds", type=int, default=8, help="seeds of the gyro heading table (0 = off)"
    )
    args = parser.parse_args(argv)
    if args.duration is not None and args.duration <= 0:
        parser.error("--duration must be > 0")
    if args.drift_seeds < 0:
        parser.error("--drift-seeds must be >= 0")
    if args.world_duration <= 0:
        parser.error("--world-duration must be > 0")
    if args.heading_seeds < 0:
        parser.error("--heading-seeds must be >= 0")
    logging.basicConfig(level=logging.WARNING)
    worlds = []
    if not args.no_worlds:
        worlds = [
            world_figures(w, p, realism, args.seed, args.world_duration)
            for w, p, realism in world_cases()
        ]
    heading = heading_figures(args.heading_seeds) if args.heading_seeds > 0 else []
    if args.worlds_only:
        with tempfile.TemporaryDirectory() as tmp_dir:
            real_radar, *_ = convert_real(Path(tmp_dir))
        if worlds:
            print_world_table(worlds, real_radar)
        if heading:
            print_heading_table(heading)
        if args.json:
            emit_json({"worlds": worlds, "heading": heading, "real_radar": real_radar})
        return 0
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        t0 = time.perf_counter()
        path, sim_s, wall_s = simulate(args.seed, args.duration, tmp)
        sim_radar, sim_rate = sequence_figures(path)
        sim_odo = odometry_figures(sequence_streams(path))
        real_radar, real_rates, source, real_odo = convert_real(tmp)
        seeds_odo = {
            seed: odometry_figures(radar_imu_streams(seed, args.duration))
            for seed in range(args.drift_seeds)
        }
        elapsed = time.perf_counter() - t0

    def pick(fig: dict | None, key: str):
        return "n/a" if not fig else fig[key]

    rows = [
        [
            "radar detections / scan (min / median / max)",
            f"{sim_radar['det_min']} / {sim_radar['det_median']:.0f} / {sim_radar['det_max']}",
            "n/a"
            if not real_radar
            else f"{real_radar['det_min']} / {real_radar['det_median']:.0f} / {real_radar['det_max']}",
        ],
        ["radar median range (m)", sim_radar["range_median_m"], pick(real_radar, "range_median_m")],
        ["RANSAC inlier ratio (mean)", sim_radar["inlier_ratio"], pick(real_radar, "inlier_ratio")],
        [
            "RANSAC inlier ratio (median)",
            sim_radar["inlier_ratio_median"],
            pick(real_radar, "inlier_ratio_median"),
        ],
        [
            "RANSAC Doppler residual RMS (median, m/s)",
            sim_radar["residual_m_s"],
            pick(real_radar, "residual_m_s"),
        ],
        ["radar frames (moving, fitted / total)", f"{sim_radar['fitted_frames']} / {sim_radar['frames']}",
         "n/a" if not real_radar else f"{real_radar['fitted_frames']} / {real_radar['frames']}"],
        [
            "events / pixel / s",
            sim_rate,
            f"{np.median(list(real_rates.values())):.3g} (median of {len(real_rates)} files)"
            if real_rates
            else "n/a",
        ],
    ]  # fmt: skip
    label = "seq1" if args.duration is None else f"seq1, first {args.duration:g} s"
    print_table(
        f"Simulator ({label}, seed {args.seed}) vs real recordings (read with {source})",
        ["figure", "simulator", "real"],
        rows,
    )
    odo_rows = []
    for name in ODOMETRY_FITS:
        sim, real = sim_odo[name], (real_odo or {}).get(name)
        for kind, suffix in (("raw", ""), ("bias_removed", ", gyro bias at start removed")):
            odo_rows.append(
                [
                    f"{name}{suffix}: end-to-start / path",
                    f"{_pct(sim[kind], 'end_to_start_pct')} ({sim[kind]['path_m']:.0f} m)",
                    "n/a"
                    if not real
                    else f"{_pct(real[kind], 'end_to_start_pct')} ({real[kind]['path_m']:.0f} m)",
                ]
            )
            odo_rows.append(
                [
                    f"{name}{suffix}: end error vs ground truth / path",
                    _pct(sim[kind], "end_error_pct"),
                    "n/a (no ground truth)",
                ]
            )
        odo_rows.append(
            [f"{name}: odometry MAE_L (m)", sim["raw"]["mae_l_m"], "n/a (no ground truth)"]
        )
        if seeds_odo:
            for kind, suffix in (("raw", ""), ("bias_removed", ", bias removed")):
                values = [f[name][kind]["end_error_pct"] for f in seeds_odo.values()]
                odo_rows.append(
                    [
                        f"{name}{suffix}: end error / path, seeds 0-{len(seeds_odo) - 1}",
                        _spread(values),
                        "n/a",
                    ]
                )
    print_table(
        f"Radar-gyro EKF odometry drift ({label}; real: the closed hand-held loop of the bag)",
        ["figure", "simulator", "real"],
        odo_rows,
    )
    print_table(
        "Events per pixel per second, each file",
        ["file", "events / pixel / s"],
        [["simulator seq1 (86 x 65)", sim_rate]] + [[k, v] for k, v in real_rates.items()],
    )
    print_table(
        "Simulation speed",
        ["figure", "value"],
        [
            ["simulated flight (s)", sim_s],
            ["wall clock (s)", wall_s],
            ["real-time factor (target >= 3)", sim_s / wall_s],
            ["benchmark total (s)", elapsed],
        ],
    )
    if worlds:
        print_world_table(worlds, real_radar)
    if heading:
        print_heading_table(heading)
    if args.json:
        emit_json(
            {
                "worlds": worlds,
                "heading": heading,
                "sim_duration_s": sim_s,
                "sim_wall_s": wall_s,
                "sim_rtf": sim_s / wall_s,
                "sim_radar": sim_radar,
                "real_radar": real_radar,
                "sim_events_per_pixel_s": sim_rate,
                "real_events_per_pixel_s": real_rates,
                "real_source": source,
                "sim_odometry": sim_odo,
                "real_odometry": real_odo,
                "seeds_odometry": seeds_odo,
            }
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
