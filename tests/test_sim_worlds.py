"""The simulator's worlds and flight patterns: every world x pattern flies inside its world
without coming near an obstacle, the radar sees as many detections per scan as the real TI bag
(median 19-87) at 1-2 m altitude, glass is invisible to the camera and weak for the radar, and
the warehouse preset seq1 is byte-identical to what main wrote before the worlds existed."""

from __future__ import annotations

import hashlib
from dataclasses import replace

import h5py
import numpy as np
import pytest

from fusion_slam.sim import run_simulation
from fusion_slam.sim.camera import PinholeCamera, Renderer
from fusion_slam.sim.config import (
    PATTERNS,
    LightingConfig,
    SimConfigError,
    preset_config,
    world_config,
)
from fusion_slam.sim.lighting import Lighting
from fusion_slam.sim.patterns import pattern_waypoints
from fusion_slam.sim.radar import RadarSensor
from fusion_slam.sim.scene import random_streams
from fusion_slam.sim.trajectory import MIN_CLEARANCE_M, Trajectory, plan_trajectory
from fusion_slam.sim.world import GLASS
from fusion_slam.sim.worlds import REGISTRY, build_world

NEW_WORLDS = ("office", "hall", "garage")
REAL_MEDIAN_RANGE = (19, 87)  # detections per scan, TI bag in ../shared/data


@pytest.fixture(scope="module")
def worlds():
    """Each world of seed 0 with its config, built once for the module."""
    out = {}
    for name in (*NEW_WORLDS, "warehouse"):
        cfg = world_config(name, "loop", seed=0)
        out[name] = (cfg, build_world(cfg.world, random_streams(0)["world"]))
    return out


def test_registry_names_every_world_but_the_room():
    assert set(REGISTRY) == {"warehouse", "office", "hall", "garage"}


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("name", [*NEW_WORLDS, "warehouse"])
def test_every_pattern_stays_inside_and_clear(worlds, name, pattern):
    cfg, world = worlds[name]
    rng = random_streams(1)["trajectory"]
    waypoints = pattern_waypoints(world, pattern, cfg.trajectory, rng)
    traj = plan_trajectory(waypoints, cfg.trajectory, rng)
    xy = traj.positions()[::5]  # every 5 cm or closer at <= 1.1 m/s
    x0, y0, x1, y1 = world.bounds_m
    assert np.all((xy[:, 0] > x0 + 1) & (xy[:, 0] < x1 - 1))
    assert np.all((xy[:, 1] > y0 + 1) & (xy[:, 1] < y1 - 1))
    assert world.clearance_m(xy).min() > MIN_CLEARANCE_M + 0.05
    assert traj.duration_s > 60.0  # a real flight, not a hop
    # revisits: some point of the path comes back within 1 m of a point flown >= 20 s earlier
    t = traj.t_s[::5]
    sub = slice(None, None, 20)
    d = np.hypot(*(xy[sub, None, :] - xy[None, sub, :]).transpose(2, 0, 1))
    later = (t[sub][:, None] - t[sub][None, :]) > 20.0
    assert np.any((d < 1.0) & later)


def test_patterns_differ_and_random_walk_follows_the_seed(worlds):
    cfg, world = worlds["hall"]
    paths = {
        p: pattern_waypoints(world, p, cfg.trajectory, np.random.default_rng(0)) for p in PATTERNS
    }
    assert len({v.tobytes() for v in paths.values()}) == len(PATTERNS)
    a = pattern_waypoints(world, "random-walk", cfg.trajectory, np.random.default_rng(1))
    b = pattern_waypoints(world, "random-walk", cfg.trajectory, np.random.default_rng(2))
    assert not np.array_equal(a, b)
    assert np.array_equal(a[0], a[-1])  # it walks back to where it started


@pytest.fixture(scope="module")
def loops(worlds):
    """The loop of each new world (seed 0) at 1 m and 2 m altitude: the first 4 s of cruise."""
    out = {}
    for name in NEW_WORLDS:
        cfg, world = worlds[name]
        for altitude_m in (1.0, 2.0):
            tcfg = replace(cfg.trajectory, altitude_m=altitude_m, hover_s=0.2)
            rng = random_streams(0)["trajectory"]
            traj = plan_trajectory(pattern_waypoints(world, "loop", tcfg, rng), tcfg, rng)
            out[name, altitude_m] = traj.truncated(5.0)
    return out


def _scan_counts(radar_cfg, world, traj, seconds: float = 3.0) -> np.ndarray:
    """Detections per scan over ``seconds`` of ``traj`` from t = 1 s."""
    radar = RadarSensor(radar_cfg, world, random_streams(0)["radar"])
    t = np.arange(1.0, 1.0 + seconds, 1.0 / radar_cfg.rate_hz)
    return np.array([radar.scan(traj.evaluate([tk])).size for tk in t])


@pytest.mark.parametrize("altitude_m", [1.0, 2.0])
@pytest.mark.parametrize("name", NEW_WORLDS)
def test_detections_per_scan_in_the_real_range(worlds, loops, name, altitude_m):
    cfg, world = worlds[name]
    traj = loops[name, altitude_m]
    counts = _scan_counts(cfg.radar, world, traj)
    lo, hi = REAL_MEDIAN_RANGE
    assert lo <= np.median(counts) <= hi
    assert np.mean(counts < 5) < 0.05
    # the environment returns are what lifts them there (the hall had a median of 6)
    bare = _scan_counts(replace(cfg.radar, environment_returns=False), world, traj)
    assert np.median(bare) < np.median(counts)


def test_glass_is_invisible_to_the_camera_and_weak_for_the_radar(worlds):
    cfg, world = worlds["office"]
    glass = np.nonzero(world.kinds == GLASS)[0]
    assert glass.size > 0
    # stand in a corridor facing a glass face, 1.2 m from it
    j = int(glass[0])
    a, b = world.segments[j, :2], world.segments[j, 2:]
    n = world.normals[j] / np.linalg.norm(world.normals[j])
    mid = (a + b) / 2 + 1.2 * n
    yaw = float(np.arctan2(-n[1], -n[0]))
    t = np.arange(4) * 0.1
    traj = Trajectory(t, [mid[0]] * 4, [mid[1]] * 4, [1.4] * 4, [yaw] * 4)
    lighting = Lighting(LightingConfig(), world.bounds_m, [])
    cam = PinholeCamera.from_fov(16, 12, 60.0)
    opaque = replace(world, kinds=np.where(world.kinds == GLASS, 0, world.kinds))
    img_glass = Renderer(world, lighting, cam).render(traj.evaluate([0.0]))
    img_wall = Renderer(opaque, lighting, cam).render(traj.evaluate([0.0]))
    assert not np.allclose(img_glass, img_wall)  # with glass the camera sees the room behind
    from fusion_slam.sim.world import _REFLECTIVITY_DB, WALL

    assert _REFLECTIVITY_DB[GLASS] < _REFLECTIVITY_DB[WALL] - 6.0


@pytest.mark.parametrize("name", ["office", "garage"])
def test_a_short_flight_writes_a_sequence(tmp_path, name):
    out = tmp_path / f"{name}.h5"
    path, stats = run_simulation(world_config(name, "figure-eight", seed=2, duration_s=1.0), out)
    assert stats.n_radar_frames == 21 and stats.n_events > 0 and stats.n_frames > 0
    counts = stats.n_detections / stats.n_radar_frames
    assert REAL_MEDIAN_RANGE[0] <= counts <= REAL_MEDIAN_RANGE[1]


def test_bad_names_are_one_error_naming_the_choices():
    with pytest.raises(SimConfigError, match="office, hall, garage"):
        world_config("castle")
    with pytest.raises(SimConfigError, match="lawnmower"):
        world_config("hall", "spiral")
    with pytest.raises(SimConfigError, match="trajectory"):
        world_config("room")


# Dataset digests (sha256, first 16 hex) of `simulate --preset seq1 --duration 3` written by
# main at 749943d, before the worlds, the environment returns and the MEMS gyro existed (the
# float summaries were taken from the same simulation on a CPU without AVX-512).
SEQ1_3S_MAIN = {  # datasets of integers or quantised values: the same bytes on every machine
    "events/index": "e3e1e01973c516ec",
    "events/p": "db9e4442e08cbef3",
    "events/t_us": "768487f43ee911e0",
    "events/x": "6e2db00aeb27d39e",
    "events/y": "1e83ca1dcbc14378",
    "frames/images": "08af5ed001a3d92b",
    "frames/t_us": "30014a25e26bc293",
    "ground_truth/t_us": "9f2f32c3318149ae",
    "imu/t_us": "05fc2f6499a6e019",
    "radar/doppler_m_s": "733422fda5b345a8",
    "radar/frame_offsets": "f2f8aeb1c131f828",
    "radar/frame_t_us": "33643e6245a4098e",
}
# float datasets: (size, sum, sum of |x|). numpy's transcendental functions differ in the last
# bit between CPUs (its SIMD dispatch: AVX-512 or AVX2), so these are compared to 1e-9.
SEQ1_3S_MAIN_FLOATS = {
    "ground_truth/x_m": (301, 2019.306911590431, 2019.306911590431),
    "ground_truth/y_m": (301, 358.1735816241467, 358.1735816241467),
    "ground_truth/yaw_rad": (301, -13.762367354138876, 13.762367354138876),
    "imu/accel_m_s2": (9003, 29401.869854598466, 33729.50053358509),
    "imu/gyro_rad_s": (9003, 101.76113543959859, 382.66047794978186),
    "radar/intensity": (2223, 26235.7649435997, 26235.7649435997),
    "radar/x_m": (2223, -1051.0442761885934, 2882.169913638849),
    "radar/y_m": (2223, 5589.305299594998, 5589.305299594998),
    "radar/z_m": (2223, 155.4517826770316, 1413.2612490628962),
}


def _digests(path) -> tuple[dict[str, str], dict[str, tuple[int, float, float]]]:
    """Digests of the datasets in ``SEQ1_3S_MAIN``, summaries of the others."""
    digests, summaries = {}, {}
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if not isinstance(obj, h5py.Dataset):
                return
            data = np.ascontiguousarray(obj[()])
            if name in SEQ1_3S_MAIN:
                digests[name] = hashlib.sha256(data.tobytes()).hexdigest()[:16]
            else:
                a = data.astype(np.float64).ravel()
                summaries[name] = (a.size, float(a.sum()), float(np.abs(a).sum()))

        f.visititems(visit)
    return digests, summaries


def test_seq1_is_byte_identical_to_main(tmp_path):
    path, _ = run_simulation(preset_config("seq1", seed=0, duration_s=3.0), tmp_path / "s.h5")
    digests, summaries = _digests(path)
    assert digests == SEQ1_3S_MAIN
    assert summaries.keys() == SEQ1_3S_MAIN_FLOATS.keys()
    for name, (size, total, total_abs) in SEQ1_3S_MAIN_FLOATS.items():
        assert summaries[name][0] == size, name
        assert summaries[name][1:] == pytest.approx((total, total_abs), rel=1e-9), name
