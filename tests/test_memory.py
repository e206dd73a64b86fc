"""Handing freed heap pages back to the OS (fusion_slam.memory)."""

from __future__ import annotations

import platform

import numpy as np

from fusion_slam.memory import release_free_memory


def _rss_kb() -> int | None:
    try:
        with open("/proc/self/status") as fh:
            return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS"))
    except (OSError, StopIteration):
        return None


def test_release_returns_freed_pages_on_glibc():
    """On glibc the freed holes between live blocks go back to the OS; elsewhere it is a no-op."""
    if platform.libc_ver()[0] != "glibc" or _rss_kb() is None:
        assert release_free_memory() in (True, False)
        return
    # 40 MB in 64 kB blocks (below the mmap threshold), every other one freed: holes glibc keeps
    blocks = [np.ones(8000) for _ in range(640)]
    del blocks[::2]
    before = _rss_kb()
    assert release_free_memory() is True
    after = _rss_kb()
    print(f"RSS {before / 1024:.1f} -> {after / 1024:.1f} MB")
    assert after < before - 5 * 1024  # at least 5 of the ~20 MB of holes
    del blocks
