"""Forward-streaming reads of chunked HDF5 datasets with memory that does not grow.

HDF5's own chunk cache keeps resident memory rising with every chunk a long read visits (measured
with h5py 3.16 / HDF5 2.0 on a 26-minute sequence: about 0.3 MB per chunk of 40-detection radar
reads, +36 MB over the flight, none of it Python objects and none returned by ``malloc_trim``), and
with the cache off every small read decompresses a whole chunk again (10x slower). So files are
opened with the cache off (:data:`NO_CHUNK_CACHE`) and each streamed dataset is read through a
:class:`BlockColumn`, which holds the whole chunks covering the last request and decompresses
each chunk once while reads move forward.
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
        self._rows = int(dataset.chunks[0]) if dataset.chunks else max(n, 1)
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
            if b - a > (_MAX_HELD_CHUNKS - 1) * self._rows:  # a bulk read, not streaming
                return self._ds[a:b]
            self._load(a, b)
        return self._block[a - self._lo : b - self._lo].copy()

    def _load(self, a: int, b: int) -> None:
        """Hold the whole chunks covering rows ``a:b``, keeping the part already in memory."""
        lo = a // self._rows * self._rows
        new_hi = min(int(self.shape[0]), -(-b // self._rows) * self._rows)
        hi = self._lo + self._block.shape[0]
        if self._lo <= lo < hi:  # moving forward: keep the chunks already decompressed
            kept = self._block[lo - self._lo :]
            self._block = np.concatenate([kept, self._ds[hi:new_hi]]) if new_hi > hi else kept
        else:
            self._block = self._ds[lo:new_hi]
        self._lo = lo


__all__ = ["NO_CHUNK_CACHE", "BlockColumn"]
