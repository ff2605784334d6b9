"""Fault injection for resume and sweep tests: :class:`FailAtStep` crashes a run at a given step.

A run that must survive crashes (a preempted SLURM job, an OOM-killed process, one failed job
of a sweep) is tested by crashing it on purpose, from the command line::

    scenegrasp train shapegrasp experiment=stage1_tiny \\
        +callbacks.fail._target_=scenegrasp.training.callbacks.FailAtStep \\
        +callbacks.fail.step=3 +callbacks.fail.mode=kill

``mode``: ``raise`` (a Python exception: ``finally`` blocks run, W&B is finished as failed),
``exit`` (``os._exit``: no clean-up at all) or ``kill`` (``SIGKILL`` to the process itself, as
the kernel's OOM killer or ``scancel --signal=KILL`` would). Then run the same command without
the callback and the run resumes from its ``last.ckpt``.
"""

from __future__ import annotations

import os
import signal
from typing import Any

from lightning.pytorch.callbacks import Callback

__all__ = ["FAIL_MODES", "FailAtStep", "InjectedFailure"]

FAIL_MODES = ("raise", "exit", "kill")


class InjectedFailure(RuntimeError):
    """What :class:`FailAtStep` raises in ``mode="raise"``."""


class FailAtStep(Callback):
    """Crash the run when the trainer's ``global_step`` reaches ``step`` (optimizer steps done).

    Args:
        step: fail at the start of the training batch that would make this optimizer step
            (``step=3``: steps 0, 1 and 2 are done, logged and possibly checkpointed);
            ``None``: never (the callback is inert, convenient in a sweep).
        mode: ``"raise"``, ``"exit"`` or ``"kill"`` (see the module docstring).
        exit_code: the status of ``mode="exit"``.
    """

    def __init__(self, step: int | None, mode: str = "raise", exit_code: int = 3) -> None:
        if mode not in FAIL_MODES:
            raise ValueError(f"FailAtStep mode must be one of {FAIL_MODES}, got {mode!r}")
        if step is not None and (isinstance(step, bool) or int(step) != step or step < 0):
            raise ValueError(f"FailAtStep step must be a non-negative int or null, got {step!r}")
        self.step = None if step is None else int(step)
        self.mode = mode
        self.exit_code = int(exit_code)

    def on_train_batch_start(
        self, trainer: Any, pl_module: Any, batch: Any, batch_idx: int
    ) -> None:
        if self.step is None or int(trainer.global_step) < self.step:
            return
        if self.mode == "raise":
            raise InjectedFailure(f"injected failure at global step {trainer.global_step}")
        if self.mode == "exit":
            os._exit(self.exit_code)
        os.kill(os.getpid(), signal.SIGKILL)
