"""Detection recall and precision (10 px) of a stage-2 checkpoint at several heatmap thresholds,
on a split of its run's data (one forward pass per batch, every threshold decoded from it).

    python experiments/stage2_threshold_sweep.py <run folder> [checkpoint] [split]

Prints a Markdown table: threshold, recall, precision, recall with the right class, decoded
peaks per frame, then the class and embedding figures at the GT centres. The decoding is
the real one (``decode_batch`` with the run's ``model.decode`` settings and anchor), the
matching that of the validation diagnostics (:class:`SceneDiagnostics`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from scenegrasp.data.scene_data import SceneDataModule
from scenegrasp.metrics.scene_diagnostics import SceneDiagnostics
from scenegrasp.models.scene_module import load_scene_net
from scenegrasp.models.scene_net.decode import decode_batch

THRESHOLDS = (0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)


def main(run: Path, checkpoint: str = "last.ckpt", split: str = "val") -> None:
    cfg = OmegaConf.load(run / "config.yaml")
    net, _ = load_scene_net(run / "checkpoints" / checkpoint)
    net.eval()
    data = OmegaConf.to_container(cfg.data, resolve=True)
    assert isinstance(data, dict)
    data.pop("_target_", None)
    data.update(val_split=split, num_workers=0)
    dm = SceneDataModule(**data)
    dm.setup("validate")
    decode = OmegaConf.to_container(cfg.model.decode, resolve=True)
    assert isinstance(decode, dict)
    representation = net.config.rotation
    diags = {t: SceneDiagnostics(representation) for t in THRESHOLDS}
    frames, peaks = 0, dict.fromkeys(THRESHOLDS, 0)
    for batch in dm.val_dataloader():
        with torch.no_grad():
            outputs = net(batch["rgb"], batch["depth"])
        anchor = net.pose_decoding(batch["depth"], batch["intrinsics"])
        frames += batch["rgb"].shape[0]
        for t, diag in diags.items():
            dets = decode_batch(outputs, representation, threshold=t,
                                min_distance=int(decode["min_distance"]),
                                max_peaks=int(decode["max_peaks"]), anchor=anchor,
                                centre_nms=float(decode.get("centre_nms", 0.0)))  # fmt: skip
            diag.update(outputs, batch, dets, anchor)
            peaks[t] += sum(len(d) for d in dets)
    print(f"{run} ({checkpoint}), split {split}, {frames} frames\n")
    print("| threshold | recall | precision | recall, right class | peaks per frame |")
    print("|---|---|---|---|---|")
    for t, diag in diags.items():
        r = diag.compute()
        print(f"| {t} | {r['det_recall']:.3f} | {r['det_precision']:.3f} | "
              f"{r['det_class_recall']:.3f} | {peaks[t] / max(frames, 1):.2f} |")  # fmt: skip
    print(
        "\nat the GT centres: "
        + ", ".join(
            f"{k} {r.get(k, float('nan')):.4f}"
            for k in (
                "gtcell_class_acc",
                "const_class_acc",
                "gtcell_embedding_l1",
                "const_embedding_l1",
            )
        )
    )


if __name__ == "__main__":
    torch.set_num_threads(2)
    main(Path(sys.argv[1]), *(sys.argv[2:4]))
