"""The walk-through notebook ``notebooks/predict_and_inspect.ipynb``.

Fast tests: the file is valid nbformat v4 stored without outputs, every code cell compiles, and
its first cell (the inputs contract) finds the checkpoints and the frame from the environment or
from ``pipeline.json``, or says to run ``scenegrasp pipeline``. The slow test executes the whole
notebook with nbclient on tiny trained checkpoints (made as the ``checkpoints`` fixture of
``test_predictor.py`` makes them) and checks the files it writes and the objects table it prints.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import cv2
import pytest

from scenegrasp.config import compose_config
from scenegrasp.nocs.io import read_frame

nbformat = pytest.importorskip("nbformat")

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "predict_and_inspect.ipynb"
ENV_VARS = (
    "SCENEGRASP_SCENE_CKPT",
    "SCENEGRASP_SHAPE_CKPT",
    "SCENEGRASP_FRAME",
    "SCENEGRASP_PIPELINE_DIR",
    "SCENEGRASP_NOTEBOOK_OUT",
    "SCENEGRASP_HEATMAP_THRESHOLD",
    "SCENEGRASP_GS_THRESHOLD",
    "SCENEGRASP_ONNX_DIR",
)

pytestmark = pytest.mark.usefixtures("clean_run_env")


def _read() -> nbformat.NotebookNode:
    return nbformat.read(NOTEBOOK, as_version=nbformat.NO_CONVERT)


def _code_cells(nb) -> list:
    return [c for c in nb.cells if c.cell_type == "code"]


@pytest.fixture
def no_notebook_env(monkeypatch):
    for var in ENV_VARS:
        monkeypatch.delenv(var, raising=False)


# --------------------------------------------------------------------------------------------
# Fast: the file itself and the inputs contract
# --------------------------------------------------------------------------------------------


def test_notebook_is_valid_v4_without_outputs():
    nb = _read()
    assert nb.nbformat == 4
    nbformat.validate(nb)
    assert nb.metadata.kernelspec.name == "python3"
    cells = _code_cells(nb)
    assert len(cells) >= 7
    for cell in cells:
        assert cell.outputs == [], cell.source[:60]
        assert cell.execution_count is None, cell.source[:60]


def test_every_code_cell_compiles():
    for i, cell in enumerate(_code_cells(_read())):
        assert not re.search(r"^\s*[%!]", cell.source, re.M), f"cell {i} uses an IPython magic"
        compile(cell.source, f"<notebook cell {i}>", "exec")


def _run_first_cell(tmp_path: Path) -> dict:
    """Execute the notebook's first code cell (the inputs contract) in-process."""
    source = _code_cells(_read())[0].source
    namespace: dict = {"__name__": "__notebook__"}
    exec(compile(source, "<notebook cell 0>", "exec"), namespace)
    return namespace


def test_first_cell_without_inputs_says_to_run_the_pipeline(no_notebook_env, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SCENEGRASP_PIPELINE_DIR", str(tmp_path / "nothing_here"))
    with pytest.raises(FileNotFoundError, match=r"scenegrasp pipeline"):
        _run_first_cell(tmp_path)


def test_first_cell_reads_pipeline_json(no_notebook_env, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "scenes"
    for prefix in ("test/scene_b/0000", "test/scene_a/0003", "test/scene_a/0001"):
        (root / prefix).parent.mkdir(parents=True, exist_ok=True)
        (root / f"{prefix}_color.png").write_bytes(b"")
    (root / "train" / "scene_0").mkdir(parents=True)
    (root / "train" / "scene_0" / "0000_color.png").write_bytes(b"")
    for name in ("stage2.ckpt", "stage1.ckpt"):
        (tmp_path / name).write_bytes(b"")
    pipeline = tmp_path / "pipe"
    pipeline.mkdir()
    (pipeline / "pipeline.json").write_text(json.dumps({
        "scene_checkpoint": str(tmp_path / "stage2.ckpt"),
        "shape_checkpoint": "stage1.ckpt",  # relative: to the working directory
        "scene_root": str(root),
    }))  # fmt: skip
    monkeypatch.setenv("SCENEGRASP_PIPELINE_DIR", str(pipeline))
    monkeypatch.setenv("SCENEGRASP_NOTEBOOK_OUT", str(tmp_path / "nb_out"))
    monkeypatch.setenv("SCENEGRASP_HEATMAP_THRESHOLD", "0.25")
    ns = _run_first_cell(tmp_path)
    assert ns["SCENE_CKPT"] == (tmp_path / "stage2.ckpt").resolve()
    assert ns["SHAPE_CKPT"] == (tmp_path / "stage1.ckpt").resolve()
    assert ns["FRAME"] == (root / "test" / "scene_a" / "0001").resolve()
    assert ns["OUT_DIR"] == tmp_path / "nb_out" and ns["OUT_DIR"].is_dir()
    assert ns["OVERRIDES"] == {"heatmap_threshold": 0.25}
    assert ns["ONNX_DIR"] is None
    (pipeline / "pipeline.json").write_text(json.dumps({"scene_checkpoint": "stage2.ckpt"}))
    with pytest.raises(ValueError, match=r"pipeline\.json has no scene_root"):
        _run_first_cell(tmp_path)


def test_first_cell_prefers_the_environment(no_notebook_env, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s2.ckpt").write_bytes(b"")
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "0007_color.png").write_bytes(b"")
    monkeypatch.setenv("SCENEGRASP_PIPELINE_DIR", str(tmp_path / "nothing_here"))
    monkeypatch.setenv("SCENEGRASP_SCENE_CKPT", str(tmp_path / "s2.ckpt"))
    monkeypatch.setenv("SCENEGRASP_FRAME", str(tmp_path / "f" / "0007"))
    ns = _run_first_cell(tmp_path)
    assert ns["SHAPE_CKPT"] is None  # the stage-2 checkpoint names its stage-1 one
    assert ns["FRAME"] == (tmp_path / "f" / "0007").resolve()
    assert ns["OUT_DIR"].is_dir()
    monkeypatch.setenv("SCENEGRASP_FRAME", str(tmp_path / "f" / "0007_color.png"))
    with pytest.raises(FileNotFoundError, match=r"without _color\.png"):
        _run_first_cell(tmp_path)


# --------------------------------------------------------------------------------------------
# Slow: the whole notebook on tiny trained checkpoints
# --------------------------------------------------------------------------------------------


def _kernel_manager(tmp_path: Path):
    """A kernel manager whose ``python3`` kernel is this interpreter (a kernelspec written into
    ``tmp_path``), whatever kernels the machine has installed."""
    from ipykernel.kernelspec import install
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager

    spec_dir = Path(install(prefix=str(tmp_path / "jupyter"), kernel_name="python3"))
    assert json.loads((spec_dir / "kernel.json").read_text())["argv"][0] == sys.executable
    specs = KernelSpecManager(kernel_dirs=[str(spec_dir.parent)])
    return KernelManager(kernel_name="python3", kernel_spec_manager=specs)


def _stdout(nb) -> str:
    return "".join(
        out.get("text", "")
        for cell in _code_cells(nb)
        for out in cell.outputs
        if out.output_type == "stream" and out.name == "stdout"
    )


def _execute(tmp_path: Path, monkeypatch, checkpoints: dict, **env: str):
    """Run the whole notebook on the tiny checkpoints (files into ``tmp_path / "nb_out"``)."""
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("SCENEGRASP_SCENE_CKPT", str(checkpoints["scene"]))
    monkeypatch.setenv("SCENEGRASP_SHAPE_CKPT", str(checkpoints["shape"]))
    monkeypatch.setenv("SCENEGRASP_FRAME", str(checkpoints["frame"]))
    monkeypatch.setenv("SCENEGRASP_NOTEBOOK_OUT", str(tmp_path / "nb_out"))
    # the 1-epoch network's heatmap is weak: every local maximum is a detection
    monkeypatch.setenv("SCENEGRASP_HEATMAP_THRESHOLD", "0.0")
    monkeypatch.setenv("SCENEGRASP_GS_THRESHOLD", "0.0")
    monkeypatch.setenv("SCENEGRASP_PIPELINE_DIR", str(tmp_path / "no_pipeline"))
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    nb = _read()
    client = nbclient.NotebookClient(
        nb,
        km=_kernel_manager(tmp_path),
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    try:
        client.execute()
    finally:
        nbformat.write(nb, tmp_path / "executed.ipynb")  # for a look when it fails
    errors = [o for c in _code_cells(nb) for o in c.outputs if o.output_type == "error"]
    assert errors == []
    return nb


@pytest.mark.slow
def test_notebook_runs_on_tiny_checkpoints(checkpoints, no_notebook_env, monkeypatch, tmp_path):
    nb = _execute(tmp_path, monkeypatch, checkpoints)
    out = tmp_path / "nb_out"
    frame = read_frame(checkpoints["frame"], allow_empty=True)
    png = out / "overlay.png"
    assert png.stat().st_size > 0
    img = cv2.imread(str(png), cv2.IMREAD_COLOR)
    assert img is not None and img.shape == frame.color.shape
    glb = out / "scene.glb"
    assert glb.stat().st_size > 0 and glb.read_bytes()[:4] == b"glTF"
    assert (out / "view3d.png").stat().st_size > 0
    assert (out / "predictions.npz").stat().st_size > 0

    text = _stdout(nb)
    header = re.search(r"^\s*#\s+category\s+score\s+t_x\s+t_y\s+t_z\s+scale\s+n_grasps\s+"
                       r"best_width\s*$", text, re.M)  # fmt: skip
    assert header, text
    rows = re.findall(
        r"^\s*\d+\s+[a-z_]+\s+\d\.\d{3}\s+(?:-?\d+\.\d{3}\s+){4}\d+\s+\S+$", text, re.M
    )
    count = re.search(r"^(\d+) objects predicted", text, re.M)
    assert count and int(count.group(1)) == len(rows) > 0, text
    assert "SCENEGRASP_ONNX_DIR is not set" in text


@pytest.mark.slow
def test_notebook_compares_with_onnx(checkpoints, no_notebook_env, monkeypatch, tmp_path):
    """Step 7 with an export folder (skipped without onnx / onnxruntime or the exporter)."""
    pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from scenegrasp.inference import Predictor

    if not hasattr(Predictor, "from_onnx"):
        pytest.skip("this scenegrasp has no Predictor.from_onnx")
    export_task = pytest.importorskip("scenegrasp.tasks.export")
    onnx_dir = tmp_path / "onnx"
    export_task.run_export(compose_config(
        "export", [f"scene_checkpoint={checkpoints['scene']}",
                   f"shape_checkpoint={checkpoints['shape']}", f"out_dir={onnx_dir}",
                   "height=128", "width=160"],
        output_dir=tmp_path / "export_run",
    ))  # fmt: skip
    nb = _execute(tmp_path, monkeypatch, checkpoints, SCENEGRASP_ONNX_DIR=str(onnx_dir))
    text = _stdout(nb)
    assert re.search(r"^ONNX: \d+ objects in \d+ ms \(PyTorch: \d+\)$", text, re.M), text
    diff = re.search(r"largest translation difference \(ONNX - PyTorch\): ([\d.]+) mm", text)
    assert diff and float(diff.group(1)) < 1.0, text
