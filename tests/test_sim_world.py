"""Simulator world and flight paths: presets clear of obstacles, durations, smooth yaw, files,
and configuration errors that name the parameter."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import shared_file

from fusion_slam import FusionSlamError
from fusion_slam.sim import SimConfig, SimConfigError, build_scene, preset_config
from fusion_slam.sim.config import WorldConfig
from fusion_slam.sim.lighting import build_lighting
from fusion_slam.sim.world import RACK, build_warehouse

DURATION_RANGES_S = {"seq1": (120, 180), "seq2": (240, 300), "seq3": (360, 480)}


@pytest.mark.parametrize("name", ["seq1", "seq2", "seq3"])
def test_preset_paths_clear_smooth_and_long_enough(name):
    scene = build_scene(preset_config(name))
    lo, hi = DURATION_RANGES_S[name]
    assert lo <= scene.duration_s <= hi
    assert scene.min_clearance_m >= 0.6
    t = np.arange(0.0, scene.duration_s, 0.01)
    st = scene.trajectory.evaluate(t)
    assert scene.world.clearance_m(np.stack([st.x, st.y], 1)).min() >= 0.6
    speed = np.hypot(st.vx, st.vy)
    assert speed.max() <= 1.5
    cruising = speed[(t > 10) & (t < scene.duration_s - 10)]
    assert np.median(cruising) >= 0.5
    # the drone faces its direction of travel (a few degrees of sway / jitter)
    moving = speed > 0.4
    heading = np.arctan2(st.vy, st.vx)[moving]
    off = np.abs(np.angle(np.exp(1j * (heading - st.yaw[moving]))))
    assert np.percentile(np.degrees(off), 95) < 12.0
    # smooth yaw rate: bounded, and no jumps between 10 ms samples
    assert np.abs(st.yaw_rate).max() < 1.2
    assert np.abs(np.diff(st.yaw_rate)).max() < 0.05


def test_warehouse_layout_aliasing_and_override():
    world = build_warehouse(WorldConfig(), np.random.default_rng(0))
    x0, y0, x1, y1 = world.bounds_m
    assert (x1 - x0, y1 - y0) == (24.0, 16.0)
    assert int((world.kinds == RACK).sum()) == 2 * 8  # two long faces per rack
    rack = world.kinds == RACK
    starts, counts = world.tile_start[rack], world.tile_count[rack]
    bays = world.tile_image[np.concatenate([np.arange(a, a + n) for a, n in zip(starts, counts)])]
    assert bays.size >= 40 and np.unique(bays).size <= WorldConfig().n_bay_designs
    # an override rack in the middle of the south aisle blocks the seq1 route
    cfg = preset_config("seq1")
    racks = ((2.5, 0.8, 10.5, 1.4),)
    bad = dataclasses.replace(cfg, world=dataclasses.replace(cfg.world, racks_m=racks))
    with pytest.raises(SimConfigError, match="passes .* from an obstacle"):
        build_scene(bad)


def test_seeded_layout_and_lights_reproducible():
    a = build_scene(preset_config("seq3", seed=4))
    b = build_scene(preset_config("seq3", seed=4))
    c = build_scene(preset_config("seq3", seed=5))
    np.testing.assert_array_equal(a.world.segments, b.world.segments)
    np.testing.assert_array_equal(a.world.atlas.data, b.world.atlas.data)
    np.testing.assert_array_equal(a.trajectory.knots, b.trajectory.knots)
    assert a.lighting.as_dict() == b.lighting.as_dict()
    assert not np.array_equal(a.trajectory.knots, c.trajectory.knots)
    assert a.lighting.as_dict() != c.lighting.as_dict()
    # seq3 switches lights off and on, and ends with them on
    sched = a.lighting.schedule
    assert len(sched) >= 4 and any(not s.on for s in sched)
    levels = a.lighting.levels(np.array([0.0, a.duration_s]))
    assert np.all(levels == 1.0)
    assert (a.lighting.levels(np.array([s.t_s + 1.0 for s in sched])) < 1).any()


def test_light_ramps():
    cfg = preset_config("seq1").lighting
    cfg = dataclasses.replace(cfg, schedule=((1.0, -1, False), (2.0, 0, True)))
    light = build_lighting(cfg, (0, 0, 24, 16), 10.0, np.random.default_rng(0))
    lv = light.levels(np.array([0.99, 1.0 + cfg.ramp_off_s / 2, 1.5, 2.0 + cfg.ramp_on_s / 2, 3.0]))
    assert np.all(lv[0] == 1) and np.allclose(lv[1], 0.5) and np.all(lv[2] == 0)
    assert np.isclose(lv[3, 0], 0.5) and lv[4, 0] == 1 and np.all(lv[4, 1:] == 0)


def test_trajectory_file_room(shared_data):
    path = shared_file(shared_data, "trajectories/poster_6dof_handheld.csv")
    scene = build_scene(preset_config("seq1", trajectory_file=path))
    note = scene.notes["trajectory_file"]
    assert note["scale"] > 1 and note["time_stretch"] >= 1 and note["yaw_axis"] == "z"
    assert scene.min_clearance_m >= 0.9
    st = scene.trajectory.evaluate(np.arange(0, scene.duration_s, 0.05))
    assert np.percentile(np.hypot(st.vx, st.vy), 95) <= 1.5 + 1e-6
    assert abs(np.median(st.yaw)) < 0.3  # the hand-held camera faced the poster (+x)


def test_trajectory_tum_file(tmp_path):
    t = np.arange(0, 20, 0.05)
    x, y = 2 * np.cos(0.3 * t), 2 * np.sin(0.3 * t)
    yaw = 0.3 * t + np.pi / 2
    q = np.stack([np.zeros_like(t), np.zeros_like(t), np.sin(yaw / 2), np.cos(yaw / 2)], 1)
    rows = np.column_stack([t, x, y, np.ones_like(t), q])
    path = tmp_path / "circle.txt"
    np.savetxt(path, rows, header="t x y z qx qy qz qw")
    scene = build_scene(preset_config("seq2", trajectory_file=path, duration_s=5.0))
    assert scene.duration_s == pytest.approx(5.0)
    assert scene.notes["trajectory_file"]["yaw_axis"] == "x"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(name="seq7"), "preset"),
        (dict(name="seq1", duration_s=-1.0), "duration_s"),
        (dict(name="seq1", duration_s=0.0), "duration_s"),
        (dict(name="seq1", duration_s=float("inf")), "duration_s must be > 0 and finite"),
        (dict(name="seq1", trajectory_file="/nonexistent/traj.csv"), "trajectory file"),
        (dict(name="seq1", seed=-3), "seed"),
    ],
)
def test_bad_config_names_parameter(kwargs, match):
    with pytest.raises(SimConfigError, match=match) as info:
        preset_config(**kwargs)
    assert isinstance(info.value, FusionSlamError)


def test_config_round_trip_and_unknown_keys():
    cfg = preset_config("seq3", seed=2, duration_s=30.0)
    assert SimConfig.from_dict(cfg.as_dict()) == cfg
    data = cfg.as_dict()
    data["radar"]["frobnicate"] = 1
    with pytest.raises(SimConfigError, match="radar.frobnicate"):
        SimConfig.from_dict(data)
    with pytest.raises(SimConfigError, match="radar.range_max_m"):
        dataclasses.replace(cfg.radar, range_max_m=0.1)
    data = cfg.as_dict()
    data["world"]["size_m"] = [24.0, 16.0, 3.0]
    with pytest.raises(SimConfigError, match="world.size_m' must have 2 elements"):
        SimConfig.from_dict(data)
    data["world"]["size_m"] = 24.0
    with pytest.raises(SimConfigError, match="world.size_m' must be a list"):
        SimConfig.from_dict(data)
