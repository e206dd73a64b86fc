"""Correlative scan matching of two planar radar submaps (Olson 2009, "Real-time correlative scan
matching"): an exhaustive search over a window of rotations and translations, used to seed ICP
and to detect *aliased* matches before a loop closure is accepted.

The target points become a likelihood field on a grid (``resolution_m``): exp(-d^2 / 2 sigma^2)
of the distance d to the nearest target point (``scipy.ndimage.distance_transform_edt``). For each
rotation on the grid, the rotated source points are rasterised and cross-correlated with the
field by FFT (``scipy.fft``; the field's transform is shared by all rotations): the score of a hypothesis is the mean field value at
the moved source points (1 = every point on a target point, 0 = none near). Hypotheses are
(x, y, yaw): the source frame's pose in the target frame, as ``relative_pose`` returns.

Ambiguity: besides the best hypothesis, the search reports the best one whose translation is at
least ``separation_m`` away from it (any rotation). In a warehouse the next aisle (one rack pitch
over) or a shift along a featureless aisle fits almost as well as the truth; a second peak close
to the first in score means geometry cannot tell the places apart.

Spread: the translations of the best rotation's hypotheses that score at least ``near_ratio`` x
the best are the poses the submaps cannot tell apart from the best; taken as a uniform
posterior over that set, their covariance (plus the grid's own resolution^2 / 12 per axis) is
the registration's position covariance. An unambiguous place gives a blob of a few cells; a
corridor or the trail of floor clutter along a path a long thin ridge, which determines the
position across it and not along it (Olson 2009, sec. IV-C, computes the covariance from the
whole score surface; the uniform set is the same idea with the ambiguity ratio as its one
threshold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sp_fft
from scipy import ndimage

from fusion_slam import FusionSlamError


class CorrelativeError(FusionSlamError):
    """Bad correlative-search settings or input."""


@dataclass(frozen=True)
class CorrelativeResult:
    """Best hypothesis ``best_xyyaw`` with ``best_score``; ``second_xyyaw`` / ``second_score``:
    the best hypothesis at least the separation away in translation (score 0 when the window
    holds none). ``ambiguity`` = second / best score (0 .. 1; 1 = two equally good places).
    ``spread_cov_xy``: the (2, 2) covariance (m^2, target frame) of the near-best translations
    (module docstring); ``yaw_spread_rad``: the RMS offset from the best yaw of the rotations
    whose best translation is near-best, plus a uniform step's variance (rad)."""

    best_xyyaw: np.ndarray
    best_score: float
    second_xyyaw: np.ndarray
    second_score: float
    spread_cov_xy: np.ndarray
    yaw_spread_rad: float = float("nan")

    @property
    def ambiguity(self) -> float:
        return self.second_score / self.best_score if self.best_score > 0 else 1.0


def likelihood_field(
    points_xy: np.ndarray, origin_xy: np.ndarray, shape: tuple[int, int], resolution_m: float,
    sigma_m: float,
) -> np.ndarray:  # fmt: skip
    """(rows = x cells, cols = y cells) field exp(-d^2 / 2 sigma^2) of the distance d (m) from
    each cell centre to the nearest of ``points_xy`` (cell (0, 0) starts at ``origin_xy``)."""
    occupied = np.ones(shape, dtype=bool)
    idx = np.floor((points_xy - origin_xy) / resolution_m).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
    occupied[idx[inside, 0], idx[inside, 1]] = False
    d_m = ndimage.distance_transform_edt(occupied) * resolution_m
    return np.exp(-0.5 * (d_m / sigma_m) ** 2)


def _rotate(points_xy: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return points_xy @ np.array([[c, s], [-s, c]])


def correlative_search(
    src_xy: np.ndarray,
    dst_xy: np.ndarray,
    seed_xyyaw: np.ndarray,
    *,
    window_m: float,
    yaw_window_rad: float,
    yaw_step_rad: float,
    resolution_m: float,
    sigma_m: float,
    separation_m: float,
    near_ratio: float,
) -> CorrelativeResult:
    """Exhaustive search for the pose of the source points ``src_xy`` (k, 2) in the frame of
    ``dst_xy`` (m, 2) within ``window_m`` (m, per axis) and ``yaw_window_rad`` of ``seed_xyyaw``,
    in steps of ``yaw_step_rad`` on a grid of ``resolution_m`` (a likelihood field of Gaussian
    ``sigma_m``); the second-best pose is the best at least ``separation_m`` from the best, the
    spread that of the best rotation's hypotheses scoring ``near_ratio`` x the best or more."""
    src_xy = np.asarray(src_xy, dtype=np.float64).reshape(-1, 2)
    dst_xy = np.asarray(dst_xy, dtype=np.float64).reshape(-1, 2)
    seed = np.asarray(seed_xyyaw, dtype=np.float64).reshape(3)
    if min(window_m, resolution_m, sigma_m, yaw_step_rad) <= 0 or yaw_window_rad < 0:
        raise CorrelativeError("correlative search windows, steps and sigma must be > 0")
    if not 0.0 < near_ratio <= 1.0:
        raise CorrelativeError(f"near_ratio must be in (0, 1], got {near_ratio}")
    if src_xy.shape[0] == 0 or dst_xy.shape[0] == 0:
        raise CorrelativeError("correlative search needs points in both submaps")
    if not (
        np.all(np.isfinite(src_xy)) and np.all(np.isfinite(dst_xy)) and np.all(np.isfinite(seed))
    ):
        raise CorrelativeError("correlative search input contains NaN")
    # field over the target, padded so that a source point up to 3 sigma off still scores
    pad = 3.0 * sigma_m
    reach = window_m + float(np.sqrt((src_xy**2).sum(axis=1).max())) + pad
    lo, hi = dst_xy.min(axis=0), dst_xy.max(axis=0)
    if np.any(seed[:2] + reach < lo) or np.any(seed[:2] - reach > hi):
        raise CorrelativeError("the search window does not overlap the target submap")
    origin = lo - pad
    shape = tuple(np.ceil((hi + pad - origin) / resolution_m).astype(int) + 1)
    field = likelihood_field(dst_xy, origin, shape, resolution_m, sigma_m)
    n_src = src_xy.shape[0]
    n_half = int(math.floor(yaw_window_rad / yaw_step_rad))
    yaws = seed[2] + yaw_step_rad * np.arange(-n_half, n_half + 1)
    moved_all = [_rotate(src_xy, yaw) for yaw in yaws]
    s_origins = [np.floor(m.min(axis=0) / resolution_m) * resolution_m for m in moved_all]
    s_shape = np.max(
        [np.floor((m - o) / resolution_m).max(axis=0) + 1 for m, o in zip(moved_all, s_origins)],
        axis=0,
    ).astype(int)
    # corr[m] (linear correlation) places raster cell u on field cell m - (s_shape - 1) + u:
    # translation t = origin - s_origin + (m - s_shape + 1) * resolution (the half-cell offsets
    # cancel); per rotation, the rows / columns of the window around the seed
    full = np.array(shape) + s_shape - 1
    spans = []  # (rotation, tx, ty, ix, iy) per rotation whose window is not empty
    for r, s_origin in enumerate(s_origins):
        tx = origin[0] - s_origin[0] + (np.arange(full[0]) - s_shape[0] + 1) * resolution_m
        ty = origin[1] - s_origin[1] + (np.arange(full[1]) - s_shape[1] + 1) * resolution_m
        ix = np.flatnonzero(np.abs(tx - seed[0]) <= window_m)
        iy = np.flatnonzero(np.abs(ty - seed[1]) <= window_m)
        if ix.size and iy.size:
            spans.append((r, tx, ty, ix, iy))
    if not spans:
        raise CorrelativeError("the search window does not overlap the target submap")
    # The correlation by FFT is circular: with length L per axis, index m also receives the
    # linear terms m + jL. Only the window's rows a..b are read, so L > max(full - 1 - a, b)
    # keeps them exact (the rest of the output is never looked at): about 2 / 3 of the
    # linear length per axis, and never shorter than the field or the raster (rfft2 would crop
    # them). The field's transform is shared by every rotation.
    first = np.array([(ix[0], iy[0]) for *_, ix, iy in spans]).min(axis=0)  # a per axis
    last = np.array([(ix[-1], iy[-1]) for *_, ix, iy in spans]).max(axis=0)  # b per axis
    lengths = np.max([full - first, last + 1, shape, s_shape], axis=0)
    fast = tuple(sp_fft.next_fast_len(int(n), real=True) for n in lengths)
    field_f = sp_fft.rfft2(field, fast)
    best_per_yaw = []  # (score window, tx, ty, yaw) per rotation
    for r, tx, ty, ix, iy in spans:
        cells = np.floor((moved_all[r] - s_origins[r]) / resolution_m).astype(np.int64)
        # the raster flipped in both axes, so that the convolution is a correlation
        flat = (s_shape[0] - 1 - cells[:, 0]) * s_shape[1] + (s_shape[1] - 1 - cells[:, 1])
        raster = np.bincount(flat, minlength=s_shape[0] * s_shape[1]).reshape(s_shape)
        corr = sp_fft.irfft2(field_f * sp_fft.rfft2(raster, fast), fast)
        window = corr[ix[0] : ix[-1] + 1, iy[0] : iy[-1] + 1] / n_src
        best_per_yaw.append((window, tx[ix], ty[iy], float(yaws[r])))
    # best overall
    peaks = np.array([m[0].max() for m in best_per_yaw])  # best score per rotation
    k_best = int(np.argmax(peaks))
    scores, tx, ty, yaw = best_per_yaw[k_best]
    i, j = np.unravel_index(int(np.argmax(scores)), scores.shape)
    best = np.array([tx[i], ty[j], yaw])
    best_score = float(scores[i, j])
    spread = _spread_cov(scores, tx, ty, near_ratio * best_score, resolution_m)
    near_yaws = np.array([m[3] for m in best_per_yaw])[peaks >= near_ratio * best_score]
    yaw_spread = math.sqrt(float(np.mean((near_yaws - yaw) ** 2)) + yaw_step_rad**2 / 12.0)
    # best hypothesis at least separation_m away in translation
    second_score, second = 0.0, np.full(3, np.nan)
    for scores, tx, ty, yaw in best_per_yaw:
        far = np.hypot(tx[:, None] - best[0], ty[None, :] - best[1]) >= separation_m
        if not far.any():
            continue
        masked = np.where(far, scores, -np.inf)
        i, j = np.unravel_index(int(np.argmax(masked)), masked.shape)
        if masked[i, j] > second_score:
            second_score, second = float(masked[i, j]), np.array([tx[i], ty[j], yaw])
    return CorrelativeResult(best, best_score, second, second_score, spread, yaw_spread)


def _spread_cov(
    scores: np.ndarray, tx: np.ndarray, ty: np.ndarray, threshold: float, resolution_m: float
) -> np.ndarray:
    """(2, 2) covariance of the translations (``tx`` rows, ``ty`` columns) whose score is at
    least ``threshold``, each weighted alike, plus ``resolution_m``^2 / 12 per axis (a uniform
    cell)."""
    i, j = np.nonzero(scores >= threshold)
    xy = np.stack([tx[i], ty[j]], axis=1)
    cov = np.cov(xy, rowvar=False, bias=True) if xy.shape[0] > 1 else np.zeros((2, 2))
    return cov + np.eye(2) * resolution_m**2 / 12.0


__all__ = ["CorrelativeError", "CorrelativeResult", "correlative_search", "likelihood_field"]
