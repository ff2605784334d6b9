"""A Lightning callback for the Ctrl-C tests: ``SIGINT`` to its own process at a given step.

Not a test module: the training subprocesses import it (``PYTHONPATH`` = this folder) through
``+callbacks.sigint._target_=sigint_callback.SigintAtStep +callbacks.sigint.step=<n>``.
"""

from __future__ import annotations

import os
import signal
from typing import Any

from lightning.pytorch.callbacks import Callback


class SigintAtStep(Callback):
    """Send ``SIGINT`` (what Ctrl-C sends) to this process at the start of global step ``step``
    (steps before it are done and checkpointed as usual)."""

    def __init__(self, step: int) -> None:
        self.step = int(step)

    def on_train_batch_start(
        self, trainer: Any, pl_module: Any, batch: Any, batch_idx: int
    ) -> None:
        if int(trainer.global_step) == self.step:
            os.kill(os.getpid(), signal.SIGINT)


def sigint_overrides(step: int) -> list[str]:
    """The command-line overrides that add the callback."""
    return ["+callbacks.sigint._target_=sigint_callback.SigintAtStep",
            f"+callbacks.sigint.step={step}"]  # fmt: skip


def default_sigint() -> None:
    """``preexec_fn`` of a training subprocess: SIGINT back to its default disposition.

    A shell without job control starts background commands with SIGINT ignored, and a child
    inherits that: Python then installs no Ctrl-C handler, and the test's SIGINT would do
    nothing. The tests must not depend on how pytest itself was started.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def env_with_this_folder() -> dict[str, str]:
    """The environment of a training subprocess that can import this module."""
    here = os.path.dirname(os.path.abspath(__file__))
    env = {k: v for k, v in os.environ.items() if k != "SCENEGRASP_ROOT"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (here, env.get("PYTHONPATH")) if p)
    return env
