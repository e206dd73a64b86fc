"""The static part of a simulation: world, flight path and light schedule, built from a config.

Every random choice draws from its own stream spawned from ``config.seed`` (world, trajectory,
lighting, then one per sensor), so changing one sensor's settings never changes the world or
the path, and the same seed always gives the same sequence.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from fusion_slam.sim.config import PATTERNS, SimConfig, SimConfigError
from fusion_slam.sim.lighting import Lighting, build_lighting
from fusion_slam.sim.patterns import pattern_waypoints
from fusion_slam.sim.trajectory import (
    Trajectory,
    check_clearance,
    plan_trajectory,
    route_waypoints,
    with_attitude,
    with_rest,
)
from fusion_slam.sim.world import World, build_room, build_warehouse
from fusion_slam.sim.worlds import build_world

log = logging.getLogger(__name__)

STREAMS = ("world", "trajectory", "lighting", "dvs", "frames", "radar", "imu")


def random_streams(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per subsystem (names in :data:`STREAMS`)."""
    seqs = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: np.random.default_rng(s) for name, s in zip(STREAMS, seqs)}


@dataclass(frozen=True)
class Scene:
    """World, trajectory (already truncated to the simulated duration), lighting."""

    world: World
    trajectory: Trajectory
    lighting: Lighting
    min_clearance_m: float
    notes: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s


def build_scene(config: SimConfig, streams: dict[str, np.random.Generator] | None = None) -> Scene:
    """World, trajectory and lights of ``config``. Raises :class:`SimConfigError` when the path
    comes closer than 0.6 m to an obstacle."""
    rng = streams or random_streams(config.seed)
    notes: dict = {}
    if config.trajectory.route == "file":
        if config.world.kind != "room":
            raise SimConfigError("a trajectory file needs world.kind = 'room'")
        from fusion_slam.sim.from_file import trajectory_from_file

        ft = trajectory_from_file(config.trajectory_file, config.trajectory, rng["trajectory"])
        trajectory = ft.trajectory
        world = build_room(config.world, trajectory.positions(), rng["world"])
        notes["trajectory_file"] = {
            "path": str(config.trajectory_file),
            "scale": ft.scale,
            "time_stretch": ft.time_stretch,
            "yaw_axis": ft.yaw_axis,
        }
    elif config.trajectory.route in PATTERNS:
        if config.world.kind == "room":
            raise SimConfigError("world 'room' flies its trajectory file, not a pattern")
        world = build_world(config.world, rng["world"])
        waypoints = pattern_waypoints(
            world, config.trajectory.route, config.trajectory, rng["trajectory"]
        )
        trajectory = plan_trajectory(waypoints, config.trajectory, rng["trajectory"])
    else:
        if config.world.kind != "warehouse":
            raise SimConfigError(
                f"route '{config.trajectory.route}' needs world.kind = 'warehouse'"
            )
        world = build_warehouse(config.world, rng["world"])
        waypoints = route_waypoints(world, config.trajectory.route, config.trajectory.laps)
        trajectory = plan_trajectory(waypoints, config.trajectory, rng["trajectory"])
    # roll / pitch of a quadrotor flying that path (drawn after the path: same path either way)
    trajectory = with_attitude(trajectory, config.trajectory, rng["trajectory"])
    trajectory = with_rest(trajectory, config.trajectory.rest_s)
    clearance = check_clearance(trajectory, world)
    full_duration = trajectory.duration_s
    lighting = build_lighting(config.lighting, world.bounds_m, full_duration, rng["lighting"])
    if config.duration_s is not None:
        if config.duration_s > full_duration:
            log.info(
                "duration %.1f s is longer than the flight (%.1f s): simulating the whole flight",
                config.duration_s,
                full_duration,
            )
        trajectory = trajectory.truncated(config.duration_s)
    notes["full_duration_s"] = full_duration
    return Scene(world, trajectory, lighting, clearance, notes)
