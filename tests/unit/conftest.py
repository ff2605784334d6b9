"""A tiny real object set for the unit tests, built once per session (about a second).

Layout as ``scenegrasp generate objects`` writes it: procedural mugs and cans, labelled by the
real labeller (128 points, coarse settings) at two scales each. Train has 2 instances per
category, val and test 1 each; instance ids ``<category>_<split>_<index:04d>``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from scenegrasp.grasps.labeller import DenseGraspLabeller, LabellerConfig
from scenegrasp.objects.categories import get_category
from scenegrasp.objects.mesh_io import write_obj_models_model
from scenegrasp.objects.procedural import generate_object

TINY_CATEGORIES = ("can", "mug")
TINY_INSTANCES = {"train": 2, "val": 1, "test": 1}
TINY_SCALES = (0.12, 0.2)
TINY_POINTS = 128


def build_object_set(
    root: Path,
    categories=TINY_CATEGORIES,
    instances=TINY_INSTANCES,
    scales=TINY_SCALES,
    n_points: int = TINY_POINTS,
) -> Path:
    """Write an object set (meshes + grasp labels) under ``root``; returns ``root``."""
    labeller = DenseGraspLabeller(
        LabellerConfig(n_points=n_points, n_approaches=4, sdf_resolution=32)
    )
    seed = 0
    for split, count in instances.items():
        for cat in categories:
            synset = get_category(cat).synset
            for i in range(count):
                inst = f"{cat}_{split}_{i:04d}"
                mesh = generate_object(cat, seed)
                seed += 1
                write_obj_models_model(root / "obj_models", split, synset, inst, mesh)
                folder = root / "grasp_labels" / split / synset / inst
                for k, lab in enumerate(labeller.label(mesh, scales, seed=seed)):
                    lab.save(folder / f"scale_{k}.npz")
    return root


@pytest.fixture(scope="session")
def tiny_object_set(tmp_path_factory) -> Path:
    """Root of the tiny object set (read-only: copy it before changing anything)."""
    return build_object_set(tmp_path_factory.mktemp("tiny_object_set"))


@pytest.fixture(scope="session")
def tiny_object_set_spec() -> dict:
    """What :func:`tiny_object_set` holds (categories, instances per split, scales, points)."""
    return {
        "categories": TINY_CATEGORIES,
        "instances": TINY_INSTANCES,
        "scales": TINY_SCALES,
        "n_points": TINY_POINTS,
    }


@pytest.fixture(scope="session")
def make_scene_root(tmp_path_factory, tiny_object_set):
    """``make(name, *overrides)``: a scene root generated from :func:`tiny_object_set` with
    ``scenes=tiny`` in-process (no contact sheet), plus Hydra ``overrides``; returns its path."""
    from scenegrasp.config import compose_config
    from scenegrasp.scenes.generate import run_generate_scenes

    def make(name: str, *overrides: str) -> Path:
        tmp = tmp_path_factory.mktemp(name)
        cfg = compose_config(
            "generate_scenes",
            ["scenes=tiny", f"objects_root={tiny_object_set}", f"out_dir={tmp / 'scenes'}",
             "workers=0", "contact_sheet.enabled=false", *overrides],
            output_dir=tmp / "run",
        )  # fmt: skip
        return run_generate_scenes(cfg)

    return make
