"""benchmarks/sim_realism.py: the per-scan share of level detections."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import sim_realism  # noqa: E402

from fusion_slam.types import RADAR_DETECTION_DTYPE  # noqa: E402


def scan(elevations_deg: list[float], range_m: float = 4.0) -> np.ndarray:
    """Detections straight ahead (y forward in the TI frame) at these elevations."""
    d = np.zeros(len(elevations_deg), dtype=RADAR_DETECTION_DTYPE)
    el = np.radians(elevations_deg)
    d["y_m"] = range_m * np.cos(el)
    d["z_m"] = range_m * np.sin(el)
    return d


def test_level_share_counts_detections_within_ten_degrees_of_boresight():
    frames = [scan([0.0, 5.0, -9.0, -30.0]), scan([]), scan([25.0, -25.0]), scan([1.0])]
    shares = sim_realism.level_shares(frames)
    assert np.allclose(shares, [0.75, 0.0, 1.0])  # the empty scan has no share
    # the bound is the elevation angle, not the height: 11 degrees at 1 m range is level-ish in
    # metres (0.19 m) but not in angle
    assert sim_realism.level_shares([scan([11.0], range_m=1.0)])[0] == 0.0
    assert math.isclose(sim_realism.LEVEL_DEG, 10.0)
