"""Fixtures shared by the whole test suite (unit and integration).

The tiny object set is real and built once per session (about a second). Its layout is as ``scenegrasp generate objects`` writes it: procedural mugs and cans, labelled by the
real labeller (128 points, coarse settings) at two scales each. Train has 2 instances per
category, val and test 1 each; instance ids ``<category>_<split>_<index:04d>``.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from scenegrasp.config import compose_config
from scenegrasp.grasps.labeller import DenseGraspLabeller, LabellerConfig
from scenegrasp.objects.categories import get_category
from scenegrasp.objects.mesh_io import write_obj_models_model
from scenegrasp.objects.procedural import generate_object


@pytest.fixture
def restore_logging() -> Iterator[None]:
    """Undo the root-logger set-up (handlers, level) that a CLI run through Hydra leaves behind."""
    root = logging.getLogger()
    saved = (list(root.handlers), root.level)
    yield
    for handler in root.handlers:
        if handler not in saved[0]:
            handler.close()
    root.handlers[:] = saved[0]
    root.setLevel(saved[1])


@pytest.fixture
def clean_run_env(monkeypatch, restore_logging) -> Iterator[None]:
    """No stray environment for CLI/training runs (W&B mode and folder, the root dir), and the
    logging set-up of Hydra runs undone afterwards."""
    for var in ("SCENEGRASP_ROOT", "WANDB_MODE", "WANDB_DIR"):
        monkeypatch.delenv(var, raising=False)
    yield


def _point_wandb_offline_at(monkeypatch: pytest.MonkeyPatch, home: Path) -> None:
    """W&B's own folders into ``home``, quiet, offline (no WANDB_MODE from outside)."""
    for var in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR"):
        monkeypatch.setenv(var, str(home))
    for var in ("WANDB_MODE", "WANDB_DIR", "SCENEGRASP_ROOT"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")


@pytest.fixture(scope="session")
def wandb_offline_env() -> Callable[[pytest.MonkeyPatch, Path], None]:
    """``(monkeypatch, home)``: point W&B's folders at ``home``, quiet and offline (a function,
    so that module-scoped fixtures can use it with their own ``MonkeyPatch.context()``)."""
    return _point_wandb_offline_at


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
    from scenegrasp.tasks.generate_scenes import run_generate_scenes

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


@pytest.fixture(scope="session")
def checkpoints(tmp_path_factory, tiny_object_set, make_scene_root) -> dict:
    """Tiny trained checkpoints: stage1_tiny (N = 128) on the tiny object set, then
    stage2_tiny (1 epoch) on a 160x128 scene root. ``{"run_dir", "scene", "shape", "frame"}``:
    the stage-2 run folder, the two checkpoints and a frame prefix of that root. Read-only
    (the predictor, notebook and eval tests share it)."""
    from scenegrasp.training.train import train_shapegrasp  # lightning: only when needed
    from scenegrasp.training.train_scene import train_scenegrasp

    tmp = tmp_path_factory.mktemp("tiny_checkpoints")
    s1 = tmp / "stage1"
    summary1 = train_shapegrasp(compose_config(
        "train_shapegrasp",
        ["experiment=stage1_tiny", "trainer=cpu", f"data.root={tiny_object_set}",
         "scale_figure.enabled=false", "data.n_points=128", "model.model_config.n_points=128",
         "trainer.max_epochs=1"],
        output_dir=s1,
    ))  # fmt: skip
    shape_ckpt = s1 / summary1["best_checkpoint"]
    root = make_scene_root("predictor_scenes", "scenes.config.intrinsics.height=128",
                           "scenes.config.intrinsics.cy=63.5")  # fmt: skip
    s2 = tmp / "stage2"
    summary2 = train_scenegrasp(compose_config(
        "train_scenegrasp",
        ["experiment=stage2_tiny", "trainer=cpu", f"data.root={root}", "trainer.max_epochs=1",
         "test=false", f"model.shape_checkpoint={shape_ckpt}"],
        output_dir=s2,
    ))  # fmt: skip
    prefix = sorted(Path(root).glob("*/*/*_color.png"))[0]
    return {
        "run_dir": s2,
        "scene": s2 / summary2["best_checkpoint"],
        "shape": shape_ckpt,
        "frame": Path(str(prefix)[: -len("_color.png")]),
    }


#: Predictor settings that keep every peak of the barely trained tiny network (tests only).
LOW_THRESHOLDS = {"heatmap_threshold": 0.0, "min_distance": 4, "max_peaks": 6, "gs_threshold": 0.0}


@pytest.fixture(scope="session")
def tiny_predictor(checkpoints):
    """A :class:`Predictor` of the tiny checkpoints with :data:`LOW_THRESHOLDS` (read-only)."""
    from scenegrasp.inference.predictor import Predictor

    return Predictor.from_checkpoint(checkpoints["scene"], **LOW_THRESHOLDS)


@pytest.fixture(scope="session")
def tiny_frame(checkpoints):
    """The first frame of the tiny checkpoints' 160x128 scene root, read (read-only)."""
    from scenegrasp.nocs.io import read_frame

    return read_frame(checkpoints["frame"], allow_empty=True)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked ``openvino`` run last (see :func:`pytest_unconfigure`)."""
    items.sort(key=lambda item: item.get_closest_marker("openvino") is not None)


_EXIT_STATUS: list[int] = []


@pytest.hookimpl(trylast=True)
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """End a test process that loaded OpenVINO without the interpreter's finalisation.

    With OpenVINO 2026.5 loaded, this suite's process died with SIGSEGV (exit 139, no Python
    traceback): at interpreter exit after every test had passed, or, when the OpenVINO tests
    ran mid-suite, during a later test (the object-set job's crashing-worker test). Standalone
    scripts (OpenVINO with the same libraries, exit after use, sessions freed by the cycle
    collector) exit cleanly, so it is left to find; the OpenVINO tests run last and the
    process ends here with pytest's exit status.
    """
    if "openvino" in sys.modules and _EXIT_STATUS:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])
