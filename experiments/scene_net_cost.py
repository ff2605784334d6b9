"""GFLOP and eager CPU latency of the scene-network presets (docs/stage2.md).

    python experiments/scene_net_cost.py [--repeats 5] [--json experiments/results/scene_net_cost.json]

Batch 1, torch.set_num_threads(2), inference mode, channels-last; median of ``--repeats`` runs
after one warm-up, at 640x480 and 320x256 (inputs must be multiples of 32).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from scenegrasp.models.scene_net.flops import count_flops
from scenegrasp.models.scene_net.network import SceneGraspNet


def measure(preset: str, width: int, height: int, repeats: int) -> dict:
    net = SceneGraspNet.from_preset(preset).eval()
    rgb, depth = torch.rand(1, 3, height, width), torch.rand(1, 1, height, width)
    gflop = count_flops(net, rgb, depth).total / 1e9
    net = net.to(memory_format=torch.channels_last)
    rgb, depth = (
        rgb.to(memory_format=torch.channels_last),
        depth.to(memory_format=torch.channels_last),
    )
    times = []
    with torch.inference_mode():
        net(rgb, depth)
        for _ in range(repeats):
            t0 = time.perf_counter()
            net(rgb, depth)
            times.append(time.perf_counter() - t0)
    return {"preset": preset, "resolution": f"{width}x{height}", "gflop": round(gflop, 2),
            "ms_median": round(1e3 * statistics.median(times), 1)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(2)
    rows = [measure(p, w, h, args.repeats) for p in ("paper", "fast") for w, h in ((640, 480),
                                                                                     (320, 256))]  # fmt: skip
    for row in rows:
        print(row)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
