"""Fixtures shared by the whole test suite."""

from __future__ import annotations

import logging
from collections.abc import Iterator

import pytest


@pytest.fixture
def restore_logging() -> Iterator[None]:
    """Undo the root-logger set-up (handlers, level) that a CLI run through Hydra leaves behind."""
    root = logging.getLogger()
    saved = (list(root.handlers), root.level)
    yield
    for handler in root.handlers:
        if handler not in saved[0]:
            handler.close()
    root.handlers[:] = saved[0]
    root.setLevel(saved[1])


@pytest.fixture
def clean_run_env(monkeypatch, restore_logging) -> Iterator[None]:
    """No stray environment for CLI/training runs (W&B mode and folder, the root dir), and the
    logging set-up of Hydra runs undone afterwards."""
    for var in ("SCENEGRASP_ROOT", "WANDB_MODE", "WANDB_DIR"):
        monkeypatch.delenv(var, raising=False)
    yield
