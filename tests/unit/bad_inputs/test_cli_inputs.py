"""Bad ``scenegrasp`` command lines: each is refused with one line naming the key or file (and
the fix), the right exit status, no traceback, and before any heavy work (no case trains or
generates anything: each is refused by a check that runs first, in about a second).

``{file}``, ``{folder}``, ``{root120}``, ``{root128}``, ``{rgb}`` and ``{depth}`` in a case's
arguments are a regular file, an empty folder, NOCS-layout scene roots of one 160 x 120 and one
160 x 128 frame (only its colour image: nothing gets far enough to read more) and an RGB-D
image pair, made in the test's temp folder.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from bad_inputs.conftest import assert_cli_refused


@dataclass(frozen=True)
class Case:
    id: str
    args: tuple[str, ...]
    code: int
    names: tuple[str, ...]
    #: text that must not be in the output (e.g. a sweep's first job being launched)
    absent: tuple[str, ...] = ()


#: stage 2 on the 160 x 128 root: train split only, a small network, nothing reads a frame
STAGE2_128 = ("data.root={root128}", "data.val_split=null", "test=false", "trainer=cpu",
              "experiment=stage2_tiny", "logger=csv")  # fmt: skip

CASES = [
    # -- wrong-type overrides, refused before the task runs (scenegrasp.config_types)
    Case("predict-intrinsics-string", ("predict", "intrinsics=abc"), 1,
         ("config key intrinsics", "list of numbers", "'abc'", "intrinsics=[")),
    Case("predict-intrinsics-item", ("predict", "intrinsics=[1,2,3,x]"), 1,
         ("config key intrinsics", "item 3 is the string 'x'")),
    Case("scenes-frames-string", ("generate", "scenes", "scenes.config.frames_per_scene=abc"), 1,
         ("config key scenes.config.frames_per_scene", "an integer", "'abc'",
          "scenes.config.frames_per_scene=5")),
    Case("scenes-frames-fraction", ("generate", "scenes", "scenes.config.frames_per_scene=2.5"),
         1, ("scenes.config.frames_per_scene", "an integer", "2.5")),
    Case("scenes-list-scalar", ("generate", "scenes", "scenes.config.layout.n_objects=3"), 1,
         ("scenes.config.layout.n_objects", "a list of integers", "n_objects=[2,6]")),
    Case("train-max-epochs-string", ("train", "shapegrasp", "trainer.max_epochs=abc"), 1,
         ("config key trainer.max_epochs", "an integer", "'abc'", "trainer.max_epochs=200")),
    Case("train-force-add-string", ("train", "shapegrasp", "++trainer.max_epochs=abc"), 1,
         ("trainer.max_epochs", "an integer", "'abc'")),
    Case("train-experiment-default", ("train", "shapegrasp", "experiment=stage1_tiny",
                                      "trainer.max_epochs=abc"), 1,
         ("trainer.max_epochs", "'abc'", "trainer.max_epochs=2")),
    Case("eval-oracle-rotation", ("eval", "oracle.rotation_deg=abc"), 1,
         ("config key oracle.rotation_deg", "a number", "'abc'")),
    Case("eval-oracle-scalar", ("eval", "oracle=abc"), 1,
         ("config key oracle", "a mapping", "oracle.rotation_deg=")),
    Case("eval-oracle-mapping-field", ("eval", "oracle={rotation_deg:abc}"), 1,
         ("oracle.rotation_deg", "a number", "'abc'")),
    Case("eval-bool-string", ("eval", "grasps.enabled=maybe"), 1,
         ("config key grasps.enabled", "true or false", "'maybe'")),
    Case("eval-int-fraction", ("eval", "min_visible_pixels=1.5"), 1,
         ("min_visible_pixels", "an integer", "1.5")),
    Case("pipeline-list-string", ("pipeline", "skip=objects"), 1,
         ("config key skip", "a list", "'objects'")),
    Case("sweep-bad-value", ("train", "shapegrasp", "-m", "trainer.max_epochs=1,abc"), 1,
         ("trainer.max_epochs", "'abc'"), absent=("Launching",)),
    Case("sweep-range-and-group", ("train", "shapegrasp", "-m", "trainer=cpu,default",
                                   "seed=range(0,2)", "trainer.max_epochs=abc"), 1,
         ("trainer.max_epochs", "'abc'"), absent=("Launching",)),
    # -- a config that does not compose or resolve
    Case("group-option-typo", ("train", "shapegrasp", "trainer=cpuu"), 1, ("trainer/cpuu",)),
    Case("hydra-group-typo", ("train", "shapegrasp", "hydra/launcher=nope"), 1,
         ("hydra/launcher/nope",)),
    Case("unknown-key-without-plus", ("train", "shapegrasp", "trainer.max_epoch=3"), 1,
         ("trainer.max_epoch",)),
    Case("interpolation-unresolved", ("predict", "out_dir=${nope}"), 1,
         ("config key out_dir", "does not resolve", "'nope'")),
    # -- the command line itself
    Case("unknown-command", ("frobnicate",), 2, ("unknown command", "'frobnicate'")),
    Case("unknown-subcommand", ("train", "shapegrsp"), 2,
         ("unknown 'train' command", "'shapegrsp'", "did you mean 'shapegrasp'")),
    Case("json-without-path", ("bench", "eval", "--json"), 2, ("--json needs a file path",)),
    Case("json-not-bench", ("generate", "objects", "--json", "x.json"), 2,
         ("--json is only for bench commands", "generate objects")),
    Case("json-unwritable", ("bench", "eval", "--json", "/proc/x.json"), 2,
         ("--json /proc/x.json", "cannot be written")),
    Case("json-is-folder", ("bench", "eval", "--json", "{folder}"), 2,
         ("--json {folder} is a folder", "bench.json")),
    Case("json-under-file", ("bench", "eval", "--json", "{file}/x.json"), 2,
         ("--json {file}/x.json", "its folder {file} is a file")),
    Case("multirun-with-value", ("train", "shapegrasp", "--multirun=3"), 2, ("--multirun",)),
    Case("cfg-bad-choice", ("train", "shapegrasp", "--cfg", "bogus"), 2, ("--cfg", "'bogus'")),
    # -- output folders that cannot be used (scenegrasp.utils.jobs.check_out_dir)
    Case("objects-out-dir-proc", ("generate", "objects", "out_dir=/proc/x"), 1,
         ("out_dir=/proc/x", "cannot be written")),
    Case("objects-out-dir-file", ("generate", "objects", "out_dir={file}"), 1,
         ("out_dir={file} is a file", "give a folder path")),
    Case("scenes-out-dir-under-file", ("generate", "scenes", "out_dir={file}/x"), 1,
         ("out_dir={file}/x sits under {file}", "which is a file")),
    Case("predict-out-dir-under-file", ("predict", "out_dir={file}/x/y"), 1,
         ("out_dir={file}/x/y sits under {file}",)),
    Case("eval-out-dir-proc", ("eval", "out_dir=/proc/x"), 1, ("out_dir=/proc/x", "cannot")),
    Case("pipeline-out-dir-proc", ("pipeline", "out_dir=/proc/x/y"), 1,
         ("out_dir=/proc/x/y", "cannot be written")),
    Case("check-labels-out-dir-file", ("check", "labels", "out_dir={file}"), 1,
         ("out_dir={file} is a file",)),
    Case("run-folder-proc", ("predict", "hydra.run.dir=/proc/x"), 1,
         ("hydra.run.dir=/proc/x", "cannot be written")),
    Case("sweep-folder-under-file", ("train", "shapegrasp", "-m", "hydra.sweep.dir={file}/s"), 1,
         ("hydra.sweep.dir={file}/s sits under {file}",)),
    Case("log-dir-under-file", ("eval", "paths.log_dir={file}/logs"), 1,
         ("paths.log_dir={file}/logs sits under {file}",)),
    # -- inputs that do not exist, named by the task's first check
    Case("predict-missing-frame", ("predict", "frame=/nonexistent/0000"), 1,
         ("/nonexistent/0000_color.png", "not found")),
    Case("predict-missing-rgb", ("predict", "rgb=/nonexistent.png", "depth=/nonexistent.png",
                                 "intrinsics=[1,2,3,4]"), 1, ("/nonexistent.png", "not found")),
    Case("predict-intrinsics-shape", ("predict", "frame=/nonexistent/0000",
                                      "intrinsics=[1,2,3]"), 1,
         ("intrinsics", "[fx, fy, cx, cy] or a 3x3 K")),
    Case("eval-missing-root", ("eval", "root=/nonexistent"), 1, ("/nonexistent/test", "not found")),
    Case("eval-missing-run-dir", ("eval", "run_dir=/nonexistent"), 1, ("run_dir=/nonexistent",)),
    Case("retest-missing-run-dir", ("retest", "run_dir=/nonexistent"), 1,
         ("run_dir=/nonexistent", "no such folder")),
    Case("embed-without-checkpoint", ("embed", "objects", "root=/nonexistent"), 1,
         ("checkpoint=", "is required")),
    Case("check-labels-missing-root", ("check", "labels", "root=/nonexistent"), 1,
         ("root=/nonexistent", "obj_models")),
    Case("objects-unknown-category", ("generate", "objects", "objects.categories=[bogus]"), 1,
         ("objects.categories", "'bogus'")),
    Case("objects-negative-workers", ("generate", "objects", "workers=-1"), 1,
         ("workers", "-1")),
    Case("pipeline-unknown-step", ("pipeline", "skip=[bogus]"), 1, ("skip", "'bogus'")),
    Case("train-missing-object-set", ("train", "shapegrasp", "data.root=/nonexistent"), 1,
         ("data.root=/nonexistent", "object set not found")),
    # -- stage 2 on frames the network cannot take: one line, before anything is built
    Case("stage2-frames-160x120", ("train", "scenegrasp", "data.root={root120}", "trainer=cpu"), 1,
         ("data.root={root120}", "160 x 120", "multiples of 32", "scenes.config.intrinsics")),
    Case("stage2-missing-split", ("train", "scenegrasp", "data.root={root120}",
                                  "data.train_split=nope"), 1,
         ("data.train_split=nope", "its folders: train")),
    Case("stage2-missing-val-split", ("train", "scenegrasp", "data.root={root128}"), 1,
         ("data.val_split=val", "data.val_split=null to skip it")),
    # -- values a constructor refuses: one line naming the config, not Hydra's traceback
    Case("stage2-data-refused", ("train", "scenegrasp", *STAGE2_128, "data.batch_size=0"), 1,
         ("the data config", "data.batch_size must be a positive int, got 0")),
    Case("stage2-network-refused", ("train", "scenegrasp", *STAGE2_128,
                                    "scene_net.config.block=foo"), 1,
         ("the model, scene_net.config or loss config", "'foo'")),
    Case("stage2-trainer-refused", ("train", "scenegrasp", *STAGE2_128, "trainer.max_epochs=-5"),
         1, ("the trainer config", "max_epochs", "-5")),
    Case("stage1-data-refused", ("train", "shapegrasp", "data.root={objects}", "data.batch_size=0"),
         1, ("the data config", "batch_size")),
    Case("stage1-trainer-refused", ("train", "shapegrasp", "data.root={objects}",
                                    "trainer.max_epochs=-5"), 1, ("the trainer config", "-5")),
    Case("scenes-frames-zero", ("generate", "scenes", "scenes.config.frames_per_scene=0",
                                "objects_root={objects}", "out_dir={folder}/scenes"), 1,
         ("scenes.config", "frames_per_scene")),
    Case("bench-predict-unknown-preset", ("bench", "predict", "presets=[nope]"), 1,
         ("presets", "nope")),
    Case("experimental-rerun-refused", ("eval", "--experimental-rerun", "{file}"), 2,
         ("--experimental-rerun is refused", "unpickles")),
    Case("stage2-missing-embeddings", ("train", "scenegrasp", *STAGE2_128,
                                       "data.embeddings_path=/nonexistent.npz"), 1,
         ("data.embeddings_path", "/nonexistent.npz", "not found")),
    Case("predict-missing-checkpoint", ("predict", "rgb={rgb}", "depth={depth}",
                                        "intrinsics=[100,100,80,64]",
                                        "scene_checkpoint=/nonexistent.ckpt"), 1,
         ("scene_checkpoint", "/nonexistent.ckpt", "not found")),
]  # fmt: skip

# Inputs of the right type by design: the type check lets them through, and the task then
# refuses them for their missing data (the line named), so nothing heavy runs.
ACCEPTED = [
    Case("int-for-int", ("train", "shapegrasp", "trainer.max_epochs=3", "data.root=/nonexistent"),
         1, ("data.root=/nonexistent",)),
    Case("integral-float-for-int", ("train", "shapegrasp", "trainer.max_epochs=3.0",
                                    "data.root=/nonexistent"), 1, ("data.root=/nonexistent",)),
    Case("null-for-int", ("train", "shapegrasp", "trainer.max_epochs=null",
                          "data.root=/nonexistent"), 1, ("data.root=/nonexistent",)),
    Case("interpolation-for-int", ("train", "shapegrasp", "trainer.max_epochs=${seed}",
                                   "data.root=/nonexistent"), 1, ("data.root=/nonexistent",)),
    Case("fraction-for-lightning-limit", ("train", "shapegrasp", "debug=limit",
                                          "trainer.limit_train_batches=0.5",
                                          "data.root=/nonexistent"), 1,
         ("data.root=/nonexistent",)),
    Case("string-for-lightning-devices", ("train", "shapegrasp", "trainer.devices=auto",
                                          "data.root=/nonexistent"), 1,
         ("data.root=/nonexistent",)),
    Case("added-key-left-alone", ("train", "shapegrasp", "+foo=abc", "data.root=/nonexistent"),
         1, ("data.root=/nonexistent",)),
    Case("intrinsics-four-numbers", ("predict", "intrinsics=[1,2,3,4]",
                                     "frame=/nonexistent/0000"), 1, ("0000_color.png",)),
    Case("intrinsics-3x3", ("predict", "intrinsics=[[1,0,2],[0,1,2],[0,0,1]]",
                            "frame=/nonexistent/0000"), 1, ("0000_color.png",)),
    Case("int-for-float", ("eval", "oracle.rotation_deg=5", "root=/nonexistent"), 1,
         ("/nonexistent/test",)),
    Case("writable-out-dir", ("eval", "out_dir={folder}/new/eval", "root=/nonexistent"), 1,
         ("/nonexistent/test",)),
]  # fmt: skip


@pytest.fixture(scope="module", autouse=True)
def _task_modules_imported():
    """Import the heavy task modules (torch, Lightning) once, outside any one case's captured
    output: their import is not part of a refusal's cost, and Lightning's own log handler,
    made at import, must not hold a case's capture stream (closed after that case)."""
    from scenegrasp.cli import COMMANDS, _load_task

    for cmd in COMMANDS:
        if cmd.group in ("predict", "train", "eval", "generate", "pipeline"):
            _load_task(cmd.task)


@pytest.fixture
def inputs(tmp_path, tiny_object_set) -> dict[str, str]:
    """The files the cases name (see the module docstring)."""
    import numpy as np
    from PIL import Image

    file = tmp_path / "a_file.txt"
    file.write_text("not a folder\n")
    folder = tmp_path / "a_folder"
    folder.mkdir()
    paths = {"file": str(file), "folder": str(folder), "objects": str(tiny_object_set)}
    for name, height in (("root120", 120), ("root128", 128)):
        frame = tmp_path / name / "train" / "00000" / "0000_color.png"
        frame.parent.mkdir(parents=True)
        Image.new("RGB", (160, height)).save(frame)
        paths[name] = str(tmp_path / name)
    rgb, depth = tmp_path / "img_color.png", tmp_path / "img_depth.png"
    Image.new("RGB", (160, 128)).save(rgb)
    Image.fromarray(np.full((128, 160), 500, dtype=np.uint16)).save(depth)  # 0.5 m everywhere
    return {**paths, "rgb": str(rgb), "depth": str(depth)}


def _fill(texts: tuple[str, ...], inputs: dict[str, str]) -> list[str]:
    out = []
    for text in texts:
        for name, value in inputs.items():
            text = text.replace(f"{{{name}}}", value)
        out.append(text)
    return out


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_refused_in_one_line(run_cli, inputs, case):
    outcome = run_cli(*_fill(case.args, inputs))
    assert_cli_refused(outcome, case.code, _fill(case.names, inputs))
    for text in case.absent:
        assert text not in outcome.text, outcome.text[-3000:]


@pytest.mark.parametrize("case", ACCEPTED, ids=[c.id for c in ACCEPTED])
def test_value_of_the_right_type_passes_the_type_check(run_cli, inputs, case):
    outcome = run_cli(*_fill(case.args, inputs))
    assert_cli_refused(outcome, case.code, _fill(case.names, inputs))
    assert "config key" not in outcome.text, outcome.text[-3000:]


def test_a_refused_out_dir_leaves_nothing_behind(run_cli, inputs):
    target = Path(inputs["folder"]) / "new" / "x"
    outcome = run_cli("generate", "objects", f"out_dir={target}", "objects.categories=[bogus]")
    assert_cli_refused(outcome, 1, ["objects.categories"])
    assert not (Path(inputs["folder"]) / "new").exists()  # the probe's folders are removed


def test_a_refused_sweep_starts_no_job(run_cli, tmp_path):
    outcome = run_cli("eval", "-m", "oracle.seed=0,1,abc")
    assert_cli_refused(outcome, 1, ["config key oracle.seed", "'abc'"])
    assert not (tmp_path / "outputs").exists()


@pytest.mark.parametrize(
    "args",
    [("--help",), ("train", "shapegrasp", "--cfg", "job"), ("generate", "--help")],
    ids=["help", "hydra-cfg", "group-help"],
)
def test_closed_stdout_ends_quietly(tmp_path, args):
    """``scenegrasp --help | head``: the reader is gone before anything is written."""
    env = {k: v for k, v in os.environ.items() if k != "SCENEGRASP_ROOT"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "scenegrasp.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
        env=env,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read().decode()
    code = proc.wait(timeout=120)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert code == 141, (code, err)  # 128 + SIGPIPE, like a writer the pipe killed
