"""Handing freed heap memory back to the operating system during long runs.

glibc's allocator keeps the pages of freed blocks that lie between live ones: the many short-lived
arrays of a flight (radar frames, ICP clouds, event blocks) leave such holes, and the resident
size creeps up with flight time although nothing is kept. ``malloc_trim(0)`` returns every whole
free page. Elsewhere (other C libraries, macOS, Windows) this does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _malloc_trim():
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None


def release_free_memory() -> bool:
    """Return the heap's free pages to the OS (glibc ``malloc_trim(0)``); True if it did."""
    trim = _malloc_trim()
    if trim is None:
        return False
    return bool(trim(0))


__all__ = ["release_free_memory"]
