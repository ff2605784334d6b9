"""Per-category Chamfer of predicted shapes: definitions against references and hand cases."""

from __future__ import annotations

import numpy as np
import pytest

from scenegrasp.evaluation.shape import ChamferAccumulator, chamfer_distances, match_for_shape


def _slow_chamfer(a: np.ndarray, b: np.ndarray, scale: float) -> tuple[float, float]:
    def one_way(x, y):
        sq = [min(float(np.sum((p - q) ** 2)) for q in y) for p in x]
        return np.mean(sq), np.mean(np.sqrt(sq))

    sq_ab, e_ab = one_way(a, b)
    sq_ba, e_ba = one_way(b, a)
    return sq_ab + sq_ba, 100 * scale * (e_ab + e_ba)


def test_against_a_slow_loop():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(60, 3)), rng.normal(size=(45, 3))
    np.testing.assert_allclose(chamfer_distances(a, b, 0.3), _slow_chamfer(a, b, 0.3), rtol=1e-10)


def test_identical_clouds_are_zero_and_a_small_shift_is_analytic():
    grid = np.stack(np.meshgrid(*[np.arange(4) * 0.1] * 3), -1).reshape(-1, 3)
    assert chamfer_distances(grid, grid, 0.2) == (0.0, 0.0)
    delta = 0.004  # far below the spacing: each point's nearest neighbour is its own copy
    sq, cm = chamfer_distances(grid + np.array([delta, 0, 0]), grid, 0.2)
    assert sq == pytest.approx(2 * delta**2)
    assert cm == pytest.approx(100 * 0.2 * 2 * delta)


def test_accumulator_means_per_category_and_counts_unmatched():
    acc = ChamferAccumulator(["mug", "can"])
    pts = np.zeros((1, 3))
    acc.add("mug", pts + np.array([0.01, 0, 0]), pts, 0.1)
    acc.add("mug", pts + np.array([0.03, 0, 0]), pts, 0.1)
    acc.add_unmatched("can")
    out = acc.compute()
    assert out["chamfer_cm/mug"] == pytest.approx(100 * 0.1 * np.mean([0.02, 0.06]))
    assert np.isnan(out["chamfer/can"]) and out["shape_unmatched/can"] == 1
    assert out["chamfer_cm/mean"] == pytest.approx(out["chamfer_cm/mug"])


def test_shape_matching_is_greedy_by_score_within_class():
    iou = np.array([[0.9, 0.0], [0.6, 0.0], [0.0, 0.2]])  # pred x gt
    m = match_for_shape(np.array([1, 1, 2]), np.array([0.5, 0.9, 0.8]), np.array([1, 2]),
                        lambda p, g: iou[p, g])  # fmt: skip
    assert m == {0: 1}  # pred 1 (score 0.9) takes gt 0; pred 2's IoU 0.2 is under 0.25
    with pytest.raises(ValueError, match="empty"):
        chamfer_distances(np.zeros((0, 3)), np.zeros((3, 3)), 1.0)
