"""BlockColumn: whole-chunk forward reads must return exactly what h5py slicing returns."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from fusion_slam.io.blocks import NO_CHUNK_CACHE, BlockColumn


@pytest.fixture
def datasets(tmp_path):
    path = tmp_path / "d.h5"
    rng = np.random.default_rng(3)
    with h5py.File(path, "w") as f:
        f.create_dataset("a", data=rng.normal(size=10_000).astype(np.float32), chunks=(512,))
        f.create_dataset("b", data=rng.normal(size=(3_000, 3)), chunks=(100, 3), compression="gzip")
        f.create_dataset("c", data=np.arange(50, dtype=np.int64))  # contiguous (no chunks)
    f = h5py.File(path, "r", **NO_CHUNK_CACHE)
    yield f
    f.close()


@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_forward_and_random_slices_match_h5py(datasets, name):
    ds = datasets[name]
    col = BlockColumn(ds)
    n = ds.shape[0]
    rng = np.random.default_rng(0)
    a = 0
    requests = []
    while a < n:  # forward streaming with small, uneven windows (the reader's pattern)
        b = min(n, a + int(rng.integers(0, 300)))
        requests.append((a, b))
        a = b
    requests += [tuple(sorted(rng.integers(0, n + 5, size=2))) for _ in range(200)]  # random
    requests += [(0, n), (n - 3, n + 10), (n + 2, n + 9)]  # bulk, past the end, empty
    for a, b in requests:
        got = col[a:b]
        np.testing.assert_array_equal(got, ds[a:b])
        assert got.dtype == ds.dtype
    assert col[int(n // 2)] == pytest.approx(ds[int(n // 2)])
    assert len(col) == n


def test_results_are_copies_and_steps_are_refused(datasets):
    col = BlockColumn(datasets["a"])
    first = col[0:10]
    first[:] = 0.0
    np.testing.assert_array_equal(col[0:10], datasets["a"][0:10])
    with pytest.raises(ValueError, match="contiguous"):
        col[0:10:2]
