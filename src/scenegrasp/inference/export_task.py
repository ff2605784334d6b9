"""Moved to :mod:`scenegrasp.tasks.export`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.tasks.export as _moved
from scenegrasp.tasks.export import *  # noqa: F403
from scenegrasp.tasks.export import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
