"""Moved to :mod:`scenegrasp.encoding.yaw_bins`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.encoding.yaw_bins as _moved
from scenegrasp.encoding.yaw_bins import *  # noqa: F403
from scenegrasp.encoding.yaw_bins import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
