"""A CSV logger that a resumed run appends to (Lightning's own deletes the previous metrics.csv).

:class:`ResumableCSVLogger` is Lightning's :class:`~lightning.pytorch.loggers.CSVLogger` with one
addition, ``resume_step``: when it is set (the training task sets it from the checkpoint it
resumes from), the rows of an existing ``metrics.csv`` whose ``step`` is below it are kept and the
new rows are appended after them; rows at or after it (logged after that checkpoint was written,
by the run that was killed) are dropped, so every step appears once, as in an uninterrupted run.
Without ``resume_step`` it starts a fresh file, as Lightning's logger does. It also reads the
file's header before every write, so that copies of the logger in other processes (``ddp_spawn``)
append consistently.
"""

from __future__ import annotations

import csv
import os
from typing import Any

from lightning.fabric.loggers.csv_logs import _ExperimentWriter as _FabricExperimentWriter
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment

__all__ = ["ResumableCSVLogger", "read_metrics_csv"]


def read_metrics_csv(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """Rows of a Lightning ``metrics.csv`` (empty cells are empty strings)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _step(row: dict[str, str]) -> float:
    try:
        return float(row.get("step") or "nan")
    except ValueError:
        return float("nan")


class _ResumingWriter(ExperimentWriter):
    def __init__(self, log_dir: str, resume_step: int | None) -> None:
        self._resuming = resume_step is not None
        kept: list[dict[str, str]] = []
        keys: list[str] = []
        path = os.path.join(log_dir, self.NAME_METRICS_FILE)
        if resume_step is not None and os.path.isfile(path):
            rows = read_metrics_csv(path)
            kept = [r for r in rows if _step(r) < resume_step]
            keys = sorted({k for r in kept for k, v in r.items() if v != ""} | {"step"})
        super().__init__(log_dir)  # deletes metrics.csv (_check_log_dir_exists)
        if kept:
            self.metrics_keys = keys
            with self._fs.open(self.metrics_file_path, "w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
                writer.writeheader()
                writer.writerows(kept)

    def _file_header(self) -> list[str]:
        with self._fs.open(self.metrics_file_path, "r", newline="") as fh:
            return next(csv.reader(fh), [])

    def save(self) -> None:
        """Append the buffered rows; the header is the union of the file's and the new keys.

        Lightning's writer trusts its in-memory header; a copy of the logger in another process
        (``ddp_spawn`` runs fit and test in child processes) has a stale one, and appending or
        rewriting with it corrupts the file or fails. Here the file's own header is read first.
        """
        if not self.metrics:
            return
        self._record_new_keys()
        if self._fs.isfile(self.metrics_file_path):
            header = self._file_header()
            keys = sorted(set(header) | set(self.metrics_keys))
            self.metrics_keys = keys
            if keys != header:
                self._rewrite_with_new_header(keys)
            mode = "a"
        else:
            mode = "w"
        with self._fs.open(self.metrics_file_path, mode, newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self.metrics_keys)
            if mode == "w":
                writer.writeheader()
            writer.writerows(self.metrics)
        self.metrics = []

    def _check_log_dir_exists(self) -> None:
        if not self._resuming:
            super()._check_log_dir_exists()  # warns, deletes the previous metrics.csv
        elif self._fs.isfile(self.metrics_file_path):
            self._fs.rm_file(self.metrics_file_path)  # its rows were read; rewritten below


class ResumableCSVLogger(CSVLogger):
    """:class:`CSVLogger` whose ``resume_step`` keeps the earlier rows of a resumed run.

    Args:
        resume_step: keep the rows of an existing ``metrics.csv`` with ``step < resume_step``
            (``None``: start a fresh file). Can also be set after construction, before the
            first metrics are logged.
        **kwargs: as :class:`CSVLogger` (``save_dir``, ``name``, ``version``, ...).
    """

    def __init__(self, *args: Any, resume_step: int | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.resume_step = resume_step

    @property
    @rank_zero_experiment
    def experiment(self) -> _FabricExperimentWriter:
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _ResumingWriter(self.log_dir, self.resume_step)
        return self._experiment
