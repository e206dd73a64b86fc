"""Append-only buffers: numpy arrays that grow by doubling (amortised O(1) appends on long
flights) and logs whose handed-off head can be dropped."""

from __future__ import annotations

from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


def grown(a: np.ndarray, rows: int, minimum: int = 64) -> np.ndarray:
    """``a`` itself if it has at least ``rows`` rows, else a copy of it with room for
    ``max(rows, 2 * len(a), minimum)`` rows (the new rows are zero; dtype and row shape kept)."""
    if rows <= a.shape[0]:
        return a
    out = np.zeros((max(rows, 2 * a.shape[0], minimum),) + a.shape[1:], dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


class HandOffLog(Generic[T]):
    """An append-only log with absolute indices whose oldest entries can be dropped once a
    consumer has taken them (a long flight streams its logs to disk instead of keeping them)."""

    def __init__(self) -> None:
        self._items: list[T] = []
        self._base = 0  # absolute index of self._items[0]

    def __len__(self) -> int:
        """Entries appended so far, dropped ones included."""
        return self._base + len(self._items)

    def append(self, item: T) -> None:
        self._items.append(item)

    def since(self, start: int = 0) -> list[T]:
        """The entries from absolute index ``start`` on; ``ValueError`` if some were dropped."""
        if start < self._base:
            raise ValueError(
                f"log entries before {self._base} were handed off (asked from {start})"
            )
        return self._items[start - self._base :]

    def forget(self, before: int) -> None:
        """Drop the entries before absolute index ``before``."""
        k = min(max(int(before) - self._base, 0), len(self._items))
        del self._items[:k]
        self._base += k


__all__ = ["HandOffLog", "grown"]
