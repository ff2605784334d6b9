"""Which factor holds 3D IoU down: each matched prediction scored again with one factor of its box
replaced by the ground truth's (translation, rotation, scale, canonical size).

    python experiments/iou_factors.py <predictions.npz> <root> [split]

Each GT object is paired with the nearest prediction of its class (centre distance < 10 cm); the
header line also counts the objects with a prediction of any class that close. The
IoU is the evaluation's own (:func:`iou_3d_batch`, the GT symmetry rule). Prints, per class, the
median IoU and the share >= 0.25 / 0.5 of the paired objects for the prediction as it is and with
each factor swapped for the truth. A factor whose swap lifts IoU most is the one to fix.
"""

from __future__ import annotations

import sys
from collections import defaultdict

import numpy as np

from scenegrasp.evaluation.oracle import evaluated_instances
from scenegrasp.metrics.pose_map import gt_symmetric, iou_3d_batch
from scenegrasp.nocs.root import NocsRoot
from scenegrasp.objects.categories import ID_TO_CATEGORY
from scenegrasp.predictions import load_predictions

MAX_CENTRE_M = 0.10
VARIANTS = ("as predicted", "GT translation", "GT rotation", "GT scale", "GT size", "GT box shape")


def pairs(
    pred_path: str, root_dir: str, split: str
) -> tuple[dict[str, list[np.ndarray]], int, int]:
    """Per variant, the rows (class, pred extents 3, R 9, t 3, gt extents 3, R 9, t 3, sym);
    the number of GT objects, and of those with a prediction of any class within the radius."""
    predictions = load_predictions(pred_path)
    root = NocsRoot(root_dir, split)
    rows: dict[str, list[np.ndarray]] = defaultdict(list)
    n_gt = n_any = 0
    for i in range(len(root)):
        frame = root[i]
        pred = predictions.frames.get(frame.frame_id)
        if pred is None:
            continue
        for gt in evaluated_instances(frame):
            n_gt += 1
            n_any += any(np.linalg.norm(o.translation - gt.translation) <= MAX_CENTRE_M
                         for o in pred.objects)  # fmt: skip
            same = [o for o in pred.objects if o.class_id == gt.class_id]
            if not same or gt.size is None or gt.scale is None:
                continue
            dist = [np.linalg.norm(o.translation - gt.translation) for o in same]
            if min(dist) > MAX_CENTRE_M:
                continue
            o = same[int(np.argmin(dist))]
            sym = float(gt_symmetric(gt.class_id, gt.handle_visible))
            gt_box = (np.asarray(gt.size) * gt.scale, gt.rotation, gt.translation)
            variants = {
                "as predicted": (o.size * o.scale, o.rotation, o.translation),
                "GT translation": (o.size * o.scale, o.rotation, gt.translation),
                "GT rotation": (o.size * o.scale, gt.rotation, o.translation),
                "GT scale": (o.size * gt.scale, o.rotation, o.translation),
                "GT size": (np.asarray(gt.size) * o.scale, o.rotation, o.translation),
                "GT box shape": (np.asarray(gt.size) * gt.scale, o.rotation, o.translation),
            }
            for name, (e, R, t) in variants.items():
                rows[name].append(np.concatenate([[gt.class_id], e, np.ravel(R), t,
                                                  gt_box[0], np.ravel(gt_box[1]), gt_box[2],
                                                  [sym]]))  # fmt: skip
    return rows, n_gt, n_any


def main(pred_path: str, root_dir: str, split: str = "test") -> None:
    rows, n_gt, n_any = pairs(pred_path, root_dir, split)
    ious: dict[str, np.ndarray] = {}
    cls = np.zeros(0)
    for name in VARIANTS:
        a = np.stack(rows[name])
        cls = a[:, 0].astype(int)
        ious[name] = iou_3d_batch(a[:, 1:4], a[:, 4:13].reshape(-1, 3, 3), a[:, 13:16],
                                  a[:, 16:19], a[:, 19:28].reshape(-1, 3, 3), a[:, 28:31],
                                  a[:, 31] > 0.5)  # fmt: skip
    print(
        f"{pred_path}: of {n_gt} GT objects, {n_any} have a prediction of any class and "
        f"{len(cls)} one of their own class (paired) within {MAX_CENTRE_M * 100:.0f} cm\n"
    )
    print("| class | n | " + " | ".join(VARIANTS) + " |")
    print("|---|---|" + "---|" * len(VARIANTS))
    for cid in [*sorted(set(cls.tolist())), 0]:
        keep = cls == cid if cid else np.ones_like(cls, bool)
        name = ID_TO_CATEGORY[cid].name if cid else "all"
        cells = [f"{np.median(ious[v][keep]):.2f} ({np.mean(ious[v][keep] >= 0.25):.0%}"
                 f" / {np.mean(ious[v][keep] >= 0.5):.0%})" for v in VARIANTS]  # fmt: skip
        print(f"| {name} | {int(keep.sum())} | " + " | ".join(cells) + " |")
    print("\ncells: median IoU (share >= 0.25 / share >= 0.5)")


if __name__ == "__main__":
    main(*sys.argv[1:])
