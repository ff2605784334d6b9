"""How many of the objects' labelled positives stay free in the scenes: per category and resting
pose (upright or not), and for upright objects by the gap to their nearest neighbour (bounding
spheres). Read from the ``<frame>_grasps.npz`` metadata of the test split, one frame per scene.

    python experiments/scene_grasps_kept.py <scene root> [split]
"""

from __future__ import annotations

import collections
import json
import sys

import numpy as np

from scenegrasp.nocs.root import NocsRoot
from scenegrasp.objects.categories import ID_TO_CATEGORY


def main(root_dir: str, split: str) -> None:
    root = NocsRoot(root_dir, split)
    by_pose: dict[tuple[str, str], list[int]] = collections.defaultdict(lambda: [0, 0])
    by_gap: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])
    for i in range(0, len(root), 5):  # the frames of a scene share its layout and grasps
        frame = root[i]
        up = np.asarray(frame.extra["table_plane"][:3])
        meta = json.loads(str(np.load(f"{root.prefix(i)}_grasps.npz")["meta"]))["instances"]
        for inst in frame.instances:
            counts = meta.get(str(inst.inst_id))
            if not counts or not counts.get("positives"):
                continue
            upright = float(inst.rotation[:, 1] @ up) > 0.95
            category = ID_TO_CATEGORY[inst.class_id].name if inst.class_id else "distractor"
            pose = "upright" if upright else "lying"
            for key in ((category, pose), ("all", pose)):
                by_pose[key][0] += counts["positives"]
                by_pose[key][1] += counts["kept"]
            if upright:
                gaps = [np.linalg.norm(o.translation - inst.translation) - (o.scale + inst.scale) / 2
                        for o in frame.instances if o is not inst]  # fmt: skip
                gap = min(gaps, default=np.inf)
                band = "< 5 cm" if gap < 0.05 else "5-15 cm" if gap < 0.15 else ">= 15 cm"
                by_gap[band][0] += counts["positives"]
                by_gap[band][1] += counts["kept"]
    print(f"{root_dir} / {split}\n\n| category | pose | positives | kept |\n|---|---|---|---|")
    for (category, pose), (n, kept) in sorted(by_pose.items()):
        print(f"| {category} | {pose} | {n} | {100 * kept / n:.1f} % |")
    print("\n| upright, nearest neighbour | positives | kept |\n|---|---|---|")
    for band in ("< 5 cm", "5-15 cm", ">= 15 cm"):
        if band in by_gap:
            n, kept = by_gap[band]
            print(f"| {band} | {n} | {100 * kept / n:.1f} % |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "test")
