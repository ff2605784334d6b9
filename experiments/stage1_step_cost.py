"""Cost of one stage-1 training step per item for decoded/input N = 2048 and 1024 (docs/stage1.md).

    python experiments/stage1_step_cost.py [--root data/generated/objects/default] [--batch 16]

Forward, loss, backward and an Adam step of the paper-sized network (decoder widths 512, 1024) on
real batches of the object set, torch.set_num_threads(2); median of 5 steps after one warm-up.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from omegaconf import OmegaConf

from scenegrasp.config import config_dir
from scenegrasp.data.shape_grasp import ShapeGraspDataModule
from scenegrasp.models.shape_grasp_module import ShapeGraspModule


def step_cost(root: str, n_points: int, batch: int) -> float:
    loss = OmegaConf.to_container(OmegaConf.load(config_dir() / "loss" / "shapegrasp.yaml"))
    loss.update(max_width=0.08, n_width_bins=10, top_k=n_points // 4)  # the paper's quarter
    dm = ShapeGraspDataModule(root=root, batch_size=batch, num_workers=0, n_points=n_points)
    dm.setup("fit")
    batch_data = next(iter(dm.train_dataloader()))
    module = ShapeGraspModule(model_config={"n_points": n_points}, loss_config=loss)
    opt = torch.optim.Adam(module.parameters(), 1e-4)
    times = []
    for _ in range(6):
        t0 = time.perf_counter()
        _, losses = module._loss(batch_data)
        losses["loss"].backward()
        opt.step()
        opt.zero_grad()
        times.append(time.perf_counter() - t0)
    return statistics.median(times[1:]) / batch


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--root", default="data/generated/objects/default")
    parser.add_argument("--batch", type=int, default=16)
    args = parser.parse_args()
    torch.set_num_threads(2)
    for n in (2048, 1024):
        print(f"N = {n}: {1e3 * step_cost(args.root, n, args.batch):.0f} ms per item")


if __name__ == "__main__":
    main()
