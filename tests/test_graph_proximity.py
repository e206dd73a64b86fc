"""The back-end's own proximity proposals (``graph.loop.proximity_*``): with no front-end
proposal at all, revisits are found from the estimate and its uncertainty, verified, and close
the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import graph_config
from test_graph_pose_graph import ODO_SIGMAS, ate, in_first_frame, odometry, scan, truth_loop

from fusion_slam.config import ConfigError
from fusion_slam.graph.pose_graph import GtsamBackend
from fusion_slam.types import Keyframe


@pytest.fixture(scope="module")
def loop_world():
    rng = np.random.default_rng(11)
    truth = truth_loop(1.6)
    scans = [scan(p, rng) for p in truth]
    rel = odometry(truth, rng, yaw_bias=0.002)
    return truth, rel, scans


def fly(truth, rel, scans, every_nodes: int) -> GtsamBackend:
    """Feed every keyframe (0.1 s apart) and an empty proposal list after each, as the
    pipeline does when the front-end proposes nothing."""
    config = graph_config(reuse={"radius_m": 0.0}, loop={"proximity_every_nodes": every_nodes})
    b = GtsamBackend(config)
    cov = np.diag(ODO_SIGMAS**2)
    for k in range(truth.shape[0]):
        delta = np.zeros(3) if k == 0 else rel[k - 1]
        b.add_keyframe(Keyframe(k * 100_000, delta, cov, None, scans[k]))
        b.add_proposals([])
    return b


def test_proximity_proposals_close_the_loop_without_front_end_proposals(loop_world):
    truth, rel, scans = loop_world
    local = in_first_frame(truth)
    off = fly(truth, rel, scans, every_nodes=0)
    on = fly(truth, rel, scans, every_nodes=3)
    assert not off.closure_log()  # nothing proposed, nothing verified
    log = on.closure_log()
    assert log and all(math.isnan(d.score) for d in log)  # the back-end's own proposals
    accepted = [d for d in log if d.accepted]
    assert accepted
    for d in accepted:  # every accepted closure joins two visits of the same place
        assert np.hypot(*(local[d.query, :2] - local[d.match, :2])) < 1.0
        assert d.query - d.match >= 100  # at least proximity_min_gap_s (10 s) apart
    assert all(d.query % 3 == 0 for d in log)  # every proximity_every_nodes-th keyframe
    assert ate(on.node_poses(), local) < 0.5 * ate(off.node_poses(), local)


def test_no_proximity_proposal_before_the_minimum_gap(loop_world):
    truth, rel, scans = loop_world
    n = 95  # 9.5 s of keyframes: every place is younger than proximity_min_gap_s
    b = fly(truth[:n], rel[: n - 1], scans[:n], every_nodes=1)
    assert not b.closure_log()


@pytest.mark.parametrize(
    "field, value",
    [("proximity_every_nodes", -1), ("proximity_max_yaw_deg", 0.0), ("proximity_min_gap_s", -1.0)],
)
def test_bad_proximity_settings_name_the_setting(field, value):
    with pytest.raises(ConfigError, match=f"graph.loop.{field}"):
        graph_config(loop={field: value})
