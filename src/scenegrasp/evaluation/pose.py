"""Moved to :mod:`scenegrasp.metrics.pose_map`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.metrics.pose_map as _moved
from scenegrasp.metrics.pose_map import *  # noqa: F403
from scenegrasp.metrics.pose_map import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
