"""Moved to :mod:`scenegrasp.tasks.pipeline`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.tasks.pipeline as _moved
from scenegrasp.tasks.pipeline import *  # noqa: F403
from scenegrasp.tasks.pipeline import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
