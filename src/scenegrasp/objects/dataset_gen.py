"""Moved to :mod:`scenegrasp.tasks.generate_objects` (a package now); its public names stay importable here."""

from typing import Any

import scenegrasp.tasks.generate_objects as _moved
from scenegrasp.tasks.generate_objects import *  # noqa: F403
from scenegrasp.tasks.generate_objects import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
