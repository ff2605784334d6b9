"""Time of the depth refinement per frame: a stage-2 checkpoint predicts the first frames of a
split with `refine.mode=translation`; the median over frames of the predictor's `refine` stage
and of the whole `predict`, and the median number of objects.

    python experiments/refine_cost.py <stage-2 ckpt> <stage-1 ckpt> <scenes root> [frames]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from scenegrasp.inference.depth_refine import DepthRefineConfig
from scenegrasp.inference.predictor import Predictor
from scenegrasp.nocs.root import NocsRoot


def main(scene_ckpt: str, shape_ckpt: str, root_dir: str, frames: int) -> None:
    root = NocsRoot(root_dir, "test", max_frames=frames)
    predictor = Predictor.from_checkpoint(scene_ckpt, shape_ckpt,
                                          refine=DepthRefineConfig(mode="translation"))  # fmt: skip
    refine, total, count = [], [], []
    for i in range(len(root)):
        frame, timings = root[i], {}
        start = time.perf_counter()
        objects = predictor.predict(frame.color, frame.depth, frame.intrinsics, timings)
        total.append(time.perf_counter() - start)
        refine.append(timings.get("refine", 0.0))
        count.append(len(objects))
    print(
        f"{len(root)} frames: refine {1000 * np.median(refine):.1f} ms, predict "
        f"{1000 * np.median(total):.1f} ms (medians), {np.median(count):.0f} objects"
    )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]) if len(sys.argv) > 4 else 20)
