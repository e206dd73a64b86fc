"""Append-only numpy buffers that grow by doubling (amortised O(1) appends on long flights)."""

from __future__ import annotations

import numpy as np


def grown(a: np.ndarray, rows: int, minimum: int = 64) -> np.ndarray:
    """``a`` itself if it has at least ``rows`` rows, else a copy of it with room for
    ``max(rows, 2 * len(a), minimum)`` rows (the new rows are zero; dtype and row shape kept)."""
    if rows <= a.shape[0]:
        return a
    out = np.zeros((max(rows, 2 * a.shape[0], minimum),) + a.shape[1:], dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


__all__ = ["grown"]
