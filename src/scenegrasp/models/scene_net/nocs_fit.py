"""Moved to :mod:`scenegrasp.encoding.nocs_fit`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.encoding.nocs_fit as _moved
from scenegrasp.encoding.nocs_fit import *  # noqa: F403
from scenegrasp.encoding.nocs_fit import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)
