"""A camera loop that overlaps frames: frame t+1 is prepared and run through the network while
frame t is decoded.

::

    predictor = Predictor.from_onnx("export/", threads=1)     # one core per half
    for result in StreamingPredictor(predictor).run(camera_frames()):   # (rgb, depth, K) items
        use(result.objects)                                   # result.latency_s: capture -> out

Two threads, one per half of :meth:`~scenegrasp.inference.predictor.Predictor.predict`: the
network thread (``prepare`` and the network) and the caller's thread (peaks, the stage-1
decoder, transforms, refinement and grasp filter:
:meth:`~scenegrasp.inference.predictor.Predictor.objects_from_outputs`), joined by a queue of
``depth`` frames. On two cores each half gets one: give the predictor one-thread sessions
(``threads=1``); torch's own intra-op threads are set to 1 for the loop. The throughput is then
bound by the slower half instead of the sum of both; each frame's latency is about the sum,
plus the wait in the queue. ``pin_cores`` pins each thread to its own core (Linux); measured
here it was slower than leaving the placement to the scheduler (``python
experiments/int8_side_checks.py pinning``), so it is off by default.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from scenegrasp.inference.predictor import Predictor
from scenegrasp.inference.results import InferenceObject

__all__ = ["StreamResult", "StreamingPredictor"]

Frame = tuple[np.ndarray, np.ndarray, Any]  # (H, W, 3) RGB, (H, W) depth, (3, 3) K


@dataclass
class StreamResult:
    """One frame's objects (best score first) and its latency: from the moment the network
    thread took the frame to the moment its objects were ready (seconds)."""

    index: int
    objects: list[InferenceObject]
    latency_s: float


class _Failed:
    def __init__(self, error: BaseException) -> None:
        self.error = error


_DONE = object()


class StreamingPredictor:
    """:meth:`run` a stream of frames through ``predictor`` with the two halves overlapped.

    Args:
        predictor: the predictor (onnxruntime / OpenVINO sessions made with ``threads=1`` for
            two cores).
        depth: frames the network thread may run ahead (the queue's size).
        pin_cores: pin the network thread and the caller's thread to ``cores`` (Linux only;
            ignored elsewhere or with fewer than two cores available).
        cores: the two cores (default: the first two this process may use).
    """

    def __init__(self, predictor: Predictor, depth: int = 1, pin_cores: bool = False,
                 cores: Sequence[int] | None = None) -> None:  # fmt: skip
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self.predictor = predictor
        self.depth = int(depth)
        available = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        chosen = list(cores) if cores is not None else available[:2]
        self.cores = chosen if pin_cores and len(chosen) >= 2 else []

    def _pin(self, which: int) -> None:
        if self.cores:
            os.sched_setaffinity(0, {self.cores[which]})  # Linux: the calling thread

    def run(self, frames: Iterable[Frame]) -> Iterator[StreamResult]:
        """The objects of each frame, in order. An error in either half stops the loop and is
        raised here; leaving the loop early stops the network thread."""
        items: queue.Queue[Any] = queue.Queue(maxsize=self.depth)
        stop = threading.Event()

        def network_half() -> None:
            self._pin(0)
            try:
                for index, (rgb, depth, K) in enumerate(frames):
                    if stop.is_set():
                        return
                    start = time.perf_counter()
                    prepared = self.predictor.prepare(rgb, depth, K)
                    outputs = self.predictor.network_outputs(prepared)
                    while not stop.is_set():
                        try:
                            items.put((index, start, prepared, outputs), timeout=0.1)
                            break
                        except queue.Full:
                            continue
            except BaseException as exc:  # re-raised in the caller's thread
                items.put(_Failed(exc))
                return
            items.put(_DONE)

        saved_threads = torch.get_num_threads()
        saved_affinity = os.sched_getaffinity(0) if self.cores else None
        torch.set_num_threads(1)
        worker = threading.Thread(target=network_half, name="scenegrasp-network", daemon=True)
        worker.start()
        try:
            self._pin(1)
            while True:
                item = items.get()
                if item is _DONE:
                    return
                if isinstance(item, _Failed):
                    raise item.error
                index, start, prepared, outputs = item
                objects = self.predictor.objects_from_outputs(prepared, outputs)
                yield StreamResult(index, objects, time.perf_counter() - start)
        finally:
            stop.set()
            while worker.is_alive():  # unblock a network thread waiting on a full queue
                try:
                    items.get_nowait()
                except queue.Empty:
                    worker.join(timeout=0.05)
            torch.set_num_threads(saved_threads)
            if saved_affinity is not None:
                os.sched_setaffinity(0, saved_affinity)
