"""Which int8 quantisation keeps Table I: each variant x runtime on the same held-out frames.

    python experiments/int8_variants.py --checkpoint <stage-2 ckpt> --root <scene root> \
        --out experiments/results/int8_variants.json

For each variant (calibration method, activation type, number of calibration frames, heads kept
fp32 or not) the fp32 export is quantised, and the scene network of every runtime is scored by
Table I on ``--split`` beside torch and fp32, and timed (median network ms per frame at the
frames' size, all in this one run, so the times compare). Writes one JSON record per
(variant, runtime).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from scenegrasp.evaluation.export_check import TABLE1_METRICS, table1
from scenegrasp.inference.onnx_export import export_predictor
from scenegrasp.inference.predictor import Predictor
from scenegrasp.inference.quantize import calibration_frames, quantize_scene_net
from scenegrasp.inference.runtimes import RUNTIMES, open_graph
from scenegrasp.utils.io import write_json_atomic

#: (name, method, activations, calibration frames, keep_heads_fp32)
VARIANTS = (
    ("minmax_u8_32", "minmax", "uint8", 32, True),
    ("minmax_u8_32_heads_int8", "minmax", "uint8", 32, False),
    ("minmax_s8_32", "minmax", "int8", 32, True),
    ("percentile_u8_32", "percentile", "uint8", 32, True),
    ("minmax_u8_128", "minmax", "uint8", 128, True),
)


def network_ms(path: Path, runtime: str, feeds: dict[str, np.ndarray], threads: int) -> float:
    session = open_graph(path, runtime, threads)
    names = ["heatmap"]
    for _ in range(3):
        session.run(names, feeds)
    times = []
    for _ in range(20):
        t = time.perf_counter()
        session.run(names, feeds)
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--root", required=True)
    parser.add_argument("--split", default="test")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", required=True)
    parser.add_argument("--variants", nargs="*", default=[v[0] for v in VARIANTS])
    args = parser.parse_args()
    torch_predictor = Predictor.from_checkpoint(args.checkpoint)
    decode = torch_predictor.decode_settings()
    records = []
    with tempfile.TemporaryDirectory(prefix="int8_variants_") as tmp:
        folder = Path(tmp)
        frame = calibration_frames(torch_predictor, args.root, args.split, 1)[0]
        h, w = frame["rgb"].shape[-2:]
        export_predictor(torch_predictor, folder, height=h, width=w)
        predictors: dict[str, Predictor] = {"torch": torch_predictor}
        for runtime in RUNTIMES:
            predictors[f"{runtime}/fp32"] = Predictor.from_onnx(
                folder, runtime=runtime, threads=args.threads, **decode
            )
        fp32 = table1(predictors, args.root, args.split)
        for name, row in fp32.items():
            runtime = name.partition("/")[0]
            ms = None if name == "torch" else network_ms(folder / "scene_net.onnx", runtime, frame,
                                                         args.threads)  # fmt: skip
            records.append({"variant": "fp32", "runtime": runtime, "network_ms": ms, **row})
            print(json.dumps(records[-1]), flush=True)
        chosen = [v for v in VARIANTS if v[0] in args.variants]
        for name, method, activations, count, keep_heads in chosen:
            frames = calibration_frames(torch_predictor, args.root, "train", count)
            quantize_scene_net(folder / "scene_net.onnx", folder / "scene_net_int8.onnx", frames,
                               method=method, keep_heads_fp32=keep_heads,
                               activations=activations)  # fmt: skip
            manifest_path = folder / "export.json"
            manifest = json.loads(manifest_path.read_text())
            manifest["int8"] = {"scene_net": "scene_net_int8.onnx"}
            write_json_atomic(manifest_path, manifest)
            variant = {f"{r}/int8": Predictor.from_onnx(folder, runtime=r, precision="int8",
                                                        threads=args.threads, **decode)
                       for r in RUNTIMES}  # fmt: skip
            for key, row in table1(variant, args.root, args.split).items():
                runtime = key.partition("/")[0]
                ms = network_ms(folder / "scene_net_int8.onnx", runtime, frame, args.threads)
                drops = {f"drop_{m}": fp32["torch"][m] - row[m] for m in ("iou50", "10deg10cm")}
                records.append({"variant": name, "runtime": runtime, "network_ms": ms,
                                "method": method, "activations": activations,
                                "calibration_frames": count, "keep_heads_fp32": keep_heads,
                                **{m: row[m] for m in TABLE1_METRICS}, **drops})  # fmt: skip
                print(json.dumps(records[-1]), flush=True)
    write_json_atomic(Path(args.out), records)


if __name__ == "__main__":
    main()
