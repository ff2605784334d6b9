"""The prediction format moved to :mod:`scenegrasp.predictions` (shared by inference and
evaluation); every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.predictions as _moved
from scenegrasp.predictions import *  # noqa: F403
from scenegrasp.predictions import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
