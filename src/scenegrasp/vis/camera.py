"""The camera moved to :mod:`scenegrasp.geometry.camera`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.geometry.camera as _moved
from scenegrasp.geometry.camera import *  # noqa: F403
from scenegrasp.geometry.camera import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
