"""Moved to :mod:`scenegrasp.tasks.retest`; every name of it, private ones included, stays importable here."""

from typing import Any

import scenegrasp.tasks.retest as _moved
from scenegrasp.tasks.retest import *  # noqa: F403
from scenegrasp.tasks.retest import __all__ as __all__


def __getattr__(name: str) -> Any:
    return getattr(_moved, name)


if __name__ == "__main__":
    raise SystemExit(_moved.main())
