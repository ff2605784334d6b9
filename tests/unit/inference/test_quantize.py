"""The OpenVINO runtime, int8 quantisation of the scene network and the Table-I export check."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper

from scenegrasp.config import compose_config
from scenegrasp.evaluation.export_check import Table1Error, check_table1
from scenegrasp.inference.onnx_backend import OnnxExportError
from scenegrasp.inference.onnx_export import export_scene_net
from scenegrasp.inference.onnx_format import net_outputs
from scenegrasp.inference.predictor import Predictor
from scenegrasp.inference.quantize import QuantizeError, head_convolutions, quantize_scene_net
from scenegrasp.inference.runtimes import open_graph
from scenegrasp.models.scene_net.network import SceneGraspNet, preset_config
from scenegrasp.tasks.bench_predict import synthetic_frame
from scenegrasp.tasks.export import run_export

pytest.importorskip("onnxruntime")
pytest.importorskip("openvino")
pytestmark = [pytest.mark.usefixtures("clean_run_env"), pytest.mark.openvino]

H, W = 96, 128


def _feeds(seed: int) -> dict[str, np.ndarray]:
    rgb, depth, _ = synthetic_frame(H, W, seed)
    return {"rgb": (rgb.transpose(2, 0, 1)[None] / 255.0).astype(np.float32),
            "depth": depth[None, None]}  # fmt: skip


@pytest.fixture(scope="module")
def fp32_graph(tmp_path_factory):
    torch.manual_seed(0)
    net = SceneGraspNet(preset_config("fast", embedding_dim=32)).eval()
    path = export_scene_net(net, tmp_path_factory.mktemp("graph") / "net.onnx", H, W)
    return net, path


def test_openvino_runs_the_graph_like_onnxruntime(fp32_graph):
    net, path = fp32_graph
    names = net_outputs(net.config)
    feeds = _feeds(3)
    ort = open_graph(path, "onnxruntime", 1).run(names, feeds)
    ov = open_graph(path, "openvino", 1)
    assert set(ov.input_names) == {"rgb", "depth"}
    for name, a, b in zip(names, ort, ov.run(names, feeds), strict=True):
        # fp32 in both (OpenVINO would use bf16 on CPUs with it unless told not to)
        assert np.abs(a - b).max() <= 1e-3 * max(1.0, np.abs(a).max()), name


def test_unknown_runtime_is_named(fp32_graph):
    with pytest.raises(OnnxExportError, match="unknown runtime 'tensorrt'"):
        open_graph(fp32_graph[1], "tensorrt")


def test_head_convolutions_walk_back_through_activations():
    """conv_a -> relu -> out1; conv_a -> conv_b -> sigmoid -> out2: the heads are conv_a
    (for out1) and conv_b (for out2), not conv_a again behind conv_b."""
    w = helper.make_tensor("w", TensorProto.FLOAT, [1, 1, 1, 1], [1.0])
    nodes = [
        helper.make_node("Conv", ["x", "w"], ["a"], name="conv_a"),
        helper.make_node("Relu", ["a"], ["out1"], name="relu"),
        helper.make_node("Conv", ["a", "w"], ["b"], name="conv_b"),
        helper.make_node("Sigmoid", ["b"], ["out2"], name="sigmoid"),
    ]
    value = [helper.make_tensor_value_info(n, TensorProto.FLOAT, [1, 1, 4, 4])
             for n in ("x", "out1", "out2")]  # fmt: skip
    graph = helper.make_graph(nodes, "g", [value[0]], value[1:], initializer=[w])
    assert head_convolutions(helper.make_model(graph)) == ["conv_a", "conv_b"]


def test_int8_graph_is_quantised_keeps_its_heads_and_stays_close(fp32_graph, tmp_path):
    net, path = fp32_graph
    target = tmp_path / "int8.onnx"
    settings = quantize_scene_net(path, target, [_feeds(s) for s in range(3)])
    model = onnx.load(str(target))
    ops = [n.op_type for n in model.graph.node]
    assert ops.count("QuantizeLinear") > 10 and settings["calibration_frames"] == 3
    heads = set(settings["fp32_nodes"])
    assert heads and heads == set(head_convolutions(model))  # one per output head (shared)
    # a kept head reads its fp32 weight directly; every other convolution a dequantised int8 one
    producer = {o: n.op_type for n in model.graph.node for o in n.output}
    float_weights = {t.name for t in model.graph.initializer if t.data_type == TensorProto.FLOAT}
    for node in (n for n in model.graph.node if n.op_type == "Conv"):
        if node.name in heads:
            assert node.input[1] in float_weights, node.name
        else:
            assert producer.get(node.input[1]) == "DequantizeLinear", node.name
    names = net_outputs(net.config)
    feeds = _feeds(7)  # not a calibration frame
    reference = open_graph(path, "onnxruntime", 1).run(names, feeds)
    for runtime in ("onnxruntime", "openvino"):
        got = open_graph(target, runtime, 1).run(names, feeds)
        for name, a, b in zip(names, reference, got, strict=True):
            corr = np.corrcoef(a.ravel(), b.ravel())[0, 1]
            assert corr > 0.95, (runtime, name, corr)
    assert [p.name for p in tmp_path.iterdir()] == ["int8.onnx"]  # no temp file left


def test_quantisation_refuses_bad_settings(fp32_graph, tmp_path):
    with pytest.raises(QuantizeError, match="no calibration frames"):
        quantize_scene_net(fp32_graph[1], tmp_path / "q.onnx", [])
    with pytest.raises(QuantizeError, match="unknown calibration method 'kl'"):
        quantize_scene_net(fp32_graph[1], tmp_path / "q.onnx", [_feeds(0)], method="kl")


def test_check_table1_names_every_loss():
    results = {"torch": {"iou50": 40.0, "10deg10cm": 30.0},
               "onnxruntime/fp32": {"iou50": 40.0, "10deg10cm": 30.0},
               "openvino/int8": {"iou50": 38.5, "10deg10cm": 29.5}}  # fmt: skip
    drops = check_table1(results, "torch", max_drop=2.0)
    assert drops["openvino/int8"] == pytest.approx({"iou50": 1.5, "10deg10cm": 0.5})
    with pytest.raises(Table1Error, match=r"openvino/int8 loses 1\.5 points of iou50"):
        check_table1(results, "torch", max_drop=1.0)


def _export_cfg(checkpoints, out, *overrides):
    root = checkpoints["frame"].parent.parent.parent
    return compose_config("export", [
        f"scene_checkpoint={checkpoints['scene']}", f"out_dir={out}", "height=128",
        "width=160", f"calibration.root={root}", "calibration.frames=2", "check.split=val",
        "threads=1", *overrides], output_dir=out / "run")  # fmt: skip


def test_int8_export_is_checked_by_table1_and_loads_on_both_runtimes(checkpoints, tmp_path):
    out = tmp_path / "export"
    # the tiny network is barely trained: the test checks the mechanics, not the allowance
    manifest = run_export(_export_cfg(checkpoints, out, "precision=int8", "check.max_drop=100"))
    assert manifest["int8"]["scene_net"] == "scene_net_int8.onnx"
    results = manifest["table1"]["results"]
    assert set(results) == {"torch", "onnxruntime/fp32", "openvino/fp32", "onnxruntime/int8",
                            "openvino/int8"}  # fmt: skip
    assert results["torch"]["iou50"] == pytest.approx(results["onnxruntime/fp32"]["iou50"],
                                                      abs=1e-6)  # fmt: skip
    assert json.loads((out / "export.json").read_text())["table1"]["drops"].keys() == (
        set(results) - {"torch"})  # fmt: skip
    frame = synthetic_frame(128, 160)
    for runtime in ("onnxruntime", "openvino"):
        predictor = Predictor.from_onnx(out, runtime=runtime, precision="int8", threads=1)
        assert isinstance(predictor.predict(*frame), list)


def test_a_failed_int8_check_keeps_the_fp32_export(checkpoints, tmp_path, monkeypatch):
    import scenegrasp.tasks.export as export_task

    def fake_table1(predictors, root, split, max_frames):
        return {name: {"iou50": 30.0 - 5 * name.endswith("int8"), "10deg10cm": 20.0,
                       "frames": 2.0} for name in predictors}  # fmt: skip

    monkeypatch.setattr(export_task, "table1", fake_table1)
    out = tmp_path / "export"
    with pytest.raises(Table1Error, match=r"int8 loses 5\.0 points of iou50"):
        run_export(_export_cfg(checkpoints, out, "precision=int8"))
    kept = json.loads((out / "export.json").read_text())
    assert "int8" not in kept and "onnxruntime/int8" in kept["table1"]["results"]
    assert not (out / "scene_net_int8.onnx").exists()
    Predictor.from_onnx(out)
    with pytest.raises(OnnxExportError, match="no int8 scene network"):
        Predictor.from_onnx(out, precision="int8")


def test_a_failed_fp32_check_leaves_no_manifest(checkpoints, tmp_path, monkeypatch):
    import scenegrasp.tasks.export as export_task

    def fake_table1(predictors, root, split, max_frames):
        return {name: {"iou50": 30.0 - 3 * (name != "torch"), "10deg10cm": 20.0, "frames": 2.0}
                for name in predictors}  # fmt: skip

    monkeypatch.setattr(export_task, "table1", fake_table1)
    out = tmp_path / "export"
    with pytest.raises(Table1Error, match=r"onnxruntime/fp32 loses 3\.0 points"):
        run_export(_export_cfg(checkpoints, out))
    assert not (out / "export.json").exists()


def test_int8_without_a_calibration_root_is_refused_before_exporting(checkpoints, tmp_path):
    from scenegrasp.config import ConfigError

    cfg = _export_cfg(checkpoints, tmp_path / "export", "precision=int8", "calibration.root=null")
    with pytest.raises(ConfigError, match=r"calibration\.root"):
        run_export(cfg)
    assert not (tmp_path / "export").exists()
