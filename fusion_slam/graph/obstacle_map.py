"""Radar obstacle map: per-node radar points re-projected with the node poses (eq. wallrottrans).

Every node keeps its radar points in its own body frame; the world cloud is
``R(yaw_k) p + [x_k, y_k]``. :meth:`ObstacleMap.update_poses` re-projects only the nodes whose
pose moved beyond a tiny tolerance, so an odometry-only flight costs O(new points) per update and a
loop closure O(points of the moved nodes) -- never the whole map per keyframe. Points live in
contiguous growing buffers (amortised doubling), a node's points in one slice.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from fusion_slam import FusionSlamError
from fusion_slam.buffers import grown
from fusion_slam.types import wrap_angle

log = logging.getLogger(__name__)

EXPORT_SUFFIXES = (".ply", ".pcd")


class ObstacleMapError(FusionSlamError):
    """Bad obstacle-map input (duplicate or unknown node, NaN) or an unwritable export."""


class ObstacleMap:
    """World obstacle cloud from per-node local radar points (x forward, y left, metres).

    ``voxel_m``: voxel size of :meth:`point_cloud`; ``outlier_neighbours`` > 0 enables Open3D's
    statistical outlier removal with ``outlier_std_ratio``. ``pose_tolerance_m`` /
    ``pose_tolerance_rad``: a node is re-projected only if its pose moved more than this.
    """

    def __init__(
        self,
        voxel_m: float = 0.05,
        outlier_neighbours: int = 0,
        outlier_std_ratio: float = 2.0,
        pose_tolerance_m: float = 1e-4,
        pose_tolerance_rad: float = 1e-5,
    ):
        if not voxel_m > 0:
            raise ObstacleMapError(f"voxel_m must be > 0, got {voxel_m}")
        self.voxel_m = float(voxel_m)
        self.outlier_neighbours = int(outlier_neighbours)
        self.outlier_std_ratio = float(outlier_std_ratio)
        self.pose_tolerance_m = float(pose_tolerance_m)
        self.pose_tolerance_rad = float(pose_tolerance_rad)
        self._index: dict[int, int] = {}  # node id -> row
        self._ids = np.zeros(0, dtype=np.int64)
        self._start = np.zeros(0, dtype=np.int64)
        self._count = np.zeros(0, dtype=np.int64)
        self._poses = np.zeros((0, 3))
        self._posed = np.zeros(0, dtype=bool)
        self._n_nodes = 0
        self._local = np.zeros((0, 2))
        self._world = np.zeros((0, 2))
        self._n_points = 0
        self.n_reprojected_points = 0  # running total, for benchmarks
        self._cloud = None  # point_cloud() of the current state (export and plots share it)

    # -- building ----------------------------------------------------------------------------
    def add_node(self, node_id: int, points_local_xy: np.ndarray) -> None:
        """Attach ``points_local_xy`` (k, 2) in the node's body frame to a new ``node_id``."""
        node_id = int(node_id)
        if node_id in self._index:
            raise ObstacleMapError(f"duplicate node id {node_id} in the obstacle map")
        pts = np.asarray(points_local_xy, dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(pts)):
            raise ObstacleMapError(f"node {node_id} radar points contain NaN")
        row = self._n_nodes
        self._grow_nodes(row + 1)
        self._index[node_id] = row
        self._ids[row] = node_id
        self._start[row] = self._n_points
        self._count[row] = pts.shape[0]
        self._poses[row] = np.nan
        self._posed[row] = False
        self._n_nodes += 1
        end = self._n_points + pts.shape[0]
        self._grow_points(end)
        self._local[self._n_points : end] = pts
        self._world[self._n_points : end] = np.nan
        self._n_points = end
        self._cloud = None

    def _grow_nodes(self, n: int) -> None:
        self._ids = grown(self._ids, n)
        self._start = grown(self._start, n)
        self._count = grown(self._count, n)
        self._poses = grown(self._poses, n)
        self._posed = grown(self._posed, n)

    def _grow_points(self, n: int) -> None:
        self._local = grown(self._local, n, minimum=1024)
        self._world = grown(self._world, n, minimum=1024)

    def update_poses(self, node_ids: np.ndarray, poses_xyyaw: np.ndarray) -> int:
        """Set node poses (world x, y, yaw); re-project the nodes that moved. Returns how many
        nodes were re-projected."""
        ids = np.asarray(node_ids, dtype=np.int64).reshape(-1)
        poses = np.asarray(poses_xyyaw, dtype=np.float64).reshape(-1, 3)
        if ids.shape[0] != poses.shape[0]:
            raise ObstacleMapError(f"{ids.shape[0]} node ids but {poses.shape[0]} poses")
        if not np.all(np.isfinite(poses)):
            raise ObstacleMapError("node poses contain NaN")
        if ids.size == 0:
            return 0
        rows = self._rows(ids)
        old = self._poses[rows]
        dyaw = np.abs(wrap_angle(poses[:, 2] - old[:, 2]))
        moved = ~self._posed[rows] | (
            np.hypot(poses[:, 0] - old[:, 0], poses[:, 1] - old[:, 1]) > self.pose_tolerance_m
        )
        moved |= dyaw > self.pose_tolerance_rad
        moved_rows = rows[moved]
        self._poses[moved_rows] = poses[moved]
        self._posed[moved_rows] = True
        self._reproject(moved_rows)
        return int(moved_rows.size)

    def _rows(self, ids: np.ndarray) -> np.ndarray:
        if ids.size <= self._n_nodes and np.array_equal(ids, self._ids[: ids.size]):
            return np.arange(ids.size)  # the common case: 0..n-1 in order
        try:
            return np.fromiter((self._index[int(i)] for i in ids), dtype=np.int64, count=ids.size)
        except KeyError as exc:
            raise ObstacleMapError(f"unknown node id {exc.args[0]} in the obstacle map") from None

    def _reproject(self, rows: np.ndarray) -> None:
        counts = self._count[rows]
        total = int(counts.sum())
        if total == 0:
            return
        # Indices of every point of the moved nodes, O(total): one arange shifted per slice.
        offsets = np.repeat(
            self._start[rows] - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts
        )
        idx = np.arange(total) + offsets
        pose = np.repeat(self._poses[rows], counts, axis=0)
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        loc = self._local[idx]
        self._world[idx, 0] = c * loc[:, 0] - s * loc[:, 1] + pose[:, 0]
        self._world[idx, 1] = s * loc[:, 0] + c * loc[:, 1] + pose[:, 1]
        self.n_reprojected_points += total
        self._cloud = None

    # -- outputs -----------------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return self._n_nodes

    def points_xy(self) -> np.ndarray:
        """World points (n, 2) of every node that has a pose (a copy)."""
        world = self._world[: self._n_points]
        return world[np.isfinite(world[:, 0])].copy()

    def point_cloud(self):
        """Open3D cloud (z = 0) of :meth:`points_xy`, voxel-downsampled, optionally with
        statistical outlier removal (computed once per map state; a copy is returned)."""
        import open3d as o3d

        if self._cloud is None:
            self._cloud = self._filtered_cloud()
        return o3d.geometry.PointCloud(self._cloud)

    def _filtered_cloud(self):
        import open3d as o3d

        xy = self.points_xy()
        xyz = np.zeros((xy.shape[0], 3))
        xyz[:, :2] = xy
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
        if xy.shape[0] == 0:
            return pc
        pc = pc.voxel_down_sample(self.voxel_m)
        if self.outlier_neighbours > 0 and len(pc.points) > self.outlier_neighbours:
            pc, _ = pc.remove_statistical_outlier(
                nb_neighbors=self.outlier_neighbours, std_ratio=self.outlier_std_ratio
            )
        return pc

    def export(self, path: str | Path) -> Path:
        """Write :meth:`point_cloud` to ``path`` (.ply or .pcd) atomically: a temporary name with
        the same extension in the same folder, then a rename. Returns the path."""
        import open3d as o3d

        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in EXPORT_SUFFIXES:
            raise ObstacleMapError(f"obstacle map export needs a .ply or .pcd path, got {path}")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{suffix}")
        pc = self.point_cloud()
        try:
            if len(pc.points) == 0:
                _write_empty(tmp, suffix)
            elif not o3d.io.write_point_cloud(str(tmp), pc, write_ascii=False):
                raise ObstacleMapError(f"Open3D could not write {tmp}")
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        log.info("obstacle map: %d points -> %s", len(pc.points), path)
        return path


def _write_empty(path: Path, suffix: str) -> None:
    """A valid zero-point cloud file (Open3D refuses to write empty clouds)."""
    if suffix == ".ply":
        text = (
            "ply\nformat ascii 1.0\nelement vertex 0\nproperty double x\nproperty double y\n"
            "property double z\nend_header\n"
        )
    else:
        text = (
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
            "SIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 0\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
            "POINTS 0\nDATA ascii\n"
        )
    path.write_text(text)


__all__ = ["EXPORT_SUFFIXES", "ObstacleMap", "ObstacleMapError"]
