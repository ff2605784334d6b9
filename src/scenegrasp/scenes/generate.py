"""Moved to :mod:`scenegrasp.tasks.generate_scenes`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.tasks.generate_scenes as _moved
from scenegrasp.tasks.generate_scenes import *  # noqa: F403
from scenegrasp.tasks.generate_scenes import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
