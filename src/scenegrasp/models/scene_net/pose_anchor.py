"""Moved to :mod:`scenegrasp.encoding.pose_anchor`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.encoding.pose_anchor as _moved
from scenegrasp.encoding.pose_anchor import *  # noqa: F403
from scenegrasp.encoding.pose_anchor import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
