"""The measurements behind issue 17's decisions, each in one run (random weights):

    python experiments/int8_side_checks.py decoder       # the stage-1 decoder, fp32 vs dynamic int8
    python experiments/int8_side_checks.py calibration   # entropy vs minmax activation ranges
    python experiments/int8_side_checks.py pinning       # streaming with and without core pinning
    python experiments/int8_side_checks.py profile       # where the rest of the frame goes

``decoder``: median ms of the exported stage-1 decoder (MLP and pointwise, N = 1024) at K = 1 and
10 on onnxruntime and OpenVINO, fp32 and onnxruntime's dynamic int8 (``quantize_dynamic``).
``calibration``: how many activation scales of the quantised fast network (96x128) are equal
between minmax and entropy / percentile calibration. ``pinning``: FPS of one call per frame
against the streaming loop with and without pinned threads (fast preset, onnxruntime, K = 10).
``profile``: ``find_peaks`` alone at 640x480, then cProfile's cumulative ms per call of the
predictor's steps after the network (fast preset, onnxruntime, K = 10, 640x480).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from scenegrasp.inference.onnx_export import export_decoder, export_scene_net
from scenegrasp.inference.predictor import Predictor
from scenegrasp.inference.runtimes import open_graph
from scenegrasp.models.scene_net.network import SceneGraspNet, preset_config
from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig
from scenegrasp.tasks.bench_predict import PlantedPeaks, synthetic_frame


def _median_ms(fn, repeats: int = 20) -> float:
    for _ in range(3):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def decoder(folder: Path) -> None:
    from onnxruntime.quantization import QuantType, quantize_dynamic

    for kind in ("mlp", "pointwise"):
        ae = ShapeGraspAE(ShapeGraspAEConfig(n_points=1024, decoder=kind)).eval()
        fp32, int8 = folder / f"{kind}.onnx", folder / f"{kind}_int8.onnx"
        export_decoder(ae, fp32)
        quantize_dynamic(str(fp32), str(int8), weight_type=QuantType.QInt8)
        for k in (1, 10):
            embedding = np.random.default_rng(k).standard_normal((k, ae.config.embedding_dim))
            feeds = {"embedding": embedding.astype(np.float32),
                     "scale": np.full(k, 0.2, np.float32)}  # fmt: skip
            for path in (fp32, int8):
                for runtime in ("onnxruntime", "openvino"):
                    session = open_graph(path, runtime, 2)
                    ms = _median_ms(lambda: session.run(["points", "grasp_logit"], feeds))  # noqa: B023
                    print(f"{kind} K={k} {path.stem} {runtime}: {ms:.2f} ms")


def calibration(folder: Path) -> None:
    import onnx
    from onnx import numpy_helper
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    net = SceneGraspNet(preset_config("fast", embedding_dim=32)).eval()
    export_scene_net(net, folder / "net.onnx", 96, 128)
    frames = []
    for seed in range(3):
        rgb, depth, _ = synthetic_frame(96, 128, seed)
        frames.append({"rgb": (rgb.transpose(2, 0, 1)[None] / 255.0).astype(np.float32),
                       "depth": depth[None, None]})  # fmt: skip
    # the quantiser's settings (inference/quantize.py), with the method it no longer offers
    quant_pre_process(str(folder / "net.onnx"), str(folder / "pre.onnx"), skip_symbolic_shape=True)
    scales = {}
    for name, method in (("minmax", CalibrationMethod.MinMax),
                         ("entropy", CalibrationMethod.Entropy),
                         ("percentile", CalibrationMethod.Percentile)):  # fmt: skip
        reader = iter(frames)
        quantize_static(str(folder / "pre.onnx"), str(folder / f"{name}.onnx"),
                        type("Reader", (), {"get_next": lambda self: next(reader, None)})(),  # noqa: B023
                        quant_format=QuantFormat.QDQ, activation_type=QuantType.QUInt8,
                        weight_type=QuantType.QInt8, per_channel=True,
                        calibrate_method=method)  # fmt: skip
        graph = onnx.load(str(folder / f"{name}.onnx")).graph
        scales[name] = {t.name: float(numpy_helper.to_array(t).ravel()[0])
                        for t in graph.initializer
                        if t.name.endswith("_scale") and numpy_helper.to_array(t).size == 1}  # fmt: skip
    common = sorted(set(scales["minmax"]) & set(scales["entropy"]))
    for name in ("entropy", "percentile"):
        same = sum(scales["minmax"][k] == scales[name][k] for k in common)
        print(f"{name}: {same} of {len(common)} activation scales equal to minmax")


def profile(folder: Path) -> None:
    import cProfile
    import pstats

    from scenegrasp.encoding.peaks import find_peaks

    heat = torch.zeros(480, 640)
    for i in range(10):
        heat[16 + (i // 25) * 24, 16 + (i % 25) * 24] = 0.9
    print(
        f"find_peaks, 10 peaks at 640x480: {_median_ms(lambda: find_peaks(heat, 0.5, 10, 50)):.2f} ms"
    )
    predictor = _onnx_predictor(folder, threads=2)
    frame = synthetic_frame(480, 640)
    for _ in range(3):
        predictor.predict(*frame)
    calls = 10
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(calls):
        predictor.predict(*frame)
    profiler.disable()
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    for (file, _, function), (_, _, _, cumulative, _) in sorted(
        stats.items(), key=lambda x: -x[1][3]
    ):
        if function in (
            "read_objects",
            "find_peaks",
            "to_camera",
            "_to_numpy",
            "decode",
            "anchor_depth",
        ):
            print(f"{function} ({Path(file).name}): {1e3 * cumulative / calls:.1f} ms per frame")


def _onnx_predictor(folder: Path, threads: int) -> Predictor:
    """The fast preset on onnxruntime with 10 planted objects (random weights, N = 1024)."""
    from scenegrasp.inference.onnx_backend import DecoderInfo, OnnxSceneNet, OnnxShapeDecoder

    net = SceneGraspNet(preset_config("fast")).eval()
    ae = ShapeGraspAE(ShapeGraspAEConfig(n_points=1024)).eval()
    if not (folder / "n.onnx").is_file():
        export_scene_net(net, folder / "n.onnx")
        export_decoder(ae, folder / "d.onnx")
    info = DecoderInfo(int(ae.config.embedding_dim), float(ae.decoder.max_width))
    prior = net.scale_prior.tolist() if net.uses_scale_prior else None
    scene = PlantedPeaks(OnnxSceneNet(folder / "n.onnx", net.config, threads, prior), 10)
    return Predictor(scene, OnnxShapeDecoder(folder / "d.onnx", info, threads), max_peaks=10,
                     centre_nms=0.0)  # fmt: skip


def pinning(folder: Path) -> None:
    from scenegrasp.inference.streaming import StreamingPredictor

    frame, n = synthetic_frame(480, 640), 40
    sequential = _onnx_predictor(folder, threads=2)
    for _ in range(2):
        t = time.perf_counter()
        for _ in range(n):
            sequential.predict(*frame)
        print(f"one call per frame: {n / (time.perf_counter() - t):.1f} fps")
        for pin in (True, False):
            one_thread = _onnx_predictor(folder, threads=1)
            t = time.perf_counter()
            for _ in StreamingPredictor(one_thread, pin_cores=pin).run(frame for _ in range(n)):
                pass
            print(f"streamed, pinned={pin}: {n / (time.perf_counter() - t):.1f} fps")


if __name__ == "__main__":
    torch.manual_seed(0)
    checks = {
        "decoder": decoder,
        "calibration": calibration,
        "pinning": pinning,
        "profile": profile,
    }
    if len(sys.argv) != 2 or sys.argv[1] not in checks:
        raise SystemExit(f"usage: python {sys.argv[0]} {{{','.join(checks)}}}")
    with tempfile.TemporaryDirectory() as tmp:
        checks[sys.argv[1]](Path(tmp))
