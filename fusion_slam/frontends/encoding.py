"""Spike encoding of DVS events and radar frames into per-bin binary input vectors.

A spike list over ``n_bins`` bins is CSR-like: the active (unique, sorted) input indices of bin
``k`` are ``indices[indptr[k]:indptr[k + 1]]``.

DVS (Section III-A): events are binned in ``bin_us`` bins and pooled to ``rows x cols`` by integer
scaling of the coordinates, ``col = x * cols // width``, ``row = y * rows // height`` (so a
86 x 65 sensor maps one-to-one onto the 86 x 65 grid, a 240 x 180 DAVIS by blocks of about 2.8 x
2.8 pixels). A pooled pixel spikes in a bin if its block received at least one event of that
polarity; ON (p = +1) and OFF (p = -1) events make two separate spike vectors. Flat index
``row * cols + col``. Events outside the sensor are dropped.

Radar (eqs. (6) `quantrad`, (7) `assignrad`): a detection ``(x_m, y_m)`` in the TI frame
(x lateral, right positive; y forward) lights pixel
``Q_x = floor((W_r - 1) (x_m + max_x / 2) / max_x)``, ``Q_y = floor((H_r - 1) y_m / max_y)``: the
signed lateral coordinate is shifted so that ``x_m in [-max_x / 2, max_x / 2)`` covers
``[0, W_r - 1)``, and ``y_m in [0, max_y)`` covers ``[0, H_r - 1)``; detections outside these
intervals are dropped. As eq. (6) `quantrad` is written with ``W_r - 1`` and ``H_r - 1``, the last
column and row are reached only at the excluded upper edges (x = max_x / 2, y = max_y) and stay
dark; x = 0 falls on the boundary between columns 6 and 7 of 15, which keeps left and right
symmetric (7 columns each). Flat index ``Q_y * W_r + Q_x``.

Radar holding: the image of a frame at ``t_f`` is presented in every bin whose end is after
``t_f`` (the bin containing ``t_f`` first), and held until the next frame's first bin, or for at
most ``hold_bins = round(frame_period / bin)`` bins when a frame period is given (10 bins at 20 Hz,
8 at 25 Hz with 5 ms bins), so a dropped frame does not freeze the last image for ever. When two
frames fall in one bin, the later one wins.
"""

from __future__ import annotations

import numpy as np

from fusion_slam.frontends.errors import FrontendError
from fusion_slam.types import RadarFrame


def _sorted_unique(keys: np.ndarray) -> np.ndarray:
    """``np.unique(keys)`` of a 1D integer array by one sort (numpy 2's hashing ``unique`` is ~8x
    slower on the 10^2-10^4 keys of one chunk)."""
    s = np.sort(keys)
    if s.size < 2:
        return s
    keep = np.empty(s.size, dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


def _csr_from_keys(keys: np.ndarray, n_inputs: int, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique ``bin * n_inputs + index`` keys -> (indptr, indices)."""
    keys = _sorted_unique(keys)
    bins = keys // n_inputs
    indices = (keys - bins * n_inputs).astype(np.int64)
    indptr = np.searchsorted(bins, np.arange(n_bins + 1), side="left").astype(np.int64)
    return indptr, indices


def pool_index(
    x: np.ndarray, y: np.ndarray, width: int, height: int, rows: int, cols: int
) -> np.ndarray:
    """Flat pooled index ``row * cols + col`` of sensor pixels (x column, y row)."""
    col = x.astype(np.int64) * cols // width
    row = y.astype(np.int64) * rows // height
    return row * cols + col


def encode_dvs(
    events: np.ndarray,
    t0_us: int,
    n_bins: int,
    bin_us: int,
    width: int,
    height: int,
    rows: int,
    cols: int,
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Spike lists (ON, OFF) of the events in bins ``[t0 + k bin, t0 + (k + 1) bin)``, k < n_bins.

    ``events`` is an :data:`~fusion_slam.types.EVENT_DTYPE` array; events outside the bins or the
    sensor are ignored. Returns ``((indptr, indices) ON, (indptr, indices) OFF)``.
    """
    n_in = rows * cols
    t = events["t_us"].astype(np.int64)
    x = events["x"].astype(np.int64)
    y = events["y"].astype(np.int64)
    k = (t - int(t0_us)) // int(bin_us)
    keep = (k >= 0) & (k < n_bins) & (x < width) & (y < height)
    idx = pool_index(x[keep], y[keep], width, height, rows, cols)
    keys = k[keep] * n_in + idx
    on = events["p"][keep] > 0
    return _csr_from_keys(keys[on], n_in, n_bins), _csr_from_keys(keys[~on], n_in, n_bins)


def radar_image_indices(
    detections: np.ndarray, width: int, height: int, max_x_m: float, max_y_m: float
) -> np.ndarray:
    """Sorted unique flat pixel indices ``Q_y * W_r + Q_x`` lit by one frame's detections."""
    x = detections["x_m"].astype(np.float64)
    y = detections["y_m"].astype(np.float64)
    keep = (x >= -max_x_m / 2) & (x < max_x_m / 2) & (y >= 0.0) & (y < max_y_m)
    qx = np.floor((width - 1) * (x[keep] + max_x_m / 2) / max_x_m).astype(np.int64)
    qy = np.floor((height - 1) * y[keep] / max_y_m).astype(np.int64)
    qx = np.clip(qx, 0, width - 1)  # guards float rounding at the upper edge
    qy = np.clip(qy, 0, height - 1)
    return _sorted_unique(qy * width + qx)


class RadarEncoder:
    """Turns radar frames into per-bin spike lists, holding each image (see module docstring).

    State: the last frame's image and its remaining hold; frames must arrive in time order.
    """

    @classmethod
    def from_config(cls, config, frame_period_us: int | None) -> RadarEncoder:
        """The encoder of a :class:`~fusion_slam.config.frontend.FrontendConfig`'s radar image
        (``radar_width`` x ``radar_height`` cells over ``radar_max_x_m`` / ``radar_max_y_m``)."""
        return cls(
            config.radar_width,
            config.radar_height,
            config.radar_max_x_m,
            config.radar_max_y_m,
            config.bin_us,
            frame_period_us,
        )

    def __init__(
        self,
        width: int,
        height: int,
        max_x_m: float,
        max_y_m: float,
        bin_us: int,
        frame_period_us: int | None,
    ) -> None:
        if frame_period_us is not None and frame_period_us <= 0:
            raise FrontendError(f"radar_frame_period_us must be > 0, got {frame_period_us}")
        self.width = int(width)
        self.height = int(height)
        self.max_x_m = float(max_x_m)
        self.max_y_m = float(max_y_m)
        self.bin_us = int(bin_us)
        self.hold_bins = (
            None if frame_period_us is None else max(1, int(round(frame_period_us / bin_us)))
        )
        self._image = np.zeros(0, dtype=np.int64)
        self._left = 0  # bins the current image is still shown (ignored when hold_bins is None)

    @property
    def n_inputs(self) -> int:
        """``W_r * H_r``."""
        return self.width * self.height

    def encode(
        self, frames: list[RadarFrame], t0_us: int, n_bins: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Spike list of bins ``[t0 + k bin, t0 + (k + 1) bin)``, k < n_bins.

        ``frames`` are the frames with ``t_us < t0 + n_bins * bin`` not yet encoded (in order).
        """
        first_bin = np.array(
            [max(0, (int(f.t_us) - int(t0_us)) // self.bin_us) for f in frames], dtype=np.int64
        )
        if first_bin.size and np.any(first_bin >= n_bins):
            raise FrontendError("radar frame after the encoded bins (internal buffering error)")
        counts = np.zeros(n_bins, dtype=np.int64)
        pieces: list[np.ndarray] = []
        j = 0
        for k in range(n_bins):
            while j < len(frames) and first_bin[j] == k:
                det = frames[j].detections
                self._image = radar_image_indices(
                    det, self.width, self.height, self.max_x_m, self.max_y_m
                )
                self._left = self.hold_bins or 0
                j += 1
            if self.hold_bins is None or self._left > 0:
                pieces.append(self._image)
                counts[k] = self._image.size
                self._left -= 1
        indptr = np.zeros(n_bins + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        indices = np.concatenate(pieces) if pieces else np.zeros(0, dtype=np.int64)
        return indptr, indices.astype(np.int64)
