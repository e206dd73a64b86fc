"""The fusion_slam sequence format: one chunked, compressed HDF5 file per recording.

Layout (every timestamp is int64 microseconds, sorted ascending)::

    /                      attrs: format="fusion_slam.sequence", format_version, name, source,
                                  sensor_width, sensor_height, radar_to_body (4x4),
                                  camera_to_body (4x4), extra (JSON: e.g. the simulator config)
    /events/t_us x y p     EVENT_DTYPE columns (p = +1 / -1)
    /events/index          offsets: index[k] = first event with t_us >= t0 + k * INDEX_PERIOD_US
    /radar/frame_t_us      (n_frames,)
    /radar/frame_offsets   (n_frames + 1,) into the flat detection columns
    /radar/x_m y_m z_m doppler_m_s intensity     flat float32 detection columns (radar frame)
    /imu/t_us, /imu/gyro_rad_s (n, 3), optional /imu/accel_m_s2 (n, 3)
    /ground_truth/t_us x_m y_m yaw_rad           optional
    /frames/t_us, /frames/images (n, h, w) uint8 optional

Writing goes through :class:`SequenceWriter` (append-only, validated, written under a temporary
name and renamed on success). Reading goes through :class:`SequenceReader`, whose
:meth:`SequenceReader.iter_chunks` streams time windows without loading the file.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from fusion_slam import FusionSlamError
from fusion_slam.io.atomic import CommitOnExit
from fusion_slam.io.blocks import NO_CHUNK_CACHE, BlockColumn, SortedTimes, UnsortedTimesError
from fusion_slam.types import (
    EVENT_DTYPE,
    POSE2_DTYPE,
    RADAR_DETECTION_DTYPE,
    GrayFrames,
    ImuSamples,
    RadarFrame,
    SensorChunk,
    SequenceMeta,
)

log = logging.getLogger(__name__)

FORMAT_NAME = "fusion_slam.sequence"
FORMAT_VERSION = 1
INDEX_PERIOD_US = 100_000
_CHUNK = 65536
_DET_FIELDS = RADAR_DETECTION_DTYPE.names
_GT_FIELDS = ("x_m", "y_m", "yaw_rad")


class SequenceFormatError(FusionSlamError):
    """A sequence file is missing, truncated, not HDF5, or breaks the format's rules."""


def _sorted_times(name: str, dataset: h5py.Dataset) -> SortedTimes:
    try:
        return SortedTimes(dataset)
    except UnsortedTimesError:
        raise SequenceFormatError(f"{name} timestamps are not sorted") from None


class _GroundTruthStream:
    """Ground-truth poses of a time window, read forward chunk by chunk (not the whole track)."""

    def __init__(self, group: h5py.Group):
        self.t_us = _sorted_times("ground truth", group["t_us"])
        self.columns = {n: BlockColumn(group[n]) for n in _GT_FIELDS}

    def between(self, t0_us: int, t1_us: int) -> np.ndarray:
        """Poses with ``t0_us <= t_us < t1_us`` as :data:`POSE2_DTYPE`."""
        a, b = self.t_us.searchsorted(t0_us), self.t_us.searchsorted(t1_us)
        out = np.zeros(b - a, dtype=POSE2_DTYPE)
        out["t_us"] = self.t_us[a:b]
        for n, column in self.columns.items():
            out[n] = column[a:b]
        return out


def _check_finite(name: str, values: np.ndarray) -> None:
    if values.dtype.kind == "f" and values.size and not np.all(np.isfinite(values)):
        raise SequenceFormatError(f"{name} contains NaN or infinite values")


def _check_sorted(name: str, t_us: np.ndarray, last_t_us: int | None) -> None:
    if t_us.size == 0:
        return
    if np.any(np.diff(t_us) < 0) or (last_t_us is not None and t_us[0] < last_t_us):
        raise SequenceFormatError(f"{name} timestamps are not sorted")


class _Column:
    """A resizable 1-D or 2-D HDF5 dataset with buffered appends."""

    def __init__(self, group: h5py.Group, name: str, dtype: np.dtype, width: tuple = ()):
        self.ds = group.create_dataset(
            name,
            shape=(0, *width),
            maxshape=(None, *width),
            dtype=dtype,
            chunks=(max(1, _CHUNK // max(1, int(np.prod(width or (1,))))), *width),
            compression="gzip",
            compression_opts=4,
            shuffle=True,
        )

    def append(self, values: np.ndarray) -> None:
        n = values.shape[0]
        if n == 0:
            return
        start = self.ds.shape[0]
        self.ds.resize(start + n, axis=0)
        self.ds[start : start + n] = values

    def __len__(self) -> int:
        return int(self.ds.shape[0])


class SequenceWriter(CommitOnExit):
    """Append-only writer. Use as a context manager; the file appears only on success.

    Each stream must be appended in time order; NaN, unsorted timestamps and events with a
    polarity other than +-1 or outside the sensor raise :class:`SequenceFormatError`.
    """

    def __init__(self, path: str | Path, meta: SequenceMeta, overwrite: bool = True):
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise SequenceFormatError(f"{self.path} exists")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        self.meta = meta
        self._file = h5py.File(self._tmp, "w")
        self._closed = False
        self._last: dict[str, int | None] = {}
        f = self._file
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        ev = f.create_group("events")
        self._events = {n: _Column(ev, n, EVENT_DTYPE[n]) for n in EVENT_DTYPE.names}
        self._event_index: list[int] = []
        self._event_t0: int | None = None
        rd = f.create_group("radar")
        self._frame_t = _Column(rd, "frame_t_us", np.dtype(np.int64))
        self._frame_offsets = [0]
        self._det = {n: _Column(rd, n, RADAR_DETECTION_DTYPE[n]) for n in _DET_FIELDS}
        imu = f.create_group("imu")
        self._imu_t = _Column(imu, "t_us", np.dtype(np.int64))
        self._gyro = _Column(imu, "gyro_rad_s", np.dtype(np.float64), (3,))
        self._accel: _Column | None = None
        self._imu_group = imu
        self._gt: dict[str, _Column] | None = None
        self._frames: tuple[_Column, _Column] | None = None

    # -- streams -------------------------------------------------------------------------------
    def append_events(self, events: np.ndarray) -> None:
        """Append a time-sorted :data:`EVENT_DTYPE` array."""
        events = np.asarray(events)
        if events.dtype != EVENT_DTYPE:
            raise SequenceFormatError(f"events must have dtype {EVENT_DTYPE}, got {events.dtype}")
        if events.size == 0:
            return
        t = events["t_us"]
        _check_sorted("event", t, self._last.get("events"))
        if not np.all(np.abs(events["p"]) == 1):
            raise SequenceFormatError("event polarity must be +1 or -1")
        w, h = self.meta.sensor_width, self.meta.sensor_height
        if w and h and (events["x"].max() >= w or events["y"].max() >= h):
            raise SequenceFormatError(f"event coordinates outside the {w}x{h} sensor")
        if self._event_t0 is None:
            self._event_t0 = int(t[0])
        base = len(self._events["t_us"])
        # offsets of the first event at or after every INDEX_PERIOD_US boundary crossed here
        last_bucket = int((t[-1] - self._event_t0) // INDEX_PERIOD_US)
        while len(self._event_index) <= last_bucket:
            boundary = self._event_t0 + len(self._event_index) * INDEX_PERIOD_US
            self._event_index.append(base + int(np.searchsorted(t, boundary, side="left")))
        for name in EVENT_DTYPE.names:
            self._events[name].append(events[name])
        self._last["events"] = int(t[-1])

    def append_radar_frame(self, t_us: int, detections: np.ndarray) -> None:
        """Append one scan (:data:`RADAR_DETECTION_DTYPE`, may be empty)."""
        detections = np.asarray(detections)
        if detections.dtype != RADAR_DETECTION_DTYPE:
            raise SequenceFormatError(
                f"radar detections must have dtype {RADAR_DETECTION_DTYPE}, got {detections.dtype}"
            )
        _check_sorted("radar frame", np.array([t_us]), self._last.get("radar"))
        for name in _DET_FIELDS:
            _check_finite(f"radar {name}", detections[name])
            self._det[name].append(detections[name])
        self._frame_t.append(np.array([t_us], dtype=np.int64))
        self._frame_offsets.append(self._frame_offsets[-1] + int(detections.size))
        self._last["radar"] = int(t_us)

    def append_imu(
        self, t_us: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray | None = None
    ) -> None:
        """Append gyro samples (n, 3) rad/s and, optionally, accelerometer samples m/s^2."""
        t_us = np.asarray(t_us, dtype=np.int64)
        gyro = np.asarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
        if gyro.shape[0] != t_us.shape[0]:
            raise SequenceFormatError("gyro and its timestamps differ in length")
        _check_sorted("imu", t_us, self._last.get("imu"))
        _check_finite("gyro", gyro)
        if accel_m_s2 is not None:
            accel = np.asarray(accel_m_s2, dtype=np.float64).reshape(-1, 3)
            _check_finite("accelerometer", accel)
            if self._accel is None:
                if len(self._imu_t):
                    raise SequenceFormatError("accelerometer must be present from the start")
                self._accel = _Column(self._imu_group, "accel_m_s2", np.dtype(np.float64), (3,))
            self._accel.append(accel)
        elif self._accel is not None:
            raise SequenceFormatError("accelerometer samples missing for some IMU samples")
        self._imu_t.append(t_us)
        self._gyro.append(gyro)
        if t_us.size:
            self._last["imu"] = int(t_us[-1])

    def append_ground_truth(
        self, t_us: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray
    ) -> None:
        """Append planar ground-truth poses (world frame)."""
        t_us = np.asarray(t_us, dtype=np.int64)
        cols = {n: np.asarray(v, dtype=np.float64) for n, v in zip(_GT_FIELDS, (x_m, y_m, yaw_rad))}
        _check_sorted("ground-truth", t_us, self._last.get("gt"))
        for n, v in cols.items():
            _check_finite(f"ground-truth {n}", v)
            if v.shape != t_us.shape:
                raise SequenceFormatError("ground-truth columns differ in length")
        if self._gt is None:
            g = self._file.create_group("ground_truth")
            self._gt = {"t_us": _Column(g, "t_us", np.dtype(np.int64))}
            self._gt.update({n: _Column(g, n, np.dtype(np.float64)) for n in _GT_FIELDS})
        self._gt["t_us"].append(t_us)
        for n, v in cols.items():
            self._gt[n].append(v)
        if t_us.size:
            self._last["gt"] = int(t_us[-1])

    def append_frames(self, t_us: np.ndarray, images: np.ndarray) -> None:
        """Append grayscale frames (n, h, w) uint8."""
        t_us = np.asarray(t_us, dtype=np.int64)
        images = np.asarray(images, dtype=np.uint8)
        _check_sorted("frame", t_us, self._last.get("frames"))
        if self._frames is None:
            g = self._file.create_group("frames")
            self._frames = (
                _Column(g, "t_us", np.dtype(np.int64)),
                _Column(g, "images", np.dtype(np.uint8), images.shape[1:]),
            )
        self._frames[0].append(t_us)
        self._frames[1].append(images)
        if t_us.size:
            self._last["frames"] = int(t_us[-1])

    # -- lifecycle -----------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the file and rename it into place."""
        if self._closed:
            return
        f = self._file
        m = self.meta
        f.attrs["name"] = m.name
        f.attrs["source"] = m.source
        f.attrs["sensor_width"] = int(m.sensor_width)
        f.attrs["sensor_height"] = int(m.sensor_height)
        f.attrs["radar_to_body"] = np.asarray(m.radar_to_body, dtype=np.float64)
        f.attrs["camera_to_body"] = np.asarray(m.camera_to_body, dtype=np.float64)
        f.attrs["extra"] = json.dumps(m.extra)
        f["events"].attrs["t0_us"] = int(self._event_t0 or 0)
        f["events"].attrs["index_period_us"] = INDEX_PERIOD_US
        f["events"].create_dataset("index", data=np.asarray(self._event_index, dtype=np.int64))
        f["radar"].create_dataset(
            "frame_offsets", data=np.asarray(self._frame_offsets, dtype=np.int64)
        )
        f.close()
        os.replace(self._tmp, self.path)
        self._closed = True
        log.info("wrote %s", self.path)

    def abort(self) -> None:
        """Drop the temporary file; an existing file at ``path`` is untouched."""
        if self._closed:
            return
        try:
            self._file.close()
        finally:
            self._tmp.unlink(missing_ok=True)
            self._closed = True


@dataclass(frozen=True)
class SequenceSummary:
    """What ``fusion-slam info`` reports."""

    path: str
    name: str
    source: str
    duration_s: float
    t_start_us: int
    t_end_us: int
    n_events: int
    n_radar_frames: int
    n_radar_detections: int
    n_gyro: int
    has_accelerometer: bool
    has_ground_truth: bool
    n_ground_truth: int
    has_frames: bool
    n_frames: int
    sensor_width: int
    sensor_height: int
    event_rate_hz: float
    radar_rate_hz: float
    gyro_rate_hz: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class SequenceReader:
    """Read a sequence file; small streams are loaded, events, radar detections, IMU samples and
    gray frames are streamed by time window through :class:`BlockColumn` (each compressed chunk
    is decompressed once while reading forward; memory does not grow with the file)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise SequenceFormatError(f"sequence file not found: {self.path}")
        if not self.path.is_file():
            raise SequenceFormatError(f"not a file: {self.path}")
        try:
            self._file = h5py.File(self.path, "r", **NO_CHUNK_CACHE)
        except OSError as exc:
            raise SequenceFormatError(
                f"{self.path} is not a readable HDF5 sequence (truncated or another format): {exc}"
            ) from None
        try:
            self._open()
        except SequenceFormatError:
            self._file.close()
            raise
        except (KeyError, OSError, ValueError) as exc:
            self._file.close()
            raise SequenceFormatError(f"{self.path} is damaged or incomplete: {exc}") from None

    def _open(self) -> None:
        f = self._file
        if f.attrs.get("format") != FORMAT_NAME:
            raise SequenceFormatError(f"{self.path} is HDF5 but not a fusion_slam sequence")
        for group in ("events", "radar", "imu"):
            if group not in f:
                raise SequenceFormatError(f"{self.path} has no '{group}' group")
        self.meta = SequenceMeta(
            name=str(f.attrs.get("name", self.path.stem)),
            source=str(f.attrs.get("source", "unknown")),
            sensor_width=int(f.attrs.get("sensor_width", 0)),
            sensor_height=int(f.attrs.get("sensor_height", 0)),
            radar_to_body=np.asarray(f.attrs["radar_to_body"]),
            camera_to_body=np.asarray(f.attrs["camera_to_body"]),
            extra=json.loads(f.attrs.get("extra", "{}")),
        )
        ev = f["events"]
        self._ev = {n: BlockColumn(ev[n]) for n in EVENT_DTYPE.names}
        self.n_events = int(self._ev["t_us"].shape[0])
        self._ev_index = ev["index"][()] if "index" in ev else np.zeros(0, np.int64)
        self._ev_t0 = int(ev.attrs.get("t0_us", 0))
        self._ev_period = int(ev.attrs.get("index_period_us", INDEX_PERIOD_US))
        rd = f["radar"]
        self.radar_frame_t_us = rd["frame_t_us"][()]
        self.radar_frame_offsets = rd["frame_offsets"][()]
        self._det = {n: BlockColumn(rd[n]) for n in _DET_FIELDS}
        if self.radar_frame_offsets.shape[0] != self.radar_frame_t_us.shape[0] + 1 or (
            self.radar_frame_offsets[-1] != self._det["x_m"].shape[0]
        ):
            raise SequenceFormatError(f"{self.path}: radar frame index does not match detections")
        _check_sorted("radar frame", self.radar_frame_t_us, None)
        imu = f["imu"]
        self._imu_t = _sorted_times("imu", imu["t_us"])  # one time per chunk held, not the column
        self._gyro = BlockColumn(imu["gyro_rad_s"])
        self._accel = BlockColumn(imu["accel_m_s2"]) if "accel_m_s2" in imu else None
        self.has_ground_truth = "ground_truth" in f and f["ground_truth/t_us"].shape[0] > 0
        self.has_frames = "frames" in f and f["frames/t_us"].shape[0] > 0
        self.frame_t_us = f["frames/t_us"][()] if self.has_frames else np.zeros(0, np.int64)
        self._images = BlockColumn(f["frames/images"]) if self.has_frames else None

    # -- whole streams -------------------------------------------------------------------------
    def time_range_us(self) -> tuple[int, int]:
        """(first, last) timestamp over all streams."""
        starts, ends = [], []
        if self.n_events:
            starts.append(int(self._ev["t_us"][0]))
            ends.append(int(self._ev["t_us"][-1]))
        if self.radar_frame_t_us.size:
            starts.append(int(self.radar_frame_t_us[0]))
            ends.append(int(self.radar_frame_t_us[-1]))
        if len(self._imu_t):
            starts.append(self._imu_t.first)
            ends.append(self._imu_t.last)
        if not starts and self.has_ground_truth:  # a trajectory-only sequence
            t = self._file["ground_truth/t_us"]
            starts.append(int(t[0]))
            ends.append(int(t[-1]))
        if not starts:
            raise SequenceFormatError(f"{self.path} holds no data")
        return min(starts), max(ends)

    def read_ground_truth(self) -> np.ndarray:
        """All ground-truth poses as a :data:`POSE2_DTYPE` array (empty if absent)."""
        if not self.has_ground_truth:
            return np.zeros(0, dtype=POSE2_DTYPE)
        g = self._file["ground_truth"]
        out = np.zeros(g["t_us"].shape[0], dtype=POSE2_DTYPE)
        for n in POSE2_DTYPE.names:
            out[n] = g[n][()]
        return out

    @property
    def imu_t_us(self) -> np.ndarray:
        """All IMU timestamps (loaded on each access; streaming reads do not need them)."""
        return self._imu_t[:]

    def read_imu(self) -> ImuSamples:
        """All IMU samples (loaded: about 40 bytes per sample)."""
        imu = self._file["imu"]
        accel = imu["accel_m_s2"][()] if self._accel is not None else None
        return ImuSamples(self.imu_t_us, imu["gyro_rad_s"][()], accel)

    def radar_frame(self, index: int) -> RadarFrame:
        """Radar frame ``index``."""
        a, b = int(self.radar_frame_offsets[index]), int(self.radar_frame_offsets[index + 1])
        det = np.zeros(b - a, dtype=RADAR_DETECTION_DTYPE)
        for n in _DET_FIELDS:
            det[n] = self._det[n][a:b]
        return RadarFrame(int(self.radar_frame_t_us[index]), det)

    def iter_radar_frames(self) -> Iterator[RadarFrame]:
        """Every radar frame in order."""
        for i in range(self.radar_frame_t_us.shape[0]):
            yield self.radar_frame(i)

    def read_events(self, t_start_us: int, t_end_us: int) -> np.ndarray:
        """Events with ``t_start_us <= t_us < t_end_us`` (reads only the indexed range)."""
        if self.n_events == 0 or t_end_us <= t_start_us:
            return np.zeros(0, dtype=EVENT_DTYPE)
        idx = self._ev_index
        k0 = int((t_start_us - self._ev_t0) // self._ev_period)
        k1 = int(-(-(t_end_us - self._ev_t0) // self._ev_period))
        a = 0 if k0 <= 0 or idx.size == 0 else int(idx[min(k0, idx.size - 1)])
        b = self.n_events if k1 >= idx.size else int(idx[max(k1, 0)])
        if b <= a:
            return np.zeros(0, dtype=EVENT_DTYPE)
        t = self._ev["t_us"][a:b]
        lo = int(np.searchsorted(t, t_start_us, side="left"))
        hi = int(np.searchsorted(t, t_end_us, side="left"))
        out = np.zeros(hi - lo, dtype=EVENT_DTYPE)
        out["t_us"] = t[lo:hi]
        for n in ("x", "y", "p"):
            out[n] = self._ev[n][a + lo : a + hi]
        _check_sorted("event", out["t_us"], None)
        return out

    def iter_chunks(
        self, period_us: int, t_start_us: int | None = None, t_end_us: int | None = None
    ) -> Iterator[SensorChunk]:
        """Stream the sequence as consecutive windows of ``period_us``; memory stays bounded."""
        if period_us <= 0:
            raise SequenceFormatError("chunk period must be > 0")
        first, last = self.time_range_us()
        t = first if t_start_us is None else t_start_us
        stop = last + 1 if t_end_us is None else t_end_us
        gt = _GroundTruthStream(self._file["ground_truth"]) if self.has_ground_truth else None
        while t < stop:
            t_next = min(t + period_us, stop)
            yield self._chunk(t, t_next, gt)
            t = t_next

    def _chunk(self, t0: int, t1: int, gt: _GroundTruthStream | None) -> SensorChunk:
        f0, f1 = np.searchsorted(self.radar_frame_t_us, [t0, t1], side="left")
        frames = [self.radar_frame(i) for i in range(int(f0), int(f1))]
        i0, i1 = self._imu_t.searchsorted(t0), self._imu_t.searchsorted(t1)
        accel = self._accel[i0:i1] if self._accel is not None else None
        imu = ImuSamples(self._imu_t[i0:i1], self._gyro[i0:i1], accel)
        poses = gt.between(t0, t1) if gt is not None else np.zeros(0, dtype=POSE2_DTYPE)
        gray = None
        if self.has_frames:
            j0, j1 = (int(v) for v in np.searchsorted(self.frame_t_us, [t0, t1], side="left"))
            gray = GrayFrames(self.frame_t_us[j0:j1], self._images[j0:j1])
        return SensorChunk(t0, t1, self.read_events(t0, t1), frames, imu, poses, gray)

    def summary(self) -> SequenceSummary:
        """Counts, duration and rates of every stream."""
        t0, t1 = self.time_range_us()
        duration_s = (t1 - t0) * 1e-6

        def rate(n: int, t: np.ndarray | None = None) -> float:
            span = (t[-1] - t[0]) * 1e-6 if t is not None and t.size > 1 else duration_s
            return (n - 1) / span if span > 0 and n > 1 else 0.0

        n_det = int(self.radar_frame_offsets[-1])
        imu_span = np.array([self._imu_t.first, self._imu_t.last]) if len(self._imu_t) else None
        return SequenceSummary(
            path=str(self.path),
            name=self.meta.name,
            source=self.meta.source,
            duration_s=duration_s,
            t_start_us=t0,
            t_end_us=t1,
            n_events=self.n_events,
            n_radar_frames=int(self.radar_frame_t_us.size),
            n_radar_detections=n_det,
            n_gyro=len(self._imu_t),
            has_accelerometer=self._accel is not None,
            has_ground_truth=bool(self.has_ground_truth),
            n_ground_truth=int(self._file["ground_truth/t_us"].shape[0])
            if self.has_ground_truth
            else 0,
            has_frames=bool(self.has_frames),
            n_frames=int(self.frame_t_us.size),
            sensor_width=self.meta.sensor_width,
            sensor_height=self.meta.sensor_height,
            event_rate_hz=self.n_events / duration_s if duration_s > 0 else 0.0,
            radar_rate_hz=rate(int(self.radar_frame_t_us.size), self.radar_frame_t_us),
            gyro_rate_hz=rate(len(self._imu_t), imu_span),
        )

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> SequenceReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
