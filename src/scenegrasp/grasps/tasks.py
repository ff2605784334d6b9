"""Moved to :mod:`scenegrasp.tasks.labels`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.tasks.labels as _moved
from scenegrasp.tasks.labels import *  # noqa: F403
from scenegrasp.tasks.labels import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
