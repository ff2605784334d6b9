"""Stage-2 diagnostics: exact poses give zero errors, a constant guess does not, matching counts."""

from __future__ import annotations

import math

import pytest
import torch

from scenegrasp.encoding.yaw_bins import yaw_angle
from scenegrasp.metrics.scene_diagnostics import POSE_DIAGNOSTIC_KEYS, SceneDiagnostics
from scenegrasp.models.scene_net.decode import Detections

H, W, S = 32, 48, 8


def _rot(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _batch_and_outputs():
    """Two objects (a camera, non-symmetric, and a bottle, symmetric) whose pose channels at
    their centre cells hold their exact absolute poses."""
    classes = torch.tensor([[3, 1]])
    rotations = torch.stack((_rot(0.3), _rot(1.2)))[None]
    translations = torch.tensor([[[0.1, 0.0, 0.7], [-0.1, 0.05, 0.9]]])
    scales = torch.tensor([[0.2, 0.3]])
    centres = torch.tensor([[[12.0, 9.0], [36.0, 20.0]]])  # (u, v)
    pose = torch.zeros(1, 13, H // S, W // S)
    for m in range(2):
        u, v = centres[0, m].long().tolist()
        pose[0, :9, v // S, u // S] = rotations[0, m].flatten()
        pose[0, 9:12, v // S, u // S] = translations[0, m]
        pose[0, 12, v // S, u // S] = scales[0, m]
    batch = {"gt_valid": torch.tensor([[True, True]]), "gt_centre_px": centres,
             "gt_class_id": classes, "gt_rotation_raw": rotations, "gt_translation": translations,
             "gt_scale": scales, "gt_handle_visible": torch.tensor([[-1, -1]], dtype=torch.int8)}  # fmt: skip
    return batch, {"pose": pose, "segmentation": torch.zeros(1, 7, H, W)}


def _detections(translation_offset: float, n_extra: int = 0) -> Detections:
    batch, _ = _batch_and_outputs()
    k = 2 + n_extra
    peaks = torch.tensor([[9, 12], [20, 36]] + [[2, 2]] * n_extra)  # (v, u); extras far away
    t = torch.cat((batch["gt_translation"][0], torch.zeros(n_extra, 3))) + translation_offset
    return Detections(
        class_id=torch.tensor([3, 1] + [1] * n_extra), score=torch.ones(k),
        embedding=torch.zeros(k, 4), rotation=torch.cat((batch["gt_rotation_raw"][0],
                                                         torch.eye(3).expand(n_extra, 3, 3))),
        translation=t, scale=torch.cat((batch["gt_scale"][0], torch.ones(n_extra))), peaks=peaks,
    )  # fmt: skip


def test_exact_poses_score_zero_and_detections_are_matched():
    batch, outputs = _batch_and_outputs()
    diag = SceneDiagnostics()
    diag.update(outputs, batch, [_detections(0.02, n_extra=2)], anchor=None)
    got = diag.compute()
    for key in POSE_DIAGNOSTIC_KEYS:
        assert got[f"gtcell_{key}"] == pytest.approx(0.0, abs=1e-4), key
    assert got["peak_t_x_cm"] == pytest.approx(2.0, abs=1e-4)
    assert got["peak_rot_nonsym_deg"] == pytest.approx(0.0, abs=1e-3)
    assert got["det_recall"] == 1.0 and got["det_precision"] == pytest.approx(0.5)
    # the constant guess is the per-axis median: not zero for two different objects
    assert got["const_t_x_cm"] == pytest.approx(10.0, abs=1e-4)
    assert got["num_instances"] == 2


def test_a_peak_too_far_away_finds_nothing():
    batch, outputs = _batch_and_outputs()
    far = _detections(0.0)
    far.peaks = far.peaks + 30
    diag = SceneDiagnostics(match_px=10.0)
    diag.update(outputs, batch, [far], anchor=None)
    got = diag.compute()
    assert got["det_recall"] == 0.0 and got["det_precision"] == 0.0
    assert math.isnan(got["peak_t_x_cm"])
    diag.reset()
    assert diag.compute() == {}


def test_class_figures_read_the_segmentation_window_and_the_peaks():
    batch, outputs = _batch_and_outputs()
    seg = torch.zeros(1, 7, H, W)
    seg[0, 3] = 1.0  # a camera everywhere ...
    seg[0, 4, 18:23, 34:39] = 5.0  # ... but a can in the bottle's 5x5 window
    outputs["segmentation"] = seg
    dets = _detections(0.0)
    dets.class_id = torch.tensor([3, 6])  # the camera right, the bottle decoded as a mug
    diag = SceneDiagnostics(class_window=2)
    diag.update(outputs, batch, [dets], anchor=None)
    got = diag.compute()
    assert got["gtcell_class_acc"] == pytest.approx(0.5)
    assert got["peak_class_acc"] == pytest.approx(0.5)
    assert got["det_class_recall"] == pytest.approx(0.5)
    assert got["const_class_acc"] == pytest.approx(0.5)
    # one pixel window off the can patch: the bottle's centre pixel alone still reads a can
    diag = SceneDiagnostics(class_window=0)
    seg[0, 1, 20, 36] = 9.0  # its very centre pixel says bottle
    diag.update(outputs, batch, [_detections(0.0)], anchor=None)
    got = diag.compute()
    assert got["gtcell_class_acc"] == 1.0 and got["det_class_recall"] == 1.0
    # a cell class head, where the network has one, is what the decoder and the figure read
    seg[0, 1, 20, 36] = 0.0  # the segmentation is back to "camera, and a can for the bottle"
    cells = torch.zeros(1, 7, H // S, W // S)
    cells[0, 3] = 1.0
    cells[0, 1, 20 // S, 36 // S] = 2.0  # the bottle's cell says bottle
    diag = SceneDiagnostics(class_window=2)
    diag.update({**outputs, "cell_class": cells}, batch, [_detections(0.0)], anchor=None)
    assert diag.compute()["gtcell_class_acc"] == 1.0


def test_embedding_errors_beside_the_class_mean_guess():
    batch, outputs = _batch_and_outputs()
    e = 4
    target = torch.zeros(1, e, H // S, W // S)
    mask = torch.zeros(1, H // S, W // S, dtype=torch.bool)
    pred = torch.zeros_like(target)
    for m, code in enumerate((1.0, 3.0)):
        u, v = batch["gt_centre_px"][0, m].long().tolist()
        target[0, :, v // S, u // S] = code
        pred[0, :, v // S, u // S] = code + 0.5
        mask[0, v // S, u // S] = True
    batch.update(embedding=target, embedding_mask=mask)
    outputs["embedding"] = pred
    diag = SceneDiagnostics()
    diag.update(outputs, batch, [_detections(0.0)], anchor=None)
    got = diag.compute()
    assert got["gtcell_embedding_l1"] == pytest.approx(0.5)
    assert got["const_embedding_l1"] == pytest.approx(0.0)  # one instance per class
    # a second bottle with another code: the class mean is off by 1 for both bottles
    batch2, outputs2 = _batch_and_outputs()
    batch2["gt_class_id"] = torch.tensor([[1, 1]])
    batch2.update(embedding=target, embedding_mask=mask)
    outputs2["embedding"] = target.clone()
    diag = SceneDiagnostics()
    diag.update(outputs2, batch2, [_detections(0.0)], anchor=None)
    got = diag.compute()
    assert got["gtcell_embedding_l1"] == pytest.approx(0.0)
    assert got["const_embedding_l1"] == pytest.approx(1.0)


def test_the_centre_cell_pose_takes_the_yaw_bins_where_the_network_has_them():
    batch, outputs = _batch_and_outputs()
    yaw = torch.zeros(1, 8, H // S, W // S)  # 4 bins: bin 2 (yaw pi) everywhere, no residual
    yaw[0, 2] = 5.0
    diag = SceneDiagnostics()
    diag.update({**outputs, "yaw": yaw}, batch, [_detections(0.0)], anchor=None)
    got = diag.compute()
    # the camera's yaw, whatever it was, is now off by pi minus its own: about its up axis only
    want = yaw_angle(
        batch["gt_rotation_raw"][0, :1].double(), batch["gt_translation"][0, :1].double()
    )
    assert got["gtcell_rot_nonsym_deg"] == pytest.approx(
        math.degrees(abs(math.pi - abs(float(want[0])))), abs=1e-3
    )
    assert got["gtcell_rot_sym_deg"] == pytest.approx(0.0, abs=1e-4)  # the bottle is untouched
