"""Moved to :mod:`scenegrasp.encoding.rotation`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.encoding.rotation as _moved
from scenegrasp.encoding.rotation import *  # noqa: F403
from scenegrasp.encoding.rotation import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
