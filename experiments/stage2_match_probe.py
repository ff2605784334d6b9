"""Why Table I is low: for each ground-truth object of a split, the nearest prediction of its
class and the 3D IoU it gets with its own box, with the true extents, with the true rotation,
and with both (so the shape's extents and the rotation can be told apart from the position).

    python experiments/stage2_match_probe.py <predictions.npz> <scene root> [split]
"""

from __future__ import annotations

import sys

import numpy as np

from scenegrasp.metrics.pose_map import gt_symmetric, iou_3d
from scenegrasp.nocs.root import NocsRoot


def main(predictions: str, root: str, split: str = "test") -> None:
    pred = np.load(predictions, allow_pickle=False)
    frames = NocsRoot(root, split=split)
    ids = list(pred["frame_ids"])
    rows = []
    for i in range(len(frames)):
        frame = frames[i]
        mine = np.flatnonzero(pred["object_frame"] == ids.index(frame.frame_id)) if (
            frame.frame_id in ids) else []  # fmt: skip
        for inst in frame.instances:
            if inst.class_id <= 0:
                continue
            same = [j for j in mine if pred["class_id"][j] == inst.class_id]
            if not same:
                rows.append(None)
                continue
            j = min(same, key=lambda j: np.linalg.norm(pred["translation"][j] - inst.translation))
            sym = gt_symmetric(inst.class_id, inst.handle_visible)
            gt = (inst.scale * inst.size, inst.rotation, inst.translation)
            s, size, R, t = (
                pred["scale"][j],
                pred["size"][j],
                pred["rotation"][j],
                pred["translation"][j],
            )
            true_size = inst.size / np.linalg.norm(inst.size)
            rows.append((
                iou_3d((s * size, R, t), gt, symmetric=sym),
                iou_3d((s * true_size, R, t), gt, symmetric=sym),
                iou_3d((s * size, inst.rotation, t), gt, symmetric=sym),
                iou_3d((s * true_size, inst.rotation, t), gt, symmetric=sym),
            ))  # fmt: skip
    found = np.array([r for r in rows if r is not None])
    print(f"{len(rows)} objects, {len(found)} with a prediction of their class in their frame")
    for k, label in enumerate(("as predicted", "true extents", "true rotation", "both true")):
        print(f"  IoU >= 0.25 {label:>14}: {int((found[:, k] >= 0.25).sum()) if len(found) else 0}")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    main(*sys.argv[1:4])
