"""``scenegrasp bench predict``: end-to-end frames per second of the predictor (``conf/bench_predict.yaml``).

For every scene-network preset x image size x backend x precision x object count K,
:meth:`~scenegrasp.inference.predictor.Predictor.predict` runs on one synthetic RGB-D frame:
image in, every object's camera-frame shape and grasps out. Timed per call (median of
``repeats`` after ``warmup``), with the predictor's stage breakdown: ``prepare`` (input checks,
padding), ``network``, ``peaks``, ``decode`` (the stage-1 decoder, all K objects in one batch),
``transforms`` (camera-frame points and grasp poses, to numpy).

**Backends.** ``torch`` (eager, channels-last with ``channels_last``), ``torch_compile``
(``torch.compile``; each new image size compiles first, outside the timing), ``onnxruntime``
and ``openvino`` (both on the exported ONNX graphs, :mod:`~scenegrasp.inference.runtimes`).
The graph runtimes run each of ``precisions``: ``fp32``, and ``int8``, the scene network
quantised by :mod:`~scenegrasp.inference.quantize` (the decoder stays fp32).

**Streaming.** With ``stream``, each onnxruntime / OpenVINO variant also runs the camera
loop of :mod:`~scenegrasp.inference.streaming` on one-thread sessions (the network half and
the decoding half of consecutive frames overlapped, one core each): ``stream/fps`` is its
throughput and ``stream/latency_ms_median`` the time from taking a frame to its objects.

**Weights, K and accuracy.** The cost of a forward pass does not depend on the weights, so the
networks are randomly initialised and int8 is calibrated on synthetic frames, unless
``export_dir`` names a ``scenegrasp export`` folder: then its graphs are timed, torch runs the
checkpoint it was exported from, and the Table I its export check measured for each backend x
precision (``export.json``) is reported beside the speed (``accuracy/*`` records). To time exactly
K objects whatever the weights, :class:`PlantedPeaks` wraps the network and overwrites its heatmap
with K peaks (and makes their class and scale valid) before the rest of the pipeline runs: the
planting, well under a millisecond, is counted in ``network``. The bench checks that K objects
came out.

**What bounds it.** Each (preset, size) also gets its FLOPs per frame (the network's conv and
linear layers, :mod:`~scenegrasp.models.scene_net.flops`) and the machine's measured matmul
GFLOP/s (a 2048 x 2048 fp32 matmul with the same threads): their ratio is the frame rate the
network alone could reach at that efficiency (the fp32 roofline).

An image size not divisible by 32 (e.g. 320 x 240) is zero-padded to the next multiple (320 x
256) for the network, as the predictor does for a camera with no known training camera.
"""

from __future__ import annotations

import functools
import logging
import math
import statistics
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig
from torch import Tensor

from scenegrasp.config import ConfigError
from scenegrasp.inference.predictor import Predictor, SceneNetwork
from scenegrasp.utils.bench import BenchRecord, machine_settings

__all__ = ["PlantedPeaks", "matmul_gflops", "run_bench_predict", "synthetic_frame"]

log = logging.getLogger("scenegrasp")

BACKENDS = ("torch", "torch_compile", "onnxruntime", "openvino")
GRAPH_BACKENDS = ("onnxruntime", "openvino")
PRECISIONS = ("fp32", "int8")
STAGES = ("prepare", "network", "peaks", "decode", "transforms")


class PlantedPeaks:
    """A scene network whose heatmap is replaced by ``k`` peaks (a timing harness).

    The peaks lie on a grid, ``spacing`` px apart (more than the predictor's ``min_distance``);
    the segmentation is pushed to class 1 and the scale (anchored: the depth) made positive, so every peak
    survives decoding. All other outputs are the wrapped network's.
    """

    def __init__(self, net: SceneNetwork, k: int, spacing: int = 24, margin: int = 16) -> None:
        self.net = net
        self.config = net.config
        self.k = int(k)
        self.spacing = int(spacing)
        self.margin = int(margin)

    def pose_decoding(self, depth: Tensor, intrinsics: Tensor) -> Any:
        return self.net.pose_decoding(depth, intrinsics)

    def __call__(self, rgb: Tensor, depth: Tensor) -> dict[str, Tensor]:
        outputs = dict(self.net(rgb, depth))
        heatmap = torch.zeros_like(outputs["heatmap"])
        h, w = heatmap.shape[-2:]
        per_row = max(1, (w - 2 * self.margin) // self.spacing)
        rows = math.ceil(self.k / per_row)
        if self.margin + (rows - 1) * self.spacing >= h - self.margin:
            raise ConfigError(f"{self.k} peaks {self.spacing} px apart do not fit a {h}x{w} image")
        for i in range(self.k):
            v = self.margin + (i // per_row) * self.spacing
            u = self.margin + (i % per_row) * self.spacing
            heatmap[..., v, u] = 0.9
        outputs["heatmap"] = heatmap
        for key in ("segmentation", "cell_class"):  # every read class is 1, no background
            if key in outputs:
                outputs[key] = outputs[key].clone()
                outputs[key][:, 1] += 1e4
        pose = outputs["pose"].clone()
        if self.config.pose_encoding == "anchored":
            pose[:, -2] = 0.0  # depth offset 0: every centre sits at its anchor, z > 0
        else:
            pose[:, -1] = pose[:, -1].abs() + 0.1
        outputs["pose"] = pose
        return outputs


def synthetic_frame(
    height: int, width: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, W, 3) uint8 RGB, (H, W) float32 depth (a tilted table 0.6-1.0 m) and its (3, 3) K
    (NOCS CAMERA's focal length scaled to the width)."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    rows = np.linspace(1.0, 0.6, height, dtype=np.float32)[:, None]
    depth = np.broadcast_to(rows, (height, width)).astype(np.float32).copy()
    f = 577.5 * width / 640.0
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return rgb, depth, K


def matmul_gflops(threads: int, size: int = 2048, repeats: int = 5) -> float:
    """Measured fp32 GFLOP/s of a ``size`` x ``size`` matmul (median of ``repeats``)."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    saved = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a @ b
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            a @ b
            times.append(time.perf_counter() - t)
    finally:
        torch.set_num_threads(saved)
    return 2.0 * size**3 / statistics.median(times) / 1e9


def _export_source(cfg: DictConfig) -> dict[str, Any]:
    """The checkpoints an ``export_dir`` folder was exported from (``export.json``)."""
    from scenegrasp.inference.onnx_backend import read_manifest

    return dict(read_manifest(str(cfg.export_dir)).get("source") or {})


def _checkpoint(cfg: DictConfig, key: str) -> str | None:
    """``cfg.<key>``, else (with ``export_dir``) the export's source checkpoint."""
    if cfg.get(key):
        return str(cfg[key])
    return _export_source(cfg).get(key) if cfg.get("export_dir") else None


def _shape_model(cfg: DictConfig) -> Any:
    from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig
    from scenegrasp.models.shape_grasp_module import load_shapegrasp_checkpoint

    shape = _checkpoint(cfg, "shape_checkpoint")
    if shape is None and cfg.get("export_dir"):  # the stage-1 run the stage-2 one names
        from scenegrasp.inference.predictor import Predictor

        scene = _checkpoint(cfg, "scene_checkpoint")
        return Predictor.from_checkpoint(str(scene)).autoencoder
    if shape is not None:
        return load_shapegrasp_checkpoint(shape).model.eval()
    return ShapeGraspAE(ShapeGraspAEConfig(n_points=int(cfg.n_points))).eval()


def _scene_net(cfg: DictConfig, preset: str) -> Any:
    from scenegrasp.models.scene_module import load_scene_net
    from scenegrasp.models.scene_net.network import SceneGraspNet, preset_config

    scene = _checkpoint(cfg, "scene_checkpoint")
    if scene is not None:
        return load_scene_net(scene)[0].eval()
    try:
        config = preset_config(preset)
    except ValueError as exc:
        raise ConfigError(f"presets: {' '.join(str(exc).split())}") from exc
    return SceneGraspNet(config).eval()


def _accuracy_records(cfg: DictConfig, where: Mapping[str, Any]) -> list[BenchRecord]:
    """Table I of the export check (``export.json``) per backend x precision."""
    from scenegrasp.evaluation.export_check import TABLE1_METRICS
    from scenegrasp.inference.onnx_backend import read_manifest

    check = read_manifest(str(cfg.export_dir)).get("table1")
    if not check:
        log.warning("%s has no Table-I check (export with check.root=...): speed without "
                    "accuracy", cfg.export_dir)  # fmt: skip
        return []
    records = []
    for name, row in check["results"].items():
        backend, _, precision = name.partition("/")
        at = {
            **where,
            "backend": backend,
            "precision": precision or "fp32",
            "frames": int(row["frames"]),
            "root": check["root"],
            "split": check["split"],
        }
        records += [BenchRecord(f"accuracy/{m}", row[m], "%", dict(at)) for m in TABLE1_METRICS]
    return records


def _graphs(cfg: DictConfig, net: Any, ae: Any, folder: Path, size: tuple[int, int]
            ) -> dict[str, Path]:  # fmt: skip
    """The scene network per precision and the decoder (``"decoder"``) as ONNX files: the
    ``export_dir`` folder's, or exported (and quantised on synthetic frames) into ``folder``."""
    from scenegrasp.inference.onnx_backend import read_manifest, scene_net_file
    from scenegrasp.inference.onnx_export import export_decoder, export_scene_net
    from scenegrasp.inference.quantize import quantize_scene_net

    precisions = [str(p) for p in cfg.precisions]
    if cfg.get("export_dir"):
        export = Path(str(cfg.export_dir))
        manifest = read_manifest(export)
        files = {p: scene_net_file(manifest, p, export) for p in precisions}
        return {**files, "decoder": export / str(manifest["shape_decoder"])}
    files = {"fp32": export_scene_net(net, folder / "scene_net.onnx"),
             "decoder": export_decoder(ae, folder / "shape_decoder.onnx")}  # fmt: skip
    if "int8" in precisions:
        h, w = (math.ceil(x / 32) * 32 for x in size)
        frames = []
        for seed in range(4):
            rgb, depth, _ = synthetic_frame(h, w, seed)
            frames.append({"rgb": (rgb.transpose(2, 0, 1)[None] / 255.0).astype(np.float32),
                           "depth": depth[None, None]})  # fmt: skip
        files["int8"] = folder / "scene_net_int8.onnx"
        quantize_scene_net(files["fp32"], files["int8"], frames)
    return files


def _backends(cfg: DictConfig, net: Any, ae: Any, threads: int,
              graphs: Callable[[], dict[str, Path]], graph_only: bool = False
              ) -> dict[tuple[str, str], tuple[Any, Any]]:  # fmt: skip
    """(backend, precision) -> (scene network, decoder) for the predictor (``graph_only``: the
    onnxruntime / OpenVINO ones only); ``graphs()`` gives the ONNX files."""
    result: dict[tuple[str, str], tuple[Any, Any]] = {}
    unknown = sorted({str(b) for b in cfg.backends} - set(BACKENDS))
    bad_precisions = sorted({str(p) for p in cfg.precisions} - set(PRECISIONS))
    if unknown or bad_precisions:
        raise ConfigError(f"backends from {BACKENDS} and precisions from {PRECISIONS}, got "
                          f"unknown {unknown + bad_precisions}")  # fmt: skip
    for backend in cfg.backends:
        if graph_only and backend not in GRAPH_BACKENDS:
            continue
        if backend == "torch":
            result[("torch", "fp32")] = (net, ae)
        elif backend == "torch_compile":
            result[("torch_compile", "fp32")] = (_compiled(net), ae)
        else:
            from scenegrasp.inference.onnx_backend import (
                DecoderInfo,
                OnnxSceneNet,
                OnnxShapeDecoder,
            )

            files = graphs()
            info = DecoderInfo(int(ae.config.embedding_dim), float(ae.decoder.max_width))
            prior = net.scale_prior.tolist() if net.uses_scale_prior else None
            decoder = OnnxShapeDecoder(files["decoder"], info, threads, backend)
            for precision in cfg.precisions:
                scene = OnnxSceneNet(files[precision], net.config, threads, prior, backend)
                result[(backend, str(precision))] = (scene, decoder)
    return result


def _compiled(net: Any) -> Any:
    """``torch.compile(net)`` keeping what the predictor reads of the network."""
    compiled = torch.compile(net)
    compiled.config = net.config  # type: ignore[attr-defined]
    return compiled


def _time_predict(predictor: Predictor, frame: tuple[np.ndarray, np.ndarray, np.ndarray], k: int,
                  repeats: int, warmup: int) -> tuple[list[float], dict[str, list[float]]]:  # fmt: skip
    rgb, depth, K = frame
    totals: list[float] = []
    stages: dict[str, list[float]] = {s: [] for s in STAGES}
    for i in range(warmup + repeats):
        timings: dict[str, float] = {}
        t = time.perf_counter()
        objects = predictor.predict(rgb, depth, K, timings=timings)
        elapsed = time.perf_counter() - t
        if len(objects) != k:
            raise RuntimeError(f"planted {k} objects but the predictor returned {len(objects)}")
        if i >= warmup:
            totals.append(elapsed)
            for stage in STAGES:
                stages[stage].append(timings.get(stage, 0.0))
    return totals, stages


def _network_gflop(net: Any, height: int, width: int) -> float:
    from scenegrasp.models.scene_net.flops import count_flops

    h, w = (math.ceil(x / 32) * 32 for x in (height, width))
    return count_flops(net, torch.rand(1, 3, h, w), torch.rand(1, 1, h, w) + 0.5).total / 1e9


def _sizes(value: Any) -> list[tuple[int, int]]:
    sizes = [tuple(int(x) for x in pair) for pair in value]
    if not sizes or any(len(s) != 2 or min(s) < 32 for s in sizes):
        raise ConfigError(f"sizes must be [[height, width], ...] of at least 32 px, got {value}")
    return [(s[0], s[1]) for s in sizes]


def run_bench_predict(cfg: DictConfig) -> list[BenchRecord]:
    """The bench of the module docstring; returns its records (one per measured number)."""
    threads = int(cfg.threads) if cfg.get("threads") else torch.get_num_threads()
    ks = [int(k) for k in cfg.ks]
    repeats, warmup = int(cfg.repeats), int(cfg.warmup)
    if repeats < 1 or warmup < 0 or not ks or min(ks) < 1:
        raise ConfigError("repeats >= 1, warmup >= 0 and ks of positive counts are required")
    sizes = _sizes(cfg.sizes)
    presets = [str(p) for p in cfg.presets]
    if (cfg.get("scene_checkpoint") or cfg.get("export_dir")) and len(presets) != 1:
        raise ConfigError("with scene_checkpoint or export_dir give the one preset it was trained "
                          "with")  # fmt: skip
    saved_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    torch.manual_seed(int(cfg.seed))
    gflops = matmul_gflops(threads)
    base = {"threads": threads, "repeats": repeats, "warmup": warmup, "torch": torch.__version__,
            "channels_last": bool(cfg.channels_last), "matmul_gflops": round(gflops, 1),
            **_runtime_versions(), **machine_settings()}  # fmt: skip
    records: list[BenchRecord] = [
        BenchRecord("machine/matmul_gflops", gflops, "GFLOP/s", dict(base))
    ]
    ae = _shape_model(cfg)
    base["n_points"] = int(ae.config.n_points)
    try:
        with tempfile.TemporaryDirectory(prefix="bench_predict_") as tmp:
            for preset in presets:
                net = _scene_net(cfg, preset)
                graphs = _once(
                    functools.partial(_graphs, cfg, net, ae, Path(tmp) / preset, sizes[0])
                )
                backends = _backends(cfg, net, ae, threads, graphs)
                streamed = _backends(cfg, net, ae, 1, graphs, True) if cfg.stream else {}
                if cfg.get("export_dir"):
                    records += _accuracy_records(cfg, {**base, "preset": preset})
                for height, width in sizes:
                    gflop = _network_gflop(net, height, width)
                    where = {**base, "preset": preset, "size": f"{width}x{height}"}
                    records.append(BenchRecord("network/gflop", gflop, "GFLOP", dict(where)))
                    records.append(BenchRecord("network/bound_fps", gflops / gflop, "fps",
                                               dict(where)))  # fmt: skip
                    frame = synthetic_frame(height, width, int(cfg.seed))
                    for (backend, precision), (scene_net, decoder) in backends.items():
                        medians = {}
                        for k in ks:
                            predictor = Predictor(
                                PlantedPeaks(scene_net, k), decoder,
                                channels_last=bool(cfg.channels_last), max_peaks=max(ks),
                                centre_nms=0.0,  # planted peaks are not objects: keep all K
                            )  # fmt: skip
                            totals, stages = _time_predict(predictor, frame, k, repeats, warmup)
                            ms = 1e3 * statistics.median(totals)
                            medians[k] = ms
                            at = {**where, "backend": backend, "precision": precision, "k": k}
                            records += _records(at, ms, stages)
                            log.info("%s %s %s %dx%d K=%d: %.1f ms (%.1f fps)", preset, backend,
                                     precision, width, height, k, ms, 1e3 / ms)  # fmt: skip
                            if (backend, precision) in streamed:
                                one_thread = streamed[(backend, precision)]
                                records += _stream_records(one_thread, frame, k, max(ks),
                                                           repeats, warmup, at)  # fmt: skip
                        if len(ks) > 1:
                            hi, lo = max(ks), min(ks)
                            ratio = medians[hi] / medians[lo]
                            records.append(BenchRecord(
                                f"predict/ratio_k{hi}_over_k{lo}", ratio, "",
                                {**where, "backend": backend, "precision": precision}))  # fmt: skip
    finally:
        torch.set_num_threads(saved_threads)
    return records


def _runtime_versions() -> dict[str, str]:
    """The versions of the graph runtimes that are installed."""
    import importlib.metadata as metadata

    versions = {}
    for package in ("onnxruntime", "openvino"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            continue
    return versions


def _once(make: Callable[[], dict[str, Path]]) -> Callable[[], dict[str, Path]]:
    """``make()`` called on first use only (the graphs are exported when a backend needs them)."""
    made: list[dict[str, Path]] = []

    def get() -> dict[str, Path]:
        if not made:
            made.append(make())
        return made[0]

    return get


def _stream_records(networks: tuple[Any, Any], frame: tuple[np.ndarray, np.ndarray, np.ndarray],
                    k: int, max_peaks: int, repeats: int, warmup: int,
                    at: Mapping[str, Any]) -> list[BenchRecord]:  # fmt: skip
    """Throughput and latency of the streaming loop (one-thread sessions, the two halves of
    the frame overlapped; :mod:`~scenegrasp.inference.streaming`) over ``warmup + 3 x repeats``
    frames."""
    from scenegrasp.inference.streaming import StreamingPredictor

    scene_net, decoder = networks
    predictor = Predictor(PlantedPeaks(scene_net, k), decoder, max_peaks=max_peaks,
                          centre_nms=0.0)  # fmt: skip
    n = warmup + 3 * repeats
    latencies, finished = [], []
    for result in StreamingPredictor(predictor).run(frame for _ in range(n)):
        if len(result.objects) != k:
            raise RuntimeError(f"planted {k} objects but the stream returned {len(result.objects)}")
        latencies.append(result.latency_s)
        finished.append(time.perf_counter())
    span = finished[-1] - finished[warmup]  # frames warmup+1 .. n-1 finished in this time
    fps = (n - 1 - warmup) / span if span > 0 else float("nan")
    latency = 1e3 * statistics.median(latencies[warmup:])
    log.info("  streamed (1 + 1 threads): %.1f fps, latency %.1f ms", fps, latency)
    return [BenchRecord("stream/fps", fps, "fps", dict(at)),
            BenchRecord("stream/latency_ms_median", latency, "ms", dict(at))]  # fmt: skip


def _records(
    at: Mapping[str, Any], ms: float, stages: Mapping[str, Sequence[float]]
) -> list[BenchRecord]:
    out = [BenchRecord("predict/ms_median", ms, "ms", dict(at)),
           BenchRecord("predict/fps", 1e3 / ms, "fps", dict(at))]  # fmt: skip
    for stage, values in stages.items():
        out.append(
            BenchRecord(f"stage/{stage}_ms", 1e3 * statistics.median(values), "ms", dict(at))
        )
    return out
