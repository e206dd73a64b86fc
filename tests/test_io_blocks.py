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


@pytest.mark.parametrize("chunk", [None, 1, 7, 256])
def test_sorted_times_search_matches_numpy(tmp_path, chunk):
    """SortedTimes.searchsorted equals np.searchsorted on the column, both sides, with repeated
    times, values before the first and after the last, and on chunked or contiguous data."""
    from fusion_slam.io.blocks import SortedTimes

    rng = np.random.default_rng(5)
    t = np.sort(rng.integers(0, 5_000, size=3_000)).astype(np.int64)  # many repeats
    with h5py.File(tmp_path / "t.h5", "w") as f:
        f.create_dataset("t", data=t, chunks=(chunk,) if chunk else None)
    with h5py.File(tmp_path / "t.h5", "r", **NO_CHUNK_CACHE) as f:
        times = SortedTimes(f["t"], check_rows=1000)  # the sortedness pass in several blocks
        assert len(times) == t.size and (times.first, times.last) == (t[0], t[-1])
        values = np.concatenate([[-5, t[0], t[-1], t[-1] + 1], rng.integers(-10, 5_010, 500)])
        for side in ("left", "right"):
            for v in np.sort(values):  # forward, as the reader searches
                assert times.searchsorted(int(v), side) == np.searchsorted(t, v, side)
            for v in values:  # any order
                assert times.searchsorted(int(v), side) == np.searchsorted(t, v, side)
        assert np.array_equal(times[10:2_000], t[10:2_000])


def test_sorted_times_rejects_unsorted(tmp_path):
    from fusion_slam.io.blocks import SortedTimes, UnsortedTimesError

    t = np.arange(5_000, dtype=np.int64)
    t[4_321] = 3  # inside a later check block
    with h5py.File(tmp_path / "t.h5", "w") as f:
        f.create_dataset("t", data=t, chunks=(64,))
    with h5py.File(tmp_path / "t.h5", "r") as f, pytest.raises(UnsortedTimesError):
        SortedTimes(f["t"], check_rows=1000)
