"""Association and the L1 (paper) alignment against evo's Umeyama."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize

from fusion_slam.eval.align import (
    Alignment2D,
    AlignmentError,
    align_l1,
    align_umeyama,
    associate,
    interpolate_poses,
    l1_error,
)
from fusion_slam.types import POSE2_DTYPE, wrap_angle


def _poses(t_us, x, y, yaw) -> np.ndarray:
    out = np.zeros(len(t_us), dtype=POSE2_DTYPE)
    out["t_us"], out["x_m"], out["y_m"], out["yaw_rad"] = t_us, x, y, yaw
    return out


def _walk(rng, n=400) -> np.ndarray:
    return np.cumsum(rng.normal(size=(n, 2)) * 0.2, axis=0)


def test_alignment_value_class():
    a = Alignment2D(3.5, (1.0, -2.0))
    assert -math.pi < a.rotation_rad <= math.pi
    p = np.array([[0.3, -0.7], [2.0, 5.0]])
    np.testing.assert_allclose(a.inverse().apply_xy(a.apply_xy(p)), p, atol=1e-12)
    np.testing.assert_allclose(a.compose(a.inverse()).matrix(), np.eye(3), atol=1e-12)
    assert Alignment2D.from_dict(a.as_dict()) == a
    with pytest.raises(AlignmentError):
        Alignment2D(float("nan"), (0.0, 0.0))
    with pytest.raises(AlignmentError):
        Alignment2D(0.0, (1.0, 2.0, 3.0))


def test_interpolation_unwraps_yaw_and_association_drops_outside():
    gt = _poses([0, 10_000, 20_000], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0], [3.1, -3.1, -3.0])
    mid = interpolate_poses(gt, np.array([5_000]))
    assert mid["x_m"][0] == pytest.approx(0.5)
    # halfway between 3.1 and -3.1 across the +-pi cut is pi, not 0
    assert abs(abs(mid["yaw_rad"][0]) - math.pi) < 1e-9
    est = _poses([-5, 0, 15_000, 20_000, 20_001], [0] * 5, [0] * 5, [0] * 5)
    kept, gt_at = associate(est, gt)
    assert kept["t_us"].tolist() == [0, 15_000, 20_000]
    np.testing.assert_array_equal(gt_at["t_us"], kept["t_us"])
    assert gt_at["x_m"].tolist() == pytest.approx([0.0, 1.5, 2.0])


def test_association_max_gap():
    gt = _poses([0, 10, 1_000_000, 1_000_010], [0, 0, 1, 1], [0] * 4, [0] * 4)
    est = _poses([5, 500_000, 1_000_005], [0] * 3, [0] * 3, [0] * 3)
    kept, _ = associate(est, gt, max_gap_us=100_000)
    assert kept["t_us"].tolist() == [5, 1_000_005]


def test_rigid_copy_gives_zero():
    rng = np.random.default_rng(0)
    gt = _walk(rng)
    truth = Alignment2D(2.2, (4.0, -7.5))
    est = truth.apply_xy(gt)
    a = align_l1(gt, est)
    assert l1_error(gt, est, a) < 1e-9
    assert a.rotation_rad == pytest.approx(truth.rotation_rad, abs=1e-7)
    np.testing.assert_allclose(a.translation_m, truth.translation_m, atol=1e-6)


def test_known_offset_gives_known_mae():
    # a fixed alignment: an offset (dx, dy) costs |dx| + |dy| per pose
    rng = np.random.default_rng(1)
    gt = _walk(rng)
    assert l1_error(gt, gt + [0.3, -0.4], Alignment2D()) == pytest.approx(0.7)
    # an error no rigid motion removes: every ground-truth point seen twice, at +d and -d in x
    y = np.repeat(np.linspace(0.0, 20.0, 100), 2)
    gt = np.column_stack([np.zeros_like(y), y])
    d = 0.25
    est = gt + np.column_stack([np.where(np.arange(y.size) % 2 == 0, d, -d), np.zeros_like(y)])
    est = est + [3.0, -1.0]
    a = align_l1(gt, est)
    assert l1_error(gt, est, a) == pytest.approx(d, abs=1e-6)
    assert a.rotation_rad == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_never_worse_than_umeyama_and_a_true_minimum(seed):
    rng = np.random.default_rng(seed)
    gt = _walk(rng, 300)
    truth = Alignment2D(rng.uniform(-math.pi, math.pi), tuple(rng.normal(size=2) * 5))
    est = truth.apply_xy(gt) + rng.normal(size=gt.shape) * 0.05
    outliers = rng.random(gt.shape[0]) < 0.15
    est[outliers] += rng.normal(size=(int(outliers.sum()), 2)) * 3.0
    a = align_l1(gt, est)
    u = align_umeyama(gt, est)
    cost = l1_error(gt, est, a)
    assert cost <= l1_error(gt, est, u) + 1e-12

    def f(p):
        return l1_error(gt, est, Alignment2D(p[0], (p[1], p[2])))

    # no better point in a small neighbourhood ...
    p0 = np.array([a.rotation_rad, *a.translation_m])
    for d in np.vstack([np.eye(3), -np.eye(3)]) * 1e-4:
        assert f(p0 + d) >= cost - 1e-12
    # ... and independent multi-start Nelder-Mead does not beat it
    for start in [np.array([u.rotation_rad, *u.translation_m])] + [
        np.array([rng.uniform(-3, 3), *rng.normal(size=2) * 5]) for _ in range(3)
    ]:
        res = optimize.minimize(f, start, method="Nelder-Mead", options={"xatol": 1e-9})
        assert cost <= res.fun + 1e-9


def test_umeyama_matches_evo_on_noise_free_data():
    rng = np.random.default_rng(3)
    gt = _walk(rng)
    truth = Alignment2D(-1.0, (2.0, 3.0))
    u = align_umeyama(gt, truth.apply_xy(gt))
    assert u.rotation_rad == pytest.approx(-1.0, abs=1e-9)


def test_bad_inputs():
    with pytest.raises(AlignmentError):
        align_l1(np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(AlignmentError):
        align_l1(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(AlignmentError):
        associate(np.zeros(3, dtype=POSE2_DTYPE), np.zeros(0, dtype=POSE2_DTYPE))
    bad = np.zeros(2, dtype=POSE2_DTYPE)
    bad["t_us"] = [5, 1]
    with pytest.raises(AlignmentError):
        associate(bad, bad)


def test_interpolation_equals_numpy_on_the_unwrapped_yaw():
    """Interpolating each query between its neighbours gives np.interp's x, y and unwrapped yaw
    (clamped outside the span, the first of duplicate timestamps kept)."""
    rng = np.random.default_rng(3)
    for trial in range(100):
        n = int(rng.integers(1, 40))
        ref = np.zeros(n, dtype=POSE2_DTYPE)
        ref["t_us"] = np.sort(rng.integers(0, 10_000_000, n))
        if trial % 3 == 0 and n > 2:
            ref["t_us"][1] = ref["t_us"][0]
        ref["x_m"], ref["y_m"] = rng.normal(0.0, 5.0, (2, n))
        ref["yaw_rad"] = wrap_angle(np.cumsum(rng.normal(0.0, 1.0, n)))
        t = rng.integers(-1_000_000, 11_000_000, 50)
        got = interpolate_poses(ref, t)
        t_ref, first = np.unique(ref["t_us"], return_index=True)
        tf, tr = (t - t_ref[0]).astype(float), (t_ref - t_ref[0]).astype(float)
        for name in ("x_m", "y_m"):
            np.testing.assert_allclose(got[name], np.interp(tf, tr, ref[name][first]), atol=1e-12)
        yaw = np.interp(tf, tr, np.unwrap(ref["yaw_rad"][first]))
        np.testing.assert_allclose(wrap_angle(got["yaw_rad"] - yaw), 0.0, atol=1e-12)
