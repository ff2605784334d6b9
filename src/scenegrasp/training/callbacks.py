"""Callbacks for crashes and preemption.

:class:`CheckpointOnSignal` (in ``callbacks/default.yaml``) writes ``last.ckpt`` when a
preemption signal arrives (SLURM's USR2 from submitit, ``signal_delay_s`` before the kill) and
then hands the signal on to the handler installed before it (submitit's, which requeues the
job). The requeued job resumes from that step instead of the last validation.

:class:`FailAtStep` is fault injection for resume and sweep tests: it crashes a run at a given
step. A run that must survive crashes (a preempted SLURM job, an OOM-killed process, one failed
job of a sweep) is tested by crashing it on purpose, from the command line::

    scenegrasp train shapegrasp experiment=stage1_tiny \\
        +callbacks.fail._target_=scenegrasp.training.callbacks.FailAtStep \\
        +callbacks.fail.step=3 +callbacks.fail.mode=kill

``mode``: ``raise`` (a Python exception: ``finally`` blocks run, W&B is finished as failed),
``exit`` (``os._exit``: no clean-up at all), ``kill`` (``SIGKILL`` to the process itself, as
the kernel's OOM killer or ``scancel --signal=KILL`` would) or ``usr2`` (``SIGUSR2`` to itself,
once, as SLURM does before a preemption or the time limit). Then run the same command without
the callback and the run resumes from its ``last.ckpt``.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lightning.pytorch.callbacks import Callback

__all__ = ["FAIL_MODES", "CheckpointOnSignal", "FailAtStep", "InjectedFailure"]

log = logging.getLogger(__name__)

FAIL_MODES = ("raise", "exit", "kill", "usr2")


class InjectedFailure(RuntimeError):
    """What :class:`FailAtStep` raises in ``mode="raise"``."""


class FailAtStep(Callback):
    """Crash the run when the trainer's ``global_step`` reaches ``step`` (optimizer steps done).

    Args:
        step: fail at the start of the training batch that would make this optimizer step
            (``step=3``: steps 0, 1 and 2 are done, logged and possibly checkpointed);
            ``None``: never (the callback is inert, convenient in a sweep).
        mode: ``"raise"``, ``"exit"``, ``"kill"`` or ``"usr2"`` (see the module docstring;
            ``usr2`` signals once, at exactly ``step``, so that the resumed run goes on).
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
        self._signalled = False

    def on_train_batch_start(
        self, trainer: Any, pl_module: Any, batch: Any, batch_idx: int
    ) -> None:
        if self.step is None or int(trainer.global_step) < self.step:
            return
        if self.mode == "raise":
            raise InjectedFailure(f"injected failure at global step {trainer.global_step}")
        if self.mode == "exit":
            os._exit(self.exit_code)
        if self.mode == "usr2":
            # once, and only AT the step: a requeued run that resumes past it is left alone
            if not self._signalled and int(trainer.global_step) == self.step:
                self._signalled = True
                os.kill(os.getpid(), signal.SIGUSR2)
            return
        os.kill(os.getpid(), signal.SIGKILL)


class CheckpointOnSignal(Callback):
    """On a preemption signal: write ``last.ckpt`` after the current training batch, then pass
    the signal on to the handler that was installed before this one.

    The handler itself only notes the signal: saving from inside it could catch the optimizer
    half-way through a step. At the end of the training batch (every rank agrees, in DDP: a
    signal seen by any rank counts), the trainer saves ``<checkpoint dir>/last.ckpt``
    atomically. At the next hook (the next batch's start, validation's start or the end of
    fitting; Lightning hands a batch's metrics to the loggers after ``on_train_batch_end``)
    the loggers are flushed, the handlers are restored and the signal is handed on: to a Python
    handler (submitit's requeue) called with it; to the default action (the process ends by
    the signal, as it would have without this callback); or to nothing when it was ignored. A
    signal that arrives during validation is acted on after the next training batch, or when
    fitting ends. Resuming from a mid-epoch ``last.ckpt`` keeps the step count, the optimizer
    and the LR schedule; the rest of that epoch is drawn afresh (Lightning warns: a plain
    DataLoader cannot restore its position).

    Args:
        signals: signal names (``"SIGUSR2"``: what submitit asks SLURM to send); names this
            platform lacks are skipped. Handlers can only be installed from the main thread;
            elsewhere the callback is inert (and says so).
    """

    def __init__(self, signals: Sequence[str] = ("SIGUSR2",)) -> None:
        self.signals = tuple(str(s) for s in signals)
        for name in self.signals:
            if not name.startswith("SIG"):
                raise ValueError(
                    f"CheckpointOnSignal signals are names like 'SIGUSR2', got {name!r}"
                )
        self._previous: dict[int, Any] = {}
        self._pending: int | None = None  # the signal noted by the handler
        self._saved = False  # last.ckpt written for it; handed on at the next hook

    def on_train_start(self, trainer: Any, pl_module: Any) -> None:
        # not in setup(): Lightning saves every signal's handler after setup and puts them back
        # when fitting ends, which would reinstate this callback's handler after _restore()
        if self._previous:
            return
        if threading.current_thread() is not threading.main_thread():
            log.warning("CheckpointOnSignal: not in the main thread, no signal handlers installed")
            return
        for name in self.signals:
            number = getattr(signal, name, None)
            if number is not None:
                self._previous[int(number)] = signal.signal(number, self._note)

    def _note(self, signum: int, frame: Any) -> None:
        self._pending = int(signum)

    def on_train_batch_end(self, trainer: Any, pl_module: Any, outputs: Any, batch: Any,
                           batch_idx: int) -> None:  # fmt: skip
        if not self._previous or self._saved:
            return
        if not trainer.strategy.reduce_boolean_decision(self._pending is not None, all=False):
            return
        path = self.checkpoint_path(trainer)
        partial = path.with_name(path.name + ".partial")
        trainer.save_checkpoint(partial)
        if trainer.is_global_zero:
            os.replace(partial, path)
        log.warning("signal received: wrote %s at step %d", path, trainer.global_step)
        self._saved = True

    # The hand-on waits for the next hook: Lightning sends a batch's step metrics to the
    # loggers only after on_train_batch_end, and they must be flushed before the process ends.
    def on_train_batch_start(self, trainer: Any, pl_module: Any, batch: Any,
                             batch_idx: int) -> None:  # fmt: skip
        self._hand_on_if_saved(trainer)

    def on_validation_start(self, trainer: Any, pl_module: Any) -> None:
        self._hand_on_if_saved(trainer)

    def _hand_on_if_saved(self, trainer: Any) -> None:
        if self._saved:
            self._hand_on(trainer, self._pending or int(signal.SIGUSR2))

    @staticmethod
    def checkpoint_path(trainer: Any) -> Path:
        """``last.ckpt`` in the checkpoint callback's folder (where ``ckpt_path=last`` looks)."""
        callback = trainer.checkpoint_callback
        folder = (
            getattr(callback, "dirpath", None) or Path(trainer.default_root_dir) / "checkpoints"
        )
        Path(folder).mkdir(parents=True, exist_ok=True)
        return Path(folder) / "last.ckpt"

    def _restore(self) -> dict[int, Any]:
        previous, self._previous = self._previous, {}
        for number, handler in previous.items():
            signal.signal(number, handler)
        return previous

    def _hand_on(self, trainer: Any, signum: int) -> None:
        """Flush the loggers, restore the handlers, then pass ``signum`` to the previous one."""
        for logger in trainer.loggers:  # the rows up to this step, before the process may end
            logger.save()
        previous = self._restore().get(signum, signal.SIG_DFL)
        self._pending, self._saved = None, False
        if callable(previous):
            previous(signum, None)
        elif previous in (signal.SIG_DFL, None):
            os.kill(os.getpid(), signum)  # the default action, now that it is restored

    def teardown(self, trainer: Any, pl_module: Any, stage: str) -> None:
        if stage == "fit" and self._previous:
            if self._pending is not None:  # after the last training batch (or during its save)
                self._hand_on(trainer, self._pending)
            else:
                self._restore()

    def on_exception(self, trainer: Any, pl_module: Any, exception: BaseException) -> None:
        self._pending, self._saved = None, False
        self._restore()
