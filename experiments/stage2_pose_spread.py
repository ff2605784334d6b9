"""How wide the predicted scales and depths of a prediction set are against the ground truth.

A pose head that has not learned predicts nearly the same scale and depth everywhere: this
prints the detection and ground-truth counts and the 5th / 50th / 95th percentiles of the
scale (bbox diagonal, m) and the depth (t_z, m) of both, as JSON (the figures of experiments/README.md
"Stage 2"):

    python experiments/stage2_pose_spread.py outputs/train_scenegrasp/stage2_cpu/predict_test/predictions.npz \
        data/generated/scenes/default test --json experiments/results/stage2_cpu/pose_spread.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from scenegrasp.nocs.root import NocsRoot


def _percentiles(values: np.ndarray) -> list[float]:
    return [round(float(v), 3) for v in np.percentile(values, [5, 50, 95])]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("predictions")
    parser.add_argument("root")
    parser.add_argument("split")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    pred = np.load(args.predictions, allow_pickle=False)
    root = NocsRoot(args.root, args.split, recover_poses=False)
    scales, depths = [], []
    for i in range(len(root)):
        for inst in root[i].instances:
            if inst.class_id > 0 and inst.scale is not None and inst.translation is not None:
                scales.append(float(inst.scale))
                depths.append(float(inst.translation[2]))
    result = {
        "frames": len(root),
        "detections": len(pred["class_id"]),
        "ground_truth_objects": len(scales),
        "scale_p5_p50_p95": {"predicted": _percentiles(pred["scale"]),
                             "ground_truth": _percentiles(np.array(scales))},
        "depth_p5_p50_p95": {"predicted": _percentiles(pred["translation"][:, 2]),
                             "ground_truth": _percentiles(np.array(depths))},
    }  # fmt: skip
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
