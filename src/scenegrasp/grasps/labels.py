"""Moved to :mod:`scenegrasp.objects.grasp_labels`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.objects.grasp_labels as _moved
from scenegrasp.objects.grasp_labels import *  # noqa: F403
from scenegrasp.objects.grasp_labels import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
