"""The prediction format moved to :mod:`scenegrasp.predictions` (shared by inference and
evaluation); its names stay importable here."""

from scenegrasp.predictions import *  # noqa: F403
from scenegrasp.predictions import __all__ as __all__
