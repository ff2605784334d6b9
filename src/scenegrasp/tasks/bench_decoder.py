"""``scenegrasp bench decoder``: time decoding K objects in one batch (stage 2's decode step).

At inference the scene network finds K objects in a frame and the shape-grasp decoder decodes
all of them in ONE batched call (REFERENCE section 1). This benchmark times exactly that call,
:meth:`~scenegrasp.models.shape_grasp_ae.ShapeGraspAE.decode` on (K, E) embeddings and (K,)
scales, for a randomly initialised model of the paper's sizes (the weights do not change the
cost), under ``torch.inference_mode``. Timings are medians over ``repeats`` calls after
``warmup`` untimed ones; they depend on the machine and the thread count, and are reported,
never asserted.

Records (settings: threads, n_points, device, embedding_dim, repeats, warmup, machine):

* ``decoder/decode_ms_median`` (per K): one batched decode of K objects;
* ``decoder/ms_per_object_median`` (per K): that divided by K;
* ``decoder/ratio_k<max>_over_k<min>``, and ``decoder/ratio_k10_over_k1`` when 1 and 10 are both
  among the Ks: how much more K objects cost than one (1 would be free batching, K no batching).
"""

from __future__ import annotations

import logging
import statistics
from typing import Any

import torch
from omegaconf import DictConfig

from scenegrasp.config import ConfigError
from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig
from scenegrasp.utils.bench import BenchRecord, machine_settings, time_calls

__all__ = ["run_bench_decoder"]

log = logging.getLogger(__name__)


def _positive_ints(values: Any, name: str) -> list[int]:
    try:
        out = [int(v) for v in values]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name} must be a list of positive ints, got {values!r}") from exc
    if not out or min(out) < 1:
        raise ConfigError(f"{name} must be a non-empty list of positive ints, got {values!r}")
    return out


def run_bench_decoder(cfg: DictConfig) -> list[BenchRecord]:
    """Time ``decode`` of K objects in one batch for each K in ``cfg.ks``; see the module doc."""
    ks = sorted(set(_positive_ints(cfg.ks, "ks")))
    repeats, warmup = int(cfg.repeats), int(cfg.warmup)
    if repeats < 1 or warmup < 0:
        raise ConfigError(f"repeats must be >= 1 and warmup >= 0, got {repeats}, {warmup}")
    device = torch.device(str(cfg.device))
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={cfg.device} asked for, but CUDA is not available")
    threads = cfg.get("threads")
    if threads is not None and int(threads) < 1:
        raise ConfigError(f"threads must be >= 1 or null (all cores), got {threads}")

    saved_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))
    try:
        torch.manual_seed(int(cfg.seed))
        model_cfg = ShapeGraspAEConfig(n_points=int(cfg.n_points))
        model = ShapeGraspAE(model_cfg).to(device).eval()
        base = {
            "threads": torch.get_num_threads(),
            "n_points": model_cfg.n_points,
            "device": str(device),
            "embedding_dim": model_cfg.embedding_dim,
            "repeats": repeats,
            "warmup": warmup,
            "torch": torch.__version__,
            **machine_settings(),
        }
        if device.type == "cuda":
            base["gpu"] = torch.cuda.get_device_name(device)
        medians: dict[int, float] = {}
        records: list[BenchRecord] = []
        with torch.inference_mode():
            for k in ks:
                embedding = torch.randn(k, model_cfg.embedding_dim, device=device)
                scale = torch.empty(k, device=device).uniform_(0.1, 0.5)

                def decode(embedding=embedding, scale=scale) -> None:
                    model.decode(embedding, scale)
                    if device.type == "cuda":
                        torch.cuda.synchronize(device)

                ms = statistics.median(t * 1e3 for t in time_calls(decode, repeats, warmup))
                medians[k] = ms
                settings = {**base, "k": k}
                records.append(BenchRecord("decoder/decode_ms_median", ms, "ms", settings))
                records.append(
                    BenchRecord("decoder/ms_per_object_median", ms / k, "ms", dict(settings))
                )
                log.info("K=%d: %.3f ms per batch, %.3f ms per object", k, ms, ms / k)
    finally:
        torch.set_num_threads(saved_threads)

    ratios = [(ks[-1], ks[0])] if len(ks) > 1 else []
    if 1 in medians and 10 in medians and (10, 1) not in ratios:
        ratios.append((10, 1))
    for hi, lo in ratios:
        records.append(
            BenchRecord(
                f"decoder/ratio_k{hi}_over_k{lo}", medians[hi] / medians[lo], "", dict(base)
            )
        )
    return records
