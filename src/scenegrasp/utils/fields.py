"""One validator for the fields of config dataclasses.

Hydra and YAML hand a dataclass strings, ``bool`` for numbers, floats for ints and ListConfigs.
These helpers check a group of fields at once, store them as plain ``int`` / ``float`` (also on
frozen dataclasses) and raise one line naming the field, its bound and the value it got, e.g.
``refine.stride must be an int >= 1, got 0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from scenegrasp.config import ConfigError

__all__ = ["require_bool", "require_choice", "require_numbers"]


def _bound_text(minimum: float | None, above: float | None, maximum: float | None) -> str:
    low = f">= {minimum:g}" if minimum is not None else f"> {above:g}" if above is not None else ""
    if maximum is None:
        return f" {low}" if low else ""
    if minimum is not None:
        return f" in [{minimum:g}, {maximum:g}]"
    return f" {low} and <= {maximum:g}" if low else f" <= {maximum:g}"


def require_numbers(
    obj: Any,
    prefix: str,
    names: Iterable[str],
    *,
    integer: bool = False,
    minimum: float | None = None,
    above: float | None = None,
    maximum: float | None = None,
    optional: bool = False,
    error: type[Exception] = ConfigError,
) -> None:
    """Check and coerce the numeric fields ``names`` of ``obj`` in place.

    Args:
        prefix: what the message puts before the field name (``"refine"`` -> ``refine.stride``;
            ``""`` for the bare name).
        integer: the value must be a whole number (``2.0`` is accepted and stored as ``2``).
        minimum / above / maximum: ``value >= minimum``, ``value > above``, ``value <= maximum``.
        optional: ``None`` is allowed and kept.
        error: the exception raised (``ConfigError``, a ``ValueError``, by default).

    Booleans, strings, NaN and infinities are refused.
    """
    kind = "an int" if integer else "a number"
    for name in names:
        value = getattr(obj, name)
        if value is None and optional:
            continue
        ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
        if ok and integer:
            ok = float(value).is_integer()
        if ok:
            ok = (
                (minimum is None or value >= minimum)
                and (above is None or value > above)
                and (maximum is None or value <= maximum)
            )
        if not ok:
            field = f"{prefix}.{name}" if prefix else name
            null = "null or " if optional else ""
            raise error(
                f"{field} must be {null}{kind}{_bound_text(minimum, above, maximum)}, got {value!r}"
            )
        object.__setattr__(obj, name, int(value) if integer else float(value))


def require_bool(
    obj: Any, prefix: str, names: Iterable[str], *, error: type[Exception] = ConfigError
) -> None:
    """Each field of ``names`` must be ``True`` or ``False`` (not 0, 1 or a string)."""
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, bool):
            field = f"{prefix}.{name}" if prefix else name
            raise error(f"{field} must be true or false, got {value!r}")


def require_choice(
    obj: Any,
    prefix: str,
    name: str,
    choices: Sequence[Any],
    *,
    error: type[Exception] = ConfigError,
) -> None:
    """The field ``name`` must be one of ``choices``."""
    value = getattr(obj, name)
    if value not in choices:
        field = f"{prefix}.{name}" if prefix else name
        raise error(f"{field} must be one of {tuple(choices)}, got {value!r}")
