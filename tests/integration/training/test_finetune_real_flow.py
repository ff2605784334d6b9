"""The NOCS REAL fine-tune, end to end, on a small root in the exact REAL encoding.

Our tiny synthetic scenes (rendered with the REAL camera at 640x480) are re-encoded as NOCS REAL
writes them: ``Real/{train,test}/scene_<n>/<idx>_{color,depth,mask,coord}.png`` with uint16 mm
depth and the 3-field meta (``inst_id cls_id model_name``), no poses (the reader recovers them
from the NOCS map), and every object as a REAL model ``obj_models/real_<split>/<name>.obj`` in
metres with its bbox ``.txt``, with holes like a scan (so the import must repair it). Then, as
the README's recipe: ``embed objects`` on its models, ``train scenegrasp experiment=finetune_real
init_from=<ckpt>``, ``eval`` on its test split.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from scenegrasp import cli
from scenegrasp.config import compose_config
from scenegrasp.nocs.frame import NocsInstance
from scenegrasp.nocs.io import write_frame
from scenegrasp.nocs.root import REAL_INTRINSICS, NocsRoot
from scenegrasp.objects.breakage import break_mesh
from scenegrasp.objects.categories import ID_TO_CATEGORY
from scenegrasp.training.train_scene import train_scenegrasp

pytestmark = pytest.mark.usefixtures("clean_run_env")

REAL_CAMERA = [
    f"scenes.config.intrinsics.fx={REAL_INTRINSICS[0, 0]}",
    f"scenes.config.intrinsics.fy={REAL_INTRINSICS[1, 1]}",
    f"scenes.config.intrinsics.cx={REAL_INTRINSICS[0, 2]}",
    f"scenes.config.intrinsics.cy={REAL_INTRINSICS[1, 2]}",
    "scenes.config.intrinsics.width=640",
    "scenes.config.intrinsics.height=480",
]
# the stage2_tiny network, given to the fine-tune too (init_from needs the same network)
TINY_NET = ["scene_net.config.rgb_stem_channels=8", "scene_net.config.depth_stem_channels=4",
            "scene_net.config.stage_widths=[8,16,16,16]", "scene_net.config.fpn_channels=8",
            "scene_net.config.dense_head_channels=8", "scene_net.config.cell_head_channels=8",
            "scene_net.config.embedding_dim=16"]  # fmt: skip


def write_real_root(source: Path, out: Path) -> dict[str, tuple[str, float]]:
    """Re-encode ``source``'s train and test frames as NOCS REAL under ``out``; returns
    ``{REAL model name: (our model id, metric scale)}``."""
    names: dict[tuple[str, float], str] = {}
    for split in ("train", "test"):
        frames = NocsRoot(source, split)
        for i in range(len(frames)):
            frame = frames[i]
            instances = []
            for inst in frame.instances:
                key = (inst.model_id, round(float(inst.scale), 6))
                category = ID_TO_CATEGORY[inst.class_id].name
                names.setdefault(key, f"{category}_{split}{len(names)}_norm")
                instances.append(NocsInstance(inst.inst_id, inst.class_id, names[key]))
            scene, idx = frame.frame_id.split("/")[1:]
            real = dataclasses.replace(frame, instances=instances, depth_clean=None, extra={})
            write_frame(real, out / "Real" / split / f"scene_{int(scene) + 1}" / idx,
                        meta_format="real", write_label=False)  # fmt: skip
            for inst in frame.instances:
                name = names[(inst.model_id, round(float(inst.scale), 6))]
                model = out / "obj_models" / f"real_{split}" / f"{name}.obj"
                if model.exists():
                    continue
                mesh_path = next((source / "obj_models").glob(f"*/*/{inst.model_id}/model.obj"))
                canonical = trimesh.load(mesh_path, force="mesh")
                scan = break_mesh(canonical, "holes", seed=i)  # open, as a scan is
                scan.apply_scale(float(inst.scale))
                model.parent.mkdir(parents=True, exist_ok=True)
                scan.export(model)
                dims = canonical.extents * float(inst.scale)
                model.with_suffix(".txt").write_text(" ".join(f"{d:.6f}" for d in dims) + "\n")
    return {name: key for key, name in names.items()}


@pytest.fixture(scope="module")
def real_root(make_scene_root, tmp_path_factory) -> tuple[Path, Path, dict]:
    source = make_scene_root("real_source", *REAL_CAMERA)
    out = tmp_path_factory.mktemp("nocs") / "nocs"
    return source, out, write_real_root(source, out)


def test_the_written_root_reads_as_nocs_real_with_the_true_poses(real_root):
    source, out, models = real_root
    assert (out / "Real" / "train").is_dir() and (out / "obj_models" / "real_test").is_dir()
    ours, real = NocsRoot(source, "train"), NocsRoot(out, "Real/train")
    assert real.flavour == "real" and len(real) == len(ours)
    first = next((out / "Real" / "train").glob("*/*_meta.txt")).read_text().split()
    assert len(first) == 3 and first[2] in models  # inst_id cls_id model_name
    for k in range(len(real)):
        truth = {i.inst_id: i for i in ours[k].instances}
        for inst in real[k].instances:
            assert inst.has_pose, inst.extra
            assert np.linalg.norm(inst.translation - truth[inst.inst_id].translation) < 0.01
            assert inst.scale == pytest.approx(models[inst.model_id][1], rel=1e-4)


def test_embed_finetune_and_eval_on_the_real_root(real_root, checkpoints, tmp_path, monkeypatch):
    source, out, models = real_root
    monkeypatch.chdir(tmp_path)
    # 1. the stage-1 embeddings of the REAL models (scan-like: the import remeshes them)
    assert cli.main(["embed", "objects", f"checkpoint={checkpoints['shape']}", f"root={out}",
                     f"hydra.run.dir={tmp_path / 'embed'}"]) == 0  # fmt: skip
    with np.load(out / "embeddings.npz") as z:
        assert set(z["model_ids"]) == set(models)
    # 2. a synthetic-trained stage-2 checkpoint to start from
    start = train_scenegrasp(compose_config(
        "train_scenegrasp",
        ["experiment=stage2_tiny", "trainer=cpu", f"data.root={source}", "trainer.max_epochs=1",
         "test=false"],
        output_dir=tmp_path / "synthetic",
    ))  # fmt: skip
    init = tmp_path / "synthetic" / start["best_checkpoint"]
    # 3. the fine-tune on Real/train, validated on Real/test
    run = tmp_path / "finetune"
    summary = train_scenegrasp(compose_config(
        "train_scenegrasp",
        ["experiment=finetune_real", "trainer=cpu", f"init_from={init}", f"data.root={out}",
         f"data.embeddings_path={out / 'embeddings.npz'}", "data.batch_size=2",
         "data.num_workers=0", "data.augment.enabled=false", "data.depth_noise=null",
         "trainer.max_epochs=1", "trainer.num_sanity_val_steps=0", "callbacks.progress_bar.refresh_rate=0",
         f"model.shape_checkpoint={checkpoints['shape']}", "model.decode.min_distance=4",
         *TINY_NET],
        output_dir=run,
    ))  # fmt: skip
    assert summary["init_from"] == str(init) and summary["global_step"] > 0
    # 4. the evaluation of the fine-tuned checkpoint on Real/test
    assert cli.main(["eval", f"run_dir={run}", "checkpoint=last", f"root={out}", "split=Real/test",
                     "flavour=real", f"out_dir={tmp_path / 'eval'}", "physics.enabled=false",
                     f"hydra.run.dir={tmp_path / 'eval_run'}"]) == 0  # fmt: skip
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["split"] == "Real/test" and metrics["frames"] == len(NocsRoot(out, "Real/test"))
    assert not metrics["missing_frames"] and "iou25" in metrics["pose_scalars"]
    for table in ("table_pose.md", "table_shape.md", "table_grasps.md"):
        assert "finetune (last.ckpt)" in (tmp_path / "eval" / table).read_text()
