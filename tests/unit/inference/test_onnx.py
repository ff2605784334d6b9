"""ONNX export, the onnxruntime predictor, and ``scenegrasp bench predict``.

Random-weight networks at small sizes: an export takes seconds and what is compared (torch vs
onnxruntime on the same inputs) does not depend on training.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from scenegrasp import cli
from scenegrasp.config import ConfigError, compose_config
from scenegrasp.inference.onnx_backend import OnnxExportError, read_manifest
from scenegrasp.inference.onnx_export import (
    MANIFEST_FILE,
    ExportError,
    export_predictor,
    max_differences,
)
from scenegrasp.inference.predictor import Predictor, TrainingCamera
from scenegrasp.models.scene_net.network import SceneGraspNet, preset_config
from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig
from scenegrasp.tasks.bench_predict import PlantedPeaks, run_bench_predict, synthetic_frame
from scenegrasp.tasks.export import run_export
from scenegrasp.tasks.predict import run_predict

pytest.importorskip("onnxruntime")
pytestmark = pytest.mark.usefixtures("clean_run_env")

H, W = 96, 128
CAMERA = TrainingCamera.from_mapping(
    {"fx": 120.0, "fy": 120.0, "cx": 63.5, "cy": 47.5, "width": W, "height": H}
)


def _assert_close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    """The export's tolerance rule: max |got - want| <= 1e-4 max(1, max |want|) (a random
    network's raw outputs reach hundreds of metres)."""
    bound = 1e-4 * max(1.0, float(np.abs(want).max()))
    assert float(np.abs(got - want).max()) <= bound, what


def _small_ae() -> ShapeGraspAE:
    torch.manual_seed(1)
    config = ShapeGraspAEConfig(n_points=64, embedding_dim=32, encoder_point_widths=(16,),
                                encoder_global_widths=(32,), decoder_widths=(64,))  # fmt: skip
    return ShapeGraspAE(config).eval()


def _torch_predictor() -> Predictor:
    torch.manual_seed(0)
    net = SceneGraspNet(preset_config("fast", embedding_dim=32)).eval()
    return Predictor(net, _small_ae(), train_camera=CAMERA, heatmap_threshold=0.3)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    predictor = _torch_predictor()
    out = tmp_path_factory.mktemp("onnx")
    manifest = export_predictor(predictor, out, height=H, width=W, check_sizes=[(H, W), (64, 96)])
    return predictor, out, manifest


def test_export_writes_graphs_and_a_checked_manifest(exported):
    _, out, manifest = exported
    assert {p.name for p in out.iterdir()} >= {
        "scene_net.onnx",
        "shape_decoder.onnx",
        MANIFEST_FILE,
    }
    assert read_manifest(out)["checks"].keys() == {
        f"scene_net_{H}x{W}",
        "scene_net_64x96",
        "decoder_k1",
        "decoder_k10",
    }
    for check in manifest["checks"].values():
        for diff in check.values():
            assert diff["abs"] <= 1e-4 * diff["scale"]
    for name in ("baseline", "approach"):  # judged weighted, the unweighted number recorded
        assert manifest["checks"]["decoder_k10"][name]["abs_unweighted"] >= (
            manifest["checks"]["decoder_k10"][name]["abs"])  # fmt: skip
    assert manifest["train_camera"] == CAMERA.to_mapping()
    assert manifest["decode"]["heatmap_threshold"] == 0.3


def test_onnx_predictor_matches_torch(exported):
    """Same K planted objects through both backends: poses, points and grasps agree."""
    torch_predictor, out, _ = exported
    onnx_predictor = Predictor.from_onnx(out)
    assert onnx_predictor.train_camera is not None
    assert np.allclose(onnx_predictor.train_camera.K, CAMERA.K)
    assert onnx_predictor.heatmap_threshold == 0.3
    rgb, depth, K = synthetic_frame(H, W)
    results = []
    for p in (torch_predictor, onnx_predictor):
        p.centre_nms = 0.0  # planted peaks are no objects: the 3D merge would join neighbours
        p.net = PlantedPeaks(p.net, 3, spacing=20)
        results.append(p.predict(rgb, depth, K))
        p.net = p.net.net
    ours, theirs = results
    assert len(ours) == len(theirs) == 3
    for a, b in zip(ours, theirs, strict=True):
        assert a.class_id == b.class_id
        for name in ("rotation", "translation", "points", "point_grasp_success"):
            _assert_close(getattr(a, name), getattr(b, name), name)
        assert a.grasp_poses.shape[1:] == (4, 4)


def test_onnx_handles_other_image_sizes(exported):
    _, out, _ = exported
    p = Predictor.from_onnx(out, resample=False)
    rgb, depth, K = synthetic_frame(70, 100)  # padded to 96 x 128, cropped back
    outputs = p.network_outputs(p.prepare(rgb, depth, K))
    assert outputs["heatmap"].shape[-2:] == (70, 100)


@pytest.mark.parametrize(
    "option", [{"class_head": "cell"}, {"embedding_start": "class_mean"}, {"yaw_bins": 4}]
)
def test_the_class_options_export_and_crop_like_the_cell_maps(option, tmp_path):
    torch.manual_seed(0)
    net = SceneGraspNet(preset_config("fast", embedding_dim=32, **option)).eval()
    net.fit_embedding_mean(torch.randn(12, 32), torch.arange(12) % 6 + 1)
    torch_predictor = Predictor(net, _small_ae(), train_camera=CAMERA, resample=False)
    export_predictor(torch_predictor, tmp_path, height=H, width=W, check_sizes=[(H, W)])
    onnx_predictor = Predictor.from_onnx(tmp_path, resample=False)
    rgb, depth, K = synthetic_frame(70, 100)  # padded to 96 x 128, cropped back
    maps = [p.network_outputs(p.prepare(rgb, depth, K)) for p in (torch_predictor, onnx_predictor)]
    keys = ("embedding", *(k for k in ("cell_class", "yaw") if k in maps[0]))
    assert ("cell_class" in maps[1]) == ("class_head" in option)
    assert ("yaw" in maps[1]) == ("yaw_bins" in option)
    for key in keys:
        for outputs in maps:
            assert outputs[key].shape[-2:] == (9, 13), key  # ceil(70 / 8) x ceil(100 / 8)
        _assert_close(maps[1][key].numpy(), maps[0][key].numpy(), key)


def test_direction_differences_are_weighted_by_their_conditioning():
    """An approach normalised from a nearly zero raw vector may differ by 1e-2 between
    backends and pass; the same difference on a well-conditioned one fails."""
    ref = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])  # (K=1, N=2, 3)
    got = ref.numpy().copy()
    got[0, 0, 1] += 1e-2
    points = torch.zeros(1, 2, 3)
    names = ("points", "approach")
    ill = max_differences([points, ref], [points.numpy(), got], names,
                          {"approach": np.array([[1e-3, 1.0]])})  # fmt: skip
    assert ill["approach"]["abs"] == pytest.approx(1e-5)
    assert ill["approach"]["abs_unweighted"] == pytest.approx(1e-2)
    well = max_differences([points, ref], [points.numpy(), got], names,
                           {"approach": np.array([[1.0, 1e-3]])})  # fmt: skip
    assert well["approach"]["abs"] == pytest.approx(1e-2)
    assert "abs_unweighted" not in well["points"]


def test_failed_check_raises_and_writes_no_manifest(tmp_path):
    with pytest.raises(ExportError, match="beyond the tolerance"):
        export_predictor(_torch_predictor(), tmp_path, height=H, width=W, atol=0.0,
                         check_sizes=[(H, W)])  # fmt: skip
    assert not (tmp_path / MANIFEST_FILE).exists()
    with pytest.raises(OnnxExportError, match="not a finished export folder"):
        Predictor.from_onnx(tmp_path)


def test_manifest_version_and_files_are_checked(exported, tmp_path):
    manifest = exported[2]
    (tmp_path / MANIFEST_FILE).write_text(json.dumps({**manifest, "format_version": 99}))
    with pytest.raises(OnnxExportError, match="format_version 99"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(OnnxExportError, match=r"scene_net\.onnx"):
        read_manifest(tmp_path)


def test_channels_last_gives_the_same_maps():
    a = _torch_predictor()
    b = Predictor(a.net, a.autoencoder, train_camera=CAMERA, channels_last=False)
    rgb, depth, K = synthetic_frame(H, W)
    ma = a.network_outputs(a.prepare(rgb, depth, K))
    mb = b.network_outputs(b.prepare(rgb, depth, K))
    for key in ("heatmap", "embedding", "pose"):
        torch.testing.assert_close(ma[key], mb[key], rtol=1e-4, atol=1e-4)


def test_predict_command_on_onnx(exported, tmp_path):
    _, out, _ = exported
    rgb, depth, K = synthetic_frame(H, W)
    cv2.imwrite(str(tmp_path / "rgb.png"), rgb[..., ::-1])
    np.save(tmp_path / "depth.npy", depth)
    overrides = [f"onnx_dir={out}", f"rgb={tmp_path / 'rgb.png'}",
                 f"depth={tmp_path / 'depth.npy'}", "glb=false", f"out_dir={tmp_path / 'pred'}",
                 f"intrinsics=[{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}]"]  # fmt: skip
    summary = run_predict(compose_config("predict", overrides, output_dir=tmp_path / "run"))
    assert summary["scene_checkpoint"] == str(out)
    assert (tmp_path / "pred" / "overlay.png").is_file()
    both = compose_config("predict", [*overrides, "scene_checkpoint=x.ckpt"],
                          output_dir=tmp_path / "run2")  # fmt: skip
    with pytest.raises(ValueError, match="not both"):
        run_predict(both)


def test_export_command_needs_a_checkpoint(tmp_path):
    cfg = compose_config("export", [], output_dir=tmp_path)
    with pytest.raises(ConfigError, match="scene_checkpoint"):
        run_export(cfg)
    cfg = compose_config("export", [f"scene_checkpoint={tmp_path / 'missing.ckpt'}"],
                         output_dir=tmp_path)  # fmt: skip
    with pytest.raises(ConfigError, match="not found"):
        run_export(cfg)


def test_planted_peaks_give_exactly_k_objects():
    p = _torch_predictor()
    p.centre_nms = 0.0  # planted peaks are no objects: the 3D merge would join neighbours
    rgb, depth, K = synthetic_frame(H, W)
    for k in (1, 4):
        p.net = PlantedPeaks(p.net if k == 1 else p.net.net, k, spacing=20)
        assert len(p.predict(rgb, depth, K)) == k
    with pytest.raises(ConfigError, match="do not fit"):
        PlantedPeaks(p.net.net, 500)(*_tensors(rgb, depth))


def _tensors(rgb: np.ndarray, depth: np.ndarray):
    r = torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255
    return r, torch.from_numpy(depth)[None, None]


@pytest.mark.openvino
def test_bench_predict_reports_every_combination(tmp_path):
    cfg = compose_config("bench_predict", ["presets=[fast]", "sizes=[[64,96]]", "ks=[1,3]",
                                           "repeats=1", "warmup=0", "threads=1"],
                         output_dir=tmp_path)  # fmt: skip
    records = run_bench_predict(cfg)
    fps = {(r.settings["backend"], r.settings["precision"], r.settings["k"])
           for r in records if r.name == "predict/fps"}  # fmt: skip
    graphs = {(b, p) for b in ("onnxruntime", "openvino") for p in ("fp32", "int8")}
    assert fps == {(b, p, k) for b, p in {("torch", "fp32"), *graphs} for k in (1, 3)}
    streamed = {(r.settings["backend"], r.settings["precision"], r.settings["k"])
                for r in records if r.name == "stream/fps"}  # fmt: skip
    assert streamed == {(b, p, k) for b, p in graphs for k in (1, 3)}
    names = {r.name for r in records}
    assert {"stage/network_ms", "stage/decode_ms", "stage/peaks_ms", "stage/transforms_ms",
            "predict/ratio_k3_over_k1", "network/gflop", "machine/matmul_gflops"} <= names  # fmt: skip
    assert all(r.value > 0 for r in records if r.name.startswith("predict/"))


def test_commands_are_registered():
    names = {(c.group, c.name) for c in cli.COMMANDS}
    assert {("export", None), ("bench", "predict")} <= names


def test_streaming_gives_the_objects_of_predict_in_order(exported):
    from scenegrasp.inference.streaming import StreamingPredictor

    _, out, _ = exported
    predictor = Predictor.from_onnx(out, threads=1, centre_nms=0.0)
    predictor.net = PlantedPeaks(predictor.net, 3, spacing=20)
    frames = [synthetic_frame(H, W, seed) for seed in range(4)]
    expected = [predictor.predict(*f) for f in frames]
    threads = torch.get_num_threads()
    results = list(StreamingPredictor(predictor, depth=2).run(iter(frames)))
    assert [r.index for r in results] == [0, 1, 2, 3] and torch.get_num_threads() == threads
    for result, want in zip(results, expected, strict=True):
        assert result.latency_s > 0 and len(result.objects) == len(want) == 3
        for a, b in zip(result.objects, want, strict=True):
            assert np.allclose(a.translation, b.translation) and np.allclose(a.points, b.points)


def test_streaming_raises_a_frame_error_and_stops_early(exported):
    from scenegrasp.inference.streaming import StreamingPredictor

    _, out, _ = exported
    predictor = Predictor.from_onnx(out, threads=1)
    rgb, depth, K = synthetic_frame(H, W)
    bad = (rgb, depth * 1000.0, K)  # millimetres as metres
    stream = StreamingPredictor(predictor).run(iter([(rgb, depth, K), bad]))
    assert next(stream).index == 0
    with pytest.raises(ValueError, match="depth"):
        next(stream)
    endless = StreamingPredictor(predictor).run((rgb, depth, K) for _ in iter(int, 1))
    assert next(endless).index == 0
    endless.close()  # the network thread stops (the generator's finally joins it)
    assert not [t for t in __import__("threading").enumerate() if t.name == "scenegrasp-network"]
