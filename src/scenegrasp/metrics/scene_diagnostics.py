"""Stage-2 diagnostics every validation epoch: pose errors where they come from, beside a
constant guess, and how well the heatmap finds the objects.

For every ground-truth instance of the epoch (classes 1-6 with targets):

* ``gtcell_*``: the pose read at the instance's own peak cell (the cell of its rounded centre
  pixel, where the targets put it): what the pose head knows, with detection taken out;
* ``peak_*``: the pose of the decoded detection matched to it (the nearest decoded peak within
  ``match_px`` pixels, each peak used once, greedy by distance): what the eval sees;
* ``const_*``: the best constant guess fitted on the same instances (per-axis median
  translation, per-class median scale, the chordal mean rotation of each class projected onto
  SO(3)): the floor a pose head must beat. It is fitted on the very instances it is scored on,
  so it is an optimistic baseline.

Each is the median over instances of: translation error along x, y and z (cm), rotation error
(deg; symmetric objects: the angle between the y axes, others: the geodesic angle) split into
symmetric and non-symmetric objects, and relative scale error ``|s - s_gt| / s_gt``.
``det_recall`` is the fraction of instances with a matched peak, ``det_precision`` the fraction
of decoded peaks matched to an instance (both at ``match_px``).

The class, which the tables match on: ``gtcell_class_acc`` is the share of instances whose
decoder's class rule (:func:`~scenegrasp.models.scene_net.decode.detection_classes`: the
segmentation window of radius ``class_window``, or the cell class head) at their own centre
pixel gives their class, ``peak_class_acc`` the share of matched peaks decoded with the right class,
``const_class_acc`` the share of the most frequent class (always guessing it), and
``det_class_recall`` the share of instances found by a peak of their class: the ceiling of
every Table I recall.

The shape code: ``gtcell_embedding_l1`` is the mean absolute error of the embedding read at the
instance's centre cell against its stage-1 target (instances whose cell has one), and
``const_embedding_l1`` that of the per-class mean target of the same instances (the best
class-only guess, again fitted on what it scores).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scenegrasp.encoding.peaks import Detections, detection_classes
from scenegrasp.encoding.pose_anchor import PoseAnchor
from scenegrasp.encoding.pose_channels import CELL_STRIDE
from scenegrasp.encoding.pose_decode import pose_from_channels
from scenegrasp.geometry.rotations import rotation_error_deg
from scenegrasp.objects.categories import instance_symmetric

__all__ = ["POSE_DIAGNOSTIC_KEYS", "SceneDiagnostics"]

#: The error figures of one source (prefix ``gtcell_``, ``peak_`` or ``const_``).
POSE_DIAGNOSTIC_KEYS = ("t_x_cm", "t_y_cm", "t_z_cm", "rot_sym_deg", "rot_nonsym_deg", "scale_rel")


def _project_so3(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


class SceneDiagnostics:
    """Accumulates one epoch's instances; :meth:`compute` returns the medians.

    Args:
        representation: the network's rotation channels.
        match_px: a decoded peak within this many pixels of an instance's centre finds it.
        stride: pixels per pose cell.
        class_window: the decoder's class window radius (pixels).
    """

    def __init__(self, representation: str = "9d", match_px: float = 10.0,
                 stride: int = CELL_STRIDE, class_window: int = 2) -> None:  # fmt: skip
        self.representation = representation
        self.match_px = float(match_px)
        self.stride = int(stride)
        self.class_window = int(class_window)
        self.reset()

    def reset(self) -> None:
        self._gt: list[dict[str, np.ndarray]] = []
        self._cell: list[dict[str, np.ndarray]] = []
        self._peak: list[dict[str, np.ndarray]] = []
        self._found: list[np.ndarray] = []
        self._cell_class: list[np.ndarray] = []
        self._peak_class: list[np.ndarray] = []
        self._embedding: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._n_peaks = 0
        self._n_peaks_matched = 0

    @property
    def update_called(self) -> bool:
        return bool(self._gt)

    @torch.no_grad()
    def update(
        self,
        outputs: Mapping[str, Tensor],
        batch: Mapping[str, Any],
        detections: Sequence[Detections],
        anchor: PoseAnchor | None,
    ) -> None:
        """One batch: the network's ``outputs``, the batch's ``gt_*`` table, the decoded
        ``detections`` (one per image) and the pose anchor (``None``: absolute channels)."""
        valid = batch["gt_valid"].bool()
        b_idx, m_idx = valid.nonzero(as_tuple=True)
        if len(b_idx) == 0:
            self._n_peaks += sum(len(d) for d in detections)
            return
        centre = batch["gt_centre_px"][b_idx, m_idx].to(torch.float64)  # (N, 2) (u, v)
        pose_map = outputs["pose"].detach()
        h, w = pose_map.shape[-2:]
        cell_v = (centre[:, 1].round().long() // self.stride).clamp(0, h - 1)
        cell_u = (centre[:, 0].round().long() // self.stride).clamp(0, w - 1)
        channels = pose_map.permute(0, 2, 3, 1)[b_idx.to(pose_map.device), cell_v, cell_u]
        gt_class = batch["gt_class_id"][b_idx, m_idx].to(pose_map.device)
        yaw = outputs.get("yaw")
        if yaw is not None:
            yaw = yaw.detach().permute(0, 2, 3, 1)[b_idx.to(pose_map.device), cell_v, cell_u]
        parts = pose_from_channels(channels, b_idx.to(pose_map.device), cell_v, cell_u,
                                   self.representation, anchor, self.stride,
                                   class_id=gt_class, yaw=yaw)  # fmt: skip
        gt = {
            "class_id": batch["gt_class_id"][b_idx, m_idx].cpu().numpy(),
            "rotation": batch["gt_rotation_raw"][b_idx, m_idx].double().cpu().numpy(),
            "translation": batch["gt_translation"][b_idx, m_idx].double().cpu().numpy(),
            "scale": batch["gt_scale"][b_idx, m_idx].double().cpu().numpy(),
            "handle_visible": batch["gt_handle_visible"][b_idx, m_idx].cpu().numpy(),
        }
        self._gt.append(gt)
        self._cell.append(_as_numpy(parts.rotation, parts.translation, parts.scale))
        peak = _as_numpy(*(torch.full((len(b_idx), *s), float("nan"), dtype=torch.float64)
                           for s in ((3, 3), (3,), ())))  # fmt: skip
        found = np.zeros(len(b_idx), dtype=bool)
        peak_class = np.zeros(len(b_idx), dtype=np.int64)
        self._cell_class.append(self._centre_classes(outputs, b_idx, centre))
        if "embedding" in outputs and "embedding" in batch and "embedding_mask" in batch:
            cells = (b_idx.to(pose_map.device), cell_v, cell_u)
            has = batch["embedding_mask"].bool().to(pose_map.device)[cells]
            pred = outputs["embedding"].detach().permute(0, 2, 3, 1)[cells][has]
            target = batch["embedding"].permute(0, 2, 3, 1).to(pose_map.device)[cells][has]
            self._embedding.append((gt_class[has].cpu().numpy(), pred.double().cpu().numpy(),
                                    target.double().cpu().numpy()))  # fmt: skip
        rows = b_idx.cpu().numpy()
        centres = centre.cpu().numpy()
        for b, det in enumerate(detections):
            self._n_peaks += len(det)
            mine = np.flatnonzero(rows == b)
            if len(det) == 0 or len(mine) == 0:
                continue
            d = det.to("cpu")
            peaks_uv = d.peaks.numpy()[:, ::-1].astype(np.float64)  # (K, 2) (u, v)
            dist = np.linalg.norm(centres[mine][:, None] - peaks_uv[None], axis=-1)
            used_gt, used_peak = set(), set()
            for flat in np.argsort(dist, axis=None):
                g, k = np.unravel_index(flat, dist.shape)
                if dist[g, k] > self.match_px:
                    break
                if g in used_gt or k in used_peak:
                    continue
                used_gt.add(g)
                used_peak.add(k)
                row = mine[g]
                found[row] = True
                peak["rotation"][row] = d.rotation[k].double().numpy()
                peak["translation"][row] = d.translation[k].double().numpy()
                peak["scale"][row] = float(d.scale[k])
                peak_class[row] = int(d.class_id[k])
            self._n_peaks_matched += len(used_peak)
        self._peak.append(peak)
        self._found.append(found)
        self._peak_class.append(peak_class)

    def _centre_classes(self, outputs: Mapping[str, Tensor], b_idx: Tensor,
                        centre: Tensor) -> np.ndarray:  # fmt: skip
        """(N,) the decoder's class (:func:`detection_classes`) at each instance's rounded
        centre pixel."""
        outputs = {k: v.detach() for k, v in outputs.items()}
        seg = outputs["segmentation"]
        height, width = seg.shape[-2:]
        v = centre[:, 1].round().long().clamp(0, height - 1).to(seg.device)
        u = centre[:, 0].round().long().clamp(0, width - 1).to(seg.device)
        out = np.zeros(len(b_idx), dtype=np.int64)
        for b in torch.unique(b_idx).tolist():
            rows = (b_idx == b).nonzero(as_tuple=True)[0].to(seg.device)
            classes = detection_classes(outputs, b, v[rows], u[rows], self.class_window,
                                        self.stride)  # fmt: skip
            out[rows.cpu().numpy()] = classes.cpu().numpy()
        return out

    def compute(self) -> dict[str, float]:
        """``{source}_{key}`` medians (``gtcell``, ``peak``, ``const``), ``det_recall``,
        ``det_precision``, the class figures and ``num_instances``; NaN where a group is
        empty."""
        if not self._gt:
            return {}
        gt = {k: np.concatenate([g[k] for g in self._gt]) for k in self._gt[0]}
        symmetric = np.array([instance_symmetric(int(c), None if h < 0 else bool(h))
                              for c, h in zip(gt["class_id"], gt["handle_visible"], strict=True)])  # fmt: skip
        cell = {k: np.concatenate([c[k] for c in self._cell]) for k in self._cell[0]}
        peak = {k: np.concatenate([c[k] for c in self._peak]) for k in self._peak[0]}
        found = np.concatenate(self._found)
        result: dict[str, float] = {}
        for name, pred, rows in (("gtcell", cell, np.ones(len(found), bool)),
                                 ("peak", peak, found),
                                 ("const", _constant_guess(gt), np.ones(len(found), bool))):  # fmt: skip
            result.update(_medians(name, pred, gt, symmetric, rows))
        result["det_recall"] = float(found.mean())
        result.update(_class_accuracy(gt["class_id"], np.concatenate(self._cell_class),
                                      np.concatenate(self._peak_class), found))  # fmt: skip
        if self._embedding:
            result.update(_embedding_errors(*(np.concatenate(parts)
                                              for parts in zip(*self._embedding, strict=True))))  # fmt: skip
        result["det_precision"] = (
            self._n_peaks_matched / self._n_peaks if self._n_peaks else float("nan")
        )
        result["num_instances"] = float(len(found))
        return result


def _class_accuracy(gt_class: np.ndarray, cell_class: np.ndarray, peak_class: np.ndarray,
                    found: np.ndarray) -> dict[str, float]:  # fmt: skip
    """The class figures of the module docstring, from (N,) class ids (``peak_class`` is read
    where ``found``)."""
    right_peak = found & (peak_class == gt_class)
    counts = np.bincount(gt_class)
    return {
        "gtcell_class_acc": float(np.mean(cell_class == gt_class)),
        "peak_class_acc": float(right_peak.sum() / found.sum()) if found.any() else float("nan"),
        "const_class_acc": float(counts.max() / len(gt_class)),
        "det_class_recall": float(right_peak.mean()),
    }


def _embedding_errors(classes: np.ndarray, pred: np.ndarray,
                      target: np.ndarray) -> dict[str, float]:  # fmt: skip
    """The embedding figures of the module docstring, from (N,) classes and (N, E) codes."""
    if len(classes) == 0:
        return {"gtcell_embedding_l1": float("nan"), "const_embedding_l1": float("nan")}
    class_mean = np.empty_like(target)
    for c in np.unique(classes):
        class_mean[classes == c] = target[classes == c].mean(axis=0)
    return {"gtcell_embedding_l1": float(np.abs(pred - target).mean()),
            "const_embedding_l1": float(np.abs(class_mean - target).mean())}  # fmt: skip


def _as_numpy(rotation: Tensor, translation: Tensor, scale: Tensor) -> dict[str, np.ndarray]:
    return {"rotation": rotation.double().cpu().numpy(),
            "translation": translation.double().cpu().numpy(),
            "scale": scale.double().cpu().numpy()}  # fmt: skip


def _constant_guess(gt: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    n = len(gt["class_id"])
    translation = np.broadcast_to(np.median(gt["translation"], axis=0), (n, 3)).copy()
    scale = np.empty(n)
    rotation = np.empty((n, 3, 3))
    for c in np.unique(gt["class_id"]):
        rows = gt["class_id"] == c
        scale[rows] = np.median(gt["scale"][rows])
        rotation[rows] = _project_so3(gt["rotation"][rows].mean(axis=0))
    return {"rotation": rotation, "translation": translation, "scale": scale}


def _medians(
    name: str,
    pred: Mapping[str, np.ndarray],
    gt: Mapping[str, np.ndarray],
    symmetric: np.ndarray,
    rows: np.ndarray,
) -> dict[str, float]:
    def median(values: np.ndarray) -> float:
        return float(np.median(values)) if values.size else float("nan")

    t_err = np.abs(pred["translation"][rows] - gt["translation"][rows]) * 100.0
    rot = rotation_error_deg(pred["rotation"][rows], gt["rotation"][rows], symmetric[rows])
    scale = np.abs(pred["scale"][rows] - gt["scale"][rows]) / gt["scale"][rows]
    sym = symmetric[rows]
    values = (median(t_err[:, 0]), median(t_err[:, 1]), median(t_err[:, 2]),
              median(rot[sym]), median(rot[~sym]), median(scale))  # fmt: skip
    return {f"{name}_{k}": v for k, v in zip(POSE_DIAGNOSTIC_KEYS, values, strict=True)}
