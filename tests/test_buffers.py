"""The doubling buffer helper shared by the pose graph, the proposer, the map and the odometry,
and the hand-off log of the back-ends."""

import numpy as np
import pytest

from fusion_slam.buffers import grown


def test_grown_keeps_rows_and_doubles():
    a = np.arange(6, dtype=np.int64).reshape(3, 2)
    assert grown(a, 3) is a  # room enough: the same array
    b = grown(a, 4, minimum=1)
    assert b.shape == (6, 2) and b.dtype == a.dtype  # doubled
    assert np.array_equal(b[:3], a) and not b[3:].any()
    c = grown(a, 20)
    assert c.shape == (64, 2)  # the minimum capacity
    d = grown(np.zeros(0, dtype=[("t_us", np.int64), ("x_m", np.float64)]), 1, minimum=8)
    assert d.shape == (8,) and d.dtype.names == ("t_us", "x_m")


def test_appending_through_grown_is_amortised():
    """10,000 appends copy the buffer only about log2(10,000 / 64) times."""
    buf, copies = np.zeros(0), 0
    for n in range(10_000):
        new = grown(buf, n + 1)
        copies += new is not buf
        buf = new
        buf[n] = n
    assert np.array_equal(buf[:10_000], np.arange(10_000)) and copies <= 10


def test_hand_off_log_keeps_absolute_indices():
    from fusion_slam.buffers import HandOffLog

    log: HandOffLog[int] = HandOffLog()
    for k in range(5):
        log.append(k)
    assert len(log) == 5 and log.since(2) == [2, 3, 4]
    log.forget(3)
    assert len(log) == 5 and log.since(3) == [3, 4] and log.since(5) == []
    log.append(5)
    assert log.since(4) == [4, 5]
    log.forget(1)  # already gone: nothing changes
    assert log.since(3) == [3, 4, 5]
    with pytest.raises(ValueError, match="handed off"):
        log.since(2)
    log.forget(100)
    assert len(log) == 6 and log.since(6) == []
