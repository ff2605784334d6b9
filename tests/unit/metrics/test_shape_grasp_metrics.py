"""Stage-1 metrics: hand-computed values, per-category split, batch-split invariance, checks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from scenegrasp.metrics.shape_grasp import (
    CHAMFER_KEYS,
    GRASP_KEYS,
    ChamferMetric,
    ShapeGraspMetric,
    approach_angle_deg,
    average_precision,
    chamfer_metrics,
    dense_grasp_stats,
    expected_calibration_error,
    summarize_dense_grasps,
)
from scenegrasp.models.components.shape_grasp_decoder import ShapeGraspOutput

# the decoder's own output type (its first five fields are what losses and metrics read)
Out = ShapeGraspOutput


def _logit(p: float) -> float:
    return math.log(p / (1 - p))


def _line_sample(scores, targets, gt_bins, pred_bins, approach_deg, scale=0.3):
    """One object: points 1 apart on a line, predicted = GT (transfer is i <-> i)."""
    n = len(scores)
    pts = torch.stack([torch.tensor([float(i), 0.0, 0.0]) for i in range(n)])
    wl = torch.full((n, 10), -5.0)
    wl[torch.arange(n), torch.tensor(pred_bins)] = 5.0
    gt_a = torch.tensor([0.0, 0.0, 1.0]).expand(n, 3)
    ang = torch.deg2rad(torch.tensor(approach_deg, dtype=torch.float32))
    pred_a = torch.stack([torch.sin(ang), torch.zeros(n), torch.cos(ang)], -1)
    out = dict(
        points=pts,
        grasp_logit=torch.tensor([_logit(s) for s in scores]),
        width_logits=wl,
        baseline=torch.tensor([1.0, 0.0, 0.0]).expand(n, 3),
        approach=pred_a,
    )
    batch = dict(
        points=pts,
        scale=torch.tensor(scale),
        gt_points=pts,
        gt_success=torch.tensor(targets, dtype=torch.float32),
        gt_approach=gt_a,
        gt_baseline=torch.tensor([1.0, 0.0, 0.0]).expand(n, 3),
        gt_width=torch.full((n,), 0.04),
        gt_width_bin=torch.tensor(gt_bins),
    )
    return out, batch


def _stack(samples, categories):
    outs, batches = zip(*samples)
    out = Out(**{k: torch.stack([o[k] for o in outs]) for k in outs[0]})
    batch = {k: torch.stack([b[k] for b in batches]) for k in batches[0]}
    batch["category"] = torch.tensor(categories)
    return out, batch


# Sample A (bottle): ranking 0.9+ 0.8- 0.7+ 0.6+ 0.2-: AP = (1 + 2/3 + 3/4) / 3.
A = _line_sample(
    scores=[0.9, 0.8, 0.7, 0.6, 0.2],
    targets=[1, 0, 1, 1, 0],
    gt_bins=[2, -1, 5, 7, -1],
    pred_bins=[2, 0, 6, 9, 0],  # exact, (negative), off by 1, off by 2
    approach_deg=[0.0, 50.0, 30.0, 90.0, 10.0],
)
# Sample B (mug): 0.3+ 0.4- 0.55+ 0.1-: sorted 0.55+ 0.4- 0.3+ 0.1-: AP = (1 + 2/3) / 2.
B = _line_sample(
    scores=[0.3, 0.4, 0.55, 0.1],
    targets=[1, 0, 1, 0],
    gt_bins=[1, -1, 3, -1],
    pred_bins=[1, 0, 3, 0],
    approach_deg=[20.0, 0.0, 40.0, 0.0],
)


def _pad(sample, n):
    """Repeat the last point (a negative) up to n points, so that samples stack."""
    out, batch = sample
    reps = n - out["points"].shape[0]

    def grow(t):
        return torch.cat([t, t[-1:].expand(reps, *t.shape[1:])]) if t.ndim else t

    return {k: grow(v) for k, v in out.items()}, {k: grow(v) for k, v in batch.items()}


def test_average_precision_hand_ranking():
    scores = torch.tensor([0.9, 0.8, 0.7, 0.6, 0.2])
    targets = torch.tensor([1.0, 0, 1, 1, 0])
    assert average_precision(scores, targets).item() == pytest.approx((1 + 2 / 3 + 3 / 4) / 3)
    assert math.isnan(average_precision(scores, torch.zeros(5)).item())
    assert math.isnan(average_precision(torch.zeros(0), torch.zeros(0)).item())


def test_approach_angle():
    a = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    b = torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    torch.testing.assert_close(approach_angle_deg(a, b), torch.tensor([0.0, 90.0, 180.0]))


def test_chamfer_cm_is_metric_mean_euclidean_distance():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 30, 3, generator=g, dtype=torch.float64)
    y = torch.rand(2, 40, 3, generator=g, dtype=torch.float64)
    scale = torch.tensor([0.2, 0.45], dtype=torch.float64)
    chamfer, chamfer_cm = chamfer_metrics(x, y, scale)
    for b in range(2):
        xs, ys = (scale[b] * x[b]).numpy(), (scale[b] * y[b]).numpy()
        d = np.linalg.norm(xs[:, None] - ys[None], axis=-1)
        expected_cm = 100 * (d.min(1).mean() + d.min(0).mean()) / 2
        assert chamfer_cm[b].item() == pytest.approx(expected_cm, rel=1e-10)
        dc = np.linalg.norm(x[b].numpy()[:, None] - y[b].numpy()[None], axis=-1) ** 2
        assert chamfer[b].item() == pytest.approx(dc.min(1).mean() + dc.min(0).mean(), rel=1e-10)


def test_grasp_metrics_hand_values_and_categories():
    out, batch = _stack([A, _pad(B, 5)], categories=[1, 6])
    metric = ShapeGraspMetric()
    metric.update(out, batch)
    res = metric.compute()
    ap_a = (1 + 2 / 3 + 3 / 4) / 3
    ap_b = (1 + 2 / 3) / 2
    # bottle: acc at 0.5: 0.9+ ok, 0.8- wrong, 0.7+ ok, 0.6+ ok, 0.2- ok -> 4/5
    assert res["gs_ap/bottle"].item() == pytest.approx(ap_a)
    assert res["gs_acc/bottle"].item() == pytest.approx(4 / 5)
    assert res["width_acc/bottle"].item() == pytest.approx(1 / 3)
    assert res["width_acc_1bin/bottle"].item() == pytest.approx(2 / 3)
    assert res["approach_err_deg/bottle"].item() == pytest.approx((0 + 30 + 90) / 3, abs=1e-4)
    # mug (padded with a repeated negative point 0.1-): 0.3+ wrong, 0.4- ok, 0.55+ ok, 0.1- ok x2
    assert res["gs_ap/mug"].item() == pytest.approx(ap_b)
    assert res["gs_acc/mug"].item() == pytest.approx(4 / 5)
    assert res["width_acc/mug"].item() == pytest.approx(1.0)
    assert res["approach_err_deg/mug"].item() == pytest.approx(30.0, abs=1e-4)
    assert res["baseline_err_deg"].item() == pytest.approx(0.0, abs=1e-4)  # predicted = GT
    # Overall keys pool the points of both categories.
    pooled_ap = average_precision(
        torch.tensor([0.9, 0.8, 0.7, 0.6, 0.2, 0.3, 0.4, 0.55, 0.1, 0.1]),
        torch.tensor([1.0, 0, 1, 1, 0, 1, 0, 1, 0, 0]),
    )
    assert res["gs_ap"].item() == pytest.approx(pooled_ap.item())
    assert res["width_acc"].item() == pytest.approx(3 / 5)
    assert res["approach_err_deg"].item() == pytest.approx((120 + 60) / 5, abs=1e-4)
    assert res["chamfer"].item() == 0.0 and res["chamfer_cm/mug"].item() == 0.0
    # per-object AP: each object's own ranking, then the mean over objects
    assert res["gs_ap_object"].item() == pytest.approx((ap_a + ap_b) / 2)
    assert res["gs_ap_object/mug"].item() == pytest.approx(ap_b)
    # all-negative accuracy: 5 of the 10 pooled points are negatives
    assert res["gs_acc_all_negative"].item() == pytest.approx(5 / 10)
    assert res["gs_acc_all_negative/bottle"].item() == pytest.approx(2 / 5)
    probs = [0.9, 0.8, 0.7, 0.6, 0.2, 0.3, 0.4, 0.55, 0.1, 0.1]
    labels = [1, 0, 1, 1, 0, 1, 0, 1, 0, 0]
    brier = sum((p - t) ** 2 for p, t in zip(probs, labels)) / 10
    assert res["gs_brier"].item() == pytest.approx(brier, rel=1e-5)
    assert res["gs_ece"].item() == pytest.approx(_slow_ece(probs, labels), rel=1e-5)
    expected_keys = {
        f"{k}{s}" for k in (*CHAMFER_KEYS, *GRASP_KEYS) for s in ("", "/bottle", "/mug")
    }
    assert set(res) == expected_keys


def _slow_ece(probs, labels, n_bins=15):
    """The ECE by its definition, one bin at a time: the reference for the vectorised one."""
    total = 0.0
    for k in range(n_bins):
        lo, hi = k / n_bins, (k + 1) / n_bins
        members = [(p, t) for p, t in zip(probs, labels)
                   if lo <= p < hi or (k == n_bins - 1 and p == 1.0)]  # fmt: skip
        if members:
            rate = sum(t for _, t in members) / len(members)
            conf = sum(p for p, _ in members) / len(members)
            total += len(members) / len(probs) * abs(rate - conf)
    return total


def test_ece_is_zero_when_calibrated_and_large_when_not():
    gen = torch.Generator().manual_seed(0)
    p = torch.rand(20000, generator=gen)
    t = (torch.rand(20000, generator=gen) < p).float()  # outcomes drawn at the stated odds
    assert expected_calibration_error(p, t).item() < 0.02
    # the top-k symptom: every score 0.5 on an object with 12.5 % positives
    flat = torch.full((800,), 0.5)
    target = (torch.arange(800) < 100).float()
    assert expected_calibration_error(flat, target).item() == pytest.approx(0.375)
    ref = _slow_ece(p[:500].tolist(), t[:500].tolist())
    assert expected_calibration_error(p[:500], t[:500]).item() == pytest.approx(ref, rel=1e-5)
    assert math.isnan(expected_calibration_error(torch.zeros(0), torch.zeros(0)).item())


def test_points_without_a_gt_neighbour_are_left_out():
    out, batch = _stack([A], categories=[1])
    out.points[0, 1, 1] += 0.5  # the misclassified negative moves out of the radius
    stats = dense_grasp_stats(out, batch, nn_radius=0.1)
    assert stats["gs_prob"].numel() == 4
    res = summarize_dense_grasps(stats)
    assert res["gs_acc"].item() == pytest.approx(1.0)
    assert res["gs_ap"].item() == pytest.approx(1.0)
    stats = dense_grasp_stats(out, batch, nn_radius=0.6)
    assert stats["gs_prob"].numel() == 5


def _random_batch(b, n, seed):
    g = torch.Generator().manual_seed(seed)
    gt = torch.rand(b, n, 3, generator=g)
    base = torch.nn.functional.normalize(torch.randn(b, n, 3, generator=g), dim=-1)
    success = (torch.rand(b, n, generator=g) < 0.4).float()
    wbin = torch.randint(0, 10, (b, n), generator=g)
    wbin[success == 0] = -1
    out = Out(
        points=gt + 0.02 * torch.randn(b, n, 3, generator=g),
        grasp_logit=torch.randn(b, n, generator=g),
        width_logits=torch.randn(b, n, 10, generator=g),
        baseline=base,
        approach=torch.nn.functional.normalize(torch.randn(b, n, 3, generator=g), dim=-1),
    )
    batch = {
        "scale": 0.1 + 0.4 * torch.rand(b, generator=g),
        "category": torch.randint(1, 4, (b,), generator=g),
        "gt_points": gt,
        "gt_success": success,
        "gt_approach": torch.nn.functional.normalize(torch.randn(b, n, 3, generator=g), dim=-1),
        "gt_baseline": torch.nn.functional.normalize(torch.randn(b, n, 3, generator=g), dim=-1),
        "gt_width_bin": wbin,
    }
    return out, batch


def _split(out, batch, sl):
    return (
        Out(
            **{
                k: getattr(out, k)[sl]
                for k in ("points", "grasp_logit", "width_logits", "baseline", "approach")
            }
        ),
        {k: v[sl] for k, v in batch.items()},
    )


def test_batch_split_and_rank_merge_invariance():
    out, batch = _random_batch(6, 64, seed=1)
    whole = ShapeGraspMetric()
    whole.update(out, batch)
    ref = whole.compute()
    split = ShapeGraspMetric()
    for sl in (slice(0, 1), slice(1, 4), slice(4, 6)):
        split.update(*_split(out, batch, sl))
    res = split.compute()
    assert set(res) == set(ref)
    for k in ref:
        torch.testing.assert_close(res[k], ref[k], equal_nan=True, msg=k)
    # Two "ranks" merged with the metric's own reductions (what DDP sync does: cat).
    rank0, rank1 = ShapeGraspMetric(), ShapeGraspMetric()
    rank0.update(*_split(out, batch, slice(0, 2)))
    rank1.update(*_split(out, batch, slice(2, 6)))
    rank0.merge_state(rank1)
    merged = rank0.compute()
    for k in ref:
        torch.testing.assert_close(merged[k], ref[k], equal_nan=True, msg=k)
    assert all(fx.__name__ == "dim_zero_cat" for fx in whole._reductions.values())


def test_chamfer_metric_per_category():
    out, batch = _random_batch(4, 32, seed=2)
    metric = ChamferMetric()
    metric.update(out.points[:2], batch["gt_points"][:2], batch["scale"][:2], batch["category"][:2])
    metric.update(out.points[2:], batch["gt_points"][2:], batch["scale"][2:], batch["category"][2:])
    res = metric.compute()
    chamfer, chamfer_cm = chamfer_metrics(out.points, batch["gt_points"], batch["scale"])
    assert res["chamfer"].item() == pytest.approx(chamfer.mean().item(), rel=1e-6)
    for c in batch["category"].unique().tolist():
        name = {1: "bottle", 2: "bowl", 3: "camera"}[c]
        sel = batch["category"] == c
        assert res[f"chamfer_cm/{name}"].item() == pytest.approx(
            chamfer_cm[sel].mean().item(), rel=1e-6
        )


def test_metric_inputs_are_checked():
    out, batch = _random_batch(2, 16, seed=3)
    out.points[1, 3, 2] = float("nan")
    with pytest.raises(ValueError, match=r"output\.points has NaN"):
        ShapeGraspMetric().update(out, batch)
    out, batch = _random_batch(2, 16, seed=3)
    with pytest.raises(ValueError, match=r"batch\['category'\] must have shape \(B,\)"):
        ShapeGraspMetric().update(out, dict(batch, category=batch["category"][:1]))
    with pytest.raises(ValueError, match=r"batch\['scale'\] must be > 0"):
        ChamferMetric().update(out.points, batch["gt_points"], -batch["scale"], batch["category"])
    with pytest.raises(ValueError, match="nn_radius"):
        ShapeGraspMetric(nn_radius=0.0)


def test_compute_without_updates_is_nan():
    with pytest.warns(UserWarning):
        res = ChamferMetric().compute()
    assert math.isnan(res["chamfer"].item())


def _ddp_worker(rank: int, world: int, init_file: str, queue) -> None:
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        out, batch = _random_batch(6, 64, seed=1)
        metric = ShapeGraspMetric()
        sl = slice(0, 2) if rank == 0 else slice(2, 6)  # uneven on purpose
        metric.update(*_split(out, batch, sl))
        res = metric.compute()
        if rank == 0:
            queue.put({k: v.item() for k, v in res.items()})
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_ddp_gloo_sync_matches_single_process(tmp_path):
    import torch.multiprocessing as mp

    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    mp.start_processes(
        _ddp_worker, args=(2, str(tmp_path / "init"), queue), nprocs=2, start_method="spawn"
    )
    got = queue.get(timeout=60)
    out, batch = _random_batch(6, 64, seed=1)
    ref = ShapeGraspMetric()
    ref.update(out, batch)
    for k, v in ref.compute().items():
        assert got[k] == pytest.approx(v.item(), nan_ok=True), k


def test_baseline_error_sees_the_sign():
    out, batch = _stack([A], categories=[1])
    flipped = dataclasses.replace(out, baseline=-out.baseline)
    metric = ShapeGraspMetric()
    metric.update(flipped, batch)
    res = metric.compute()
    assert res["baseline_err_deg"].item() == pytest.approx(180.0, abs=1e-3)
    assert res["approach_err_deg/bottle"].item() == pytest.approx((0 + 30 + 90) / 3, abs=1e-4)
