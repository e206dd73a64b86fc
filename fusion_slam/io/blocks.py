"""Forward-streaming reads of chunked HDF5 datasets with memory that does not grow.

HDF5's own chunk cache keeps resident memory rising with every chunk a long read visits (measured
with h5py 3.16 / HDF5 2.0 on a 26-minute sequence: about 0.3 MB per chunk of 40-detection radar
reads, +36 MB over the flight, none of it Python objects and none returned by ``malloc_trim``), and
with the cache off every small read decompresses a whole chunk again (10x slower). So files are
opened with the cache off (:data:`NO_CHUNK_CACHE`) and each streamed dataset is read through a
:class:`BlockColumn`, which holds the whole chunks covering the last request and decompresses
each chunk once while reads move forward. A sorted time column is searched through a
:class:`SortedTimes`, which holds one timestamp per chunk instead of the column.
"""

from __future__ import annotations

import h5py
import numpy as np

NO_CHUNK_CACHE = {"rdcc_nbytes": 0}  # h5py.File keyword arguments: HDF5 chunk cache off
_MAX_HELD_CHUNKS = 4  # longer requests bypass the held block


class BlockColumn:
    """Row slices of ``dataset`` (1-D or 2-D, chunked along rows) served from whole chunks.

    ``column[a:b]`` returns a copy of rows ``a:b`` (step 1); ``column[i]`` and slices longer than
    :data:`_MAX_HELD_CHUNKS` chunks are read directly. Memory: at most that many chunks, plus the
    request itself."""

    def __init__(self, dataset: h5py.Dataset):
        self._ds = dataset
        self.shape = dataset.shape
        self.dtype = dataset.dtype
        n = int(dataset.shape[0])
        self.chunk_rows = int(dataset.chunks[0]) if dataset.chunks else max(n, 1)
        self._lo = 0
        self._block = np.zeros((0, *dataset.shape[1:]), dtype=dataset.dtype)

    def __len__(self) -> int:
        return int(self.shape[0])

    def __getitem__(self, index):
        if not isinstance(index, slice):
            return self._ds[index]
        a, b, step = index.indices(int(self.shape[0]))
        if step != 1:
            raise ValueError("BlockColumn reads contiguous row slices only")
        if b <= a:
            return np.zeros((0, *self.shape[1:]), dtype=self.dtype)
        hi = self._lo + self._block.shape[0]
        if not (self._lo <= a and b <= hi):
            if b - a > (_MAX_HELD_CHUNKS - 1) * self.chunk_rows:  # a bulk read, not streaming
                return self._ds[a:b]
            self._load(a, b)
        return self._block[a - self._lo : b - self._lo].copy()

    def _load(self, a: int, b: int) -> None:
        """Hold the whole chunks covering rows ``a:b``, keeping the part already in memory."""
        lo = a // self.chunk_rows * self.chunk_rows
        new_hi = min(int(self.shape[0]), -(-b // self.chunk_rows) * self.chunk_rows)
        hi = self._lo + self._block.shape[0]
        if self._lo <= lo < hi:  # moving forward: keep the chunks already decompressed
            kept = self._block[lo - self._lo :]
            self._block = np.concatenate([kept, self._ds[hi:new_hi]]) if new_hi > hi else kept
        else:
            self._block = self._ds[lo:new_hi]
        self._lo = lo


class UnsortedTimesError(ValueError):
    """A time column that should be sorted is not."""


class SortedTimes:
    """A sorted 1-D int64 time column, searched without holding it: the first time of every
    chunk (``stride`` rows) stays in memory, the rows between are read through a
    :class:`BlockColumn`. Opening reads the column once, in blocks of ``check_rows`` (small:
    a large temporary block stays resident), to check that it is sorted
    (:class:`UnsortedTimesError` otherwise)."""

    def __init__(self, dataset: h5py.Dataset, check_rows: int = 1 << 16):
        self.column = BlockColumn(dataset)
        self._n = len(self.column)
        self.stride = self.column.chunk_rows
        marks, last = [], None
        step = max(self.stride, check_rows // self.stride * self.stride)
        for a in range(0, self._n, step):
            t = dataset[a : a + step]
            if np.any(np.diff(t) < 0) or (last is not None and t[0] < last):
                raise UnsortedTimesError("timestamps are not sorted")
            marks.append(t[:: self.stride].copy())  # (a view would keep the block)
            last = t[-1]
        self._marks = np.concatenate(marks) if marks else np.zeros(0, dtype=np.int64)
        self._span_k, self._span = -1, self._marks[:0]  # the rows between two marks, last read
        self.first = int(self._marks[0]) if self._n else None
        self.last = int(last) if self._n else None

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, index: slice) -> np.ndarray:
        return self.column[index]

    def searchsorted(self, value: int, side: str = "left") -> int:
        """``np.searchsorted(column, value, side)``, reading at most one chunk of the column."""
        k = int(np.searchsorted(self._marks, value, side=side))
        if k == 0:
            return 0  # every mark (the first time included) is past ``value``
        # rows up to mark k-1 fall before ``value``, rows from mark k on do not
        lo = (k - 1) * self.stride + 1
        if k != self._span_k:  # streaming searches stay in one span for many calls
            self._span_k, self._span = k, self.column[lo : min(k * self.stride, self._n)]
        return lo + int(np.searchsorted(self._span, value, side=side))


__all__ = ["NO_CHUNK_CACHE", "BlockColumn", "SortedTimes", "UnsortedTimesError"]
