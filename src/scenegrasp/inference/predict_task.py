"""Moved to :mod:`scenegrasp.tasks.predict`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.tasks.predict as _moved
from scenegrasp.tasks.predict import *  # noqa: F403
from scenegrasp.tasks.predict import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
