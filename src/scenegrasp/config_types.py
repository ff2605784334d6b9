"""Wrong-type overrides, refused before a task runs: ``trainer.max_epochs=abc`` is an error.

Hydra parses ``key=value`` by the value's own look (``abc`` is a string, ``3`` an int) and
OmegaConf leaves a plain YAML config untyped, so ``trainer.max_epochs=abc`` or
``intrinsics=abc`` reach the task and fail there, late and with a traceback. This module
compares the config a job got with the same command's config composed without the user's
value overrides (its *baseline*: same group choices, defaults of every key) and refuses a value
of the wrong type, with one line naming the key, the expected type, the value and a fix.

The type of a key is its baseline value's (:func:`type_problem`):

* ``true``/``false`` -> a boolean; an int -> an integer (an integral float such as ``3.0`` is
  taken, and turned into ``3``); a float -> a number (int or float);
* a list -> a list; when the default's items are all of one kind (numbers, lists of numbers,
  booleans) each item is checked the same way; a mapping -> a mapping, checked key by key;
* a default of ``null`` or a string, an interpolation (``${...}``) on either side and a key
  only the user added (``+key=value``) are left alone; ``null`` is always accepted as a value;
* a few keys take several types by design (:data:`LOOSE`: Lightning's ``trainer.devices``,
  ``trainer.limit_*_batches``, ...), and a few keys whose default is ``null`` have a declared
  type (:data:`DECLARED`: ``predict``'s ``intrinsics`` is a list of numbers).

The CLI runs :func:`check_config_types` in every job before its task (``scenegrasp.cli``), and
for a ``-m`` sweep :func:`check_override_values` on every value of the sweep before the first
job starts. Composing the baseline is the cost (one more compose, skipped when no override sets
a value).
"""

from __future__ import annotations

import fnmatch
import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from scenegrasp.config import ConfigError

__all__ = [
    "DECLARED",
    "LOOSE",
    "Declared",
    "TypeCheck",
    "baseline_overrides",
    "check_config_types",
    "check_override_values",
    "kind_of",
    "mismatch",
    "override_text",
    "type_name",
    "type_problem",
]


Kind = tuple[Any, ...]
"""A type: ``("bool",)``, ``("int",)``, ``("number",)`` (int or float), ``("numarray",)`` (a list
of numbers or of lists of numbers), ``("list", item kind)``, ``("map",)`` or ``("any",)``."""

ANY: Kind = ("any",)
BOOL: Kind = ("bool",)
INT: Kind = ("int",)
NUMBER: Kind = ("number",)
NUMBER_ARRAY: Kind = ("numarray",)
MAPPING: Kind = ("map",)


def list_of(item: Kind) -> Kind:
    return ("list", item)


@dataclass(frozen=True)
class Declared:
    """The type of a key whose default is ``null``: its kind, an example value (the fix named
    in the message) and, optionally, how the message names the type."""

    kind: Kind
    example: str
    what: str = ""


#: Keys that take several types by design (fnmatch patterns over the full key) -> their kind
#: (``ANY``: not checked).
LOOSE: dict[str, Kind] = {
    "trainer.devices": ANY,  # 1, "auto", [0, 1]
    "trainer.precision": ANY,  # 32, "16-mixed", "bf16-mixed"
    "trainer.max_time": ANY,  # "00:12:00:00" or a mapping
    "trainer.limit_*_batches": NUMBER,  # a count (int) or a fraction (float)
    "trainer.overfit_batches": NUMBER,
    "trainer.val_check_interval": NUMBER,
}

#: Per primary config: keys whose default is ``null`` but whose type is known.
DECLARED: dict[str, dict[str, Declared]] = {
    "predict": {
        "intrinsics": Declared(
            NUMBER_ARRAY,
            "[591.0125,590.16775,322.525,244.11084]",
            "a list of numbers ([fx, fy, cx, cy] or a 3x3 K)",
        ),
        "max_frames": Declared(INT, "10"),
        "min_distance": Declared(INT, "10"),
        "heatmap_threshold": Declared(NUMBER, "0.5"),
        "centre_nms": Declared(NUMBER, "0.5"),
    },
    "eval": {"max_frames": Declared(INT, "10")},
}


# --------------------------------------------------------------------------------------------
# Values
# --------------------------------------------------------------------------------------------


def override_text(value: Any) -> str:
    """``value`` as one would type it in a Hydra override (``true``, ``[1,2]``, ``{a:1}``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ",".join(override_text(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{override_text(v)}" for k, v in value.items()) + "}"
    return str(value)


def _describe(value: Any) -> str:
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, bool):
        return f"the boolean {override_text(value)}"
    if isinstance(value, int | float):
        return f"the number {value!r}"
    if isinstance(value, list | tuple):
        return f"the list {override_text(value)}"
    if isinstance(value, Mapping):
        return f"the mapping {override_text(value)}"
    return repr(value)


def _is_interpolation(value: Any) -> bool:
    return isinstance(value, str) and "${" in value


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def kind_of(default: Any) -> Kind:
    """The kind a default value gives its key (``ANY`` for ``null``, strings, interpolations)."""
    if isinstance(default, bool):
        return BOOL
    if isinstance(default, int):
        return INT
    if isinstance(default, float):
        return NUMBER
    if isinstance(default, list | tuple):
        return list_of(_item_kind(default))
    if isinstance(default, Mapping):
        return MAPPING
    return ANY


def _item_kind(items: Sequence[Any]) -> Kind:
    kinds = {kind_of(v) for v in items}
    if len(kinds) == 1:
        (kind,) = kinds
        return ANY if kind == MAPPING else kind
    if kinds and kinds <= {INT, NUMBER}:
        return NUMBER
    return ANY


#: how a message names each kind: (singular, plural)
_KIND_NAMES = {
    "bool": ("true or false", "booleans"),
    "int": ("an integer", "integers"),
    "number": ("a number", "numbers"),
    "numarray": ("a list of numbers", "lists of numbers"),
    "map": ("a mapping", "mappings"),
}


def _plural(kind: Kind) -> str:
    if kind[0] == "list":
        return "lists" if kind[1] == ANY else f"lists of {_plural(kind[1])}"
    return _KIND_NAMES.get(kind[0], ("", "values"))[1]


def type_name(kind: Kind) -> str:
    """How a message names ``kind``: ``an integer``, ``a list of numbers``, ..."""
    if kind[0] == "list":
        return "a list" if kind[1] == ANY else f"a list of {_plural(kind[1])}"
    return _KIND_NAMES.get(kind[0], ("any value", ""))[0]


def mismatch(kind: Kind, value: Any) -> str | None:
    """``None`` when ``value`` fits ``kind``; else why not (``""``, or which list item)."""
    if value is None or kind == ANY or _is_interpolation(value):
        return None
    if kind == BOOL:
        return None if isinstance(value, bool) else ""
    if kind == INT:
        integral = isinstance(value, float) and value.is_integer()
        return None if integral or (isinstance(value, int) and not isinstance(value, bool)) else ""
    if kind == NUMBER:
        return None if _is_number(value) else ""
    if kind == MAPPING:
        return None if isinstance(value, Mapping) else ""
    if kind == NUMBER_ARRAY:
        if not isinstance(value, list | tuple):
            return ""
        for i, item in enumerate(value):
            row = item if isinstance(item, list | tuple) else [item]
            if not row or not all(_is_number(v) for v in row):
                return f"item {i} is {_describe(item)}"
        return None
    if kind[0] == "list":
        if not isinstance(value, list | tuple):
            return ""
        for i, item in enumerate(value):
            if mismatch(kind[1], item) is not None:
                return f"item {i} is {_describe(item)}"
        return None
    return None


def _example(key: str, default: Any) -> str:
    """An override that fits ``default`` (the default itself, or one field of a mapping)."""
    if isinstance(default, Mapping) and default:
        field, value = next(iter(default.items()))
        return _example(f"{key}.{field}", value)
    return f"{key}={override_text(default)}"


@dataclass
class TypeCheck:
    """What the checks found: one message per wrong value, and the integral floats given to
    integer keys (``[(key, int value)]``, to be written back as ints)."""

    problems: list[str] = field(default_factory=list)
    coerced: list[tuple[str, int]] = field(default_factory=list)

    def raise_if_any(self) -> None:
        """A :class:`~scenegrasp.config.ConfigError` with every problem, on one line."""
        if self.problems:
            raise ConfigError("; ".join(self.problems))


def type_problem(
    key: str,
    default: Any,
    value: Any,
    *,
    declared: Declared | None = None,
    found: TypeCheck | None = None,
) -> TypeCheck:
    """Check ``value`` (plain Python, as OmegaConf or Hydra's parser gives it) against the kind
    of ``default`` at config key ``key``; a mapping is checked key by key (keys ``default``
    lacks are left alone). Returns ``found`` (a new :class:`TypeCheck` by default), extended."""
    found = found if found is not None else TypeCheck()
    if default is None and declared is not None:
        kind = declared.kind
    else:
        loose = [k for pat, k in LOOSE.items() if fnmatch.fnmatchcase(key, pat)]
        kind = loose[0] if loose else kind_of(default)
    if kind == ANY or value is None or _is_interpolation(value):
        return found
    if kind == MAPPING and isinstance(value, Mapping):
        for name, sub in value.items():
            if name in default:
                type_problem(f"{key}.{name}", default[name], sub, found=found)
        return found
    reason = mismatch(kind, value)
    if reason is None:
        if kind == INT and isinstance(value, float):
            found.coerced.append((key, int(value)))
        return found
    got = _describe(value) + (f" ({reason})" if reason else "")
    if declared is not None and default is None:
        what, fix = declared.what or type_name(kind), f"give e.g. {key}={declared.example}"
    elif kind == MAPPING:
        what, fix = type_name(kind), f"set its fields instead, e.g. {_example(key, default)}"
    else:
        what, fix = type_name(kind), f"give e.g. {_example(key, default)} (the default)"
    found.problems.append(f"config key {key} takes {what}, got {got}: {fix}")
    return found


def _plain(cfg: Any) -> Any:
    if isinstance(cfg, DictConfig | ListConfig):
        return OmegaConf.to_container(cfg, resolve=False)
    return cfg


def check_config_types(
    cfg: DictConfig | Mapping[str, Any],
    baseline: DictConfig | Mapping[str, Any],
    config_name: str | None = None,
) -> TypeCheck:
    """Every leaf of ``cfg`` against the same key of ``baseline`` (see the module docstring).

    Args:
        cfg: the job's composed config (or a sparse mapping of overridden keys).
        baseline: the same command composed without the user's value overrides.
        config_name: the primary config, for the :data:`DECLARED` types of null defaults.

    Returns:
        the problems (one message each) and the integral floats to write back as ints.
    """
    values, defaults = _plain(cfg), _plain(baseline)
    declared = DECLARED.get(config_name or "", {})
    found = TypeCheck()
    if not isinstance(values, Mapping) or not isinstance(defaults, Mapping):
        return found
    for key, value in values.items():
        if key == "hydra" or key not in defaults:
            continue
        type_problem(str(key), defaults[key], value, declared=declared.get(str(key)), found=found)
    return found


# --------------------------------------------------------------------------------------------
# Overrides: which ones the baseline keeps, and the sweep values of the others
# --------------------------------------------------------------------------------------------


def _role(o: Any, groups: set[str]) -> str:
    """``"shape"``: the override shapes the config and the baseline keeps it (Hydra's own, a
    ``~`` delete, a group choice, ``+`` of a group); ``"added"``: ``+key=value`` of a key only
    it adds (left out, never checked); ``"value"``: ``key=value`` or ``++key=value``, checked."""
    group = o.package is not None or o.key_or_group in groups or "/" in o.key_or_group
    if o.is_hydra_override() or o.is_delete() or group:
        return "shape"
    return "added" if o.is_add() else "value"


def baseline_overrides(
    overrides: Sequence[str], groups: Iterable[str], *, limit: int = 8
) -> list[list[str]] | None:
    """The override lists the baselines are composed with: the overrides that shape the config
    (group choices, Hydra's own, deletes; not the ``key=value`` ones), one list per combination
    of the group sweeps among them (``trainer=cpu,gpu``; at most ``limit``). ``groups`` are the
    config group names (e.g. ``hydra.runtime.choices``). ``None`` when no override sets the
    value of a key the config has (nothing to check)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    groups = set(groups)
    alternatives: list[list[str]] = []
    dropped = False
    for o in OverridesParser.create().parse_overrides(list(overrides)):
        role = _role(o, groups)
        if role != "shape":
            dropped = dropped or role == "value"
        elif o.is_sweep_override():
            try:
                options = list(itertools.islice(o.sweep_string_iterator(), limit))
            except Exception:  # an interval sweep of a group: not enumerable
                options = []
            alternatives.append([f"{o.get_key_element()}={v}" for v in options[:limit]])
        else:
            alternatives.append([o.input_line or ""])
    if not dropped:
        return None
    return [list(c) for c in itertools.islice(itertools.product(*alternatives), limit)]


def _select(container: Any, key: str) -> tuple[bool, Any]:
    node = container
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return False, None
        node = node[part]
    return True, node


def check_override_values(
    overrides: Sequence[str],
    baseline: DictConfig | Mapping[str, Any],
    groups: Iterable[str],
    config_name: str | None = None,
) -> list[str]:
    """Every value of every value override (each value of a ``a=1,2`` or ``range`` sweep too)
    against ``baseline``: the check of a sweep before its first job runs. Returns the problems."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import ValueType

    defaults = _plain(baseline)
    declared = DECLARED.get(config_name or "", {})
    groups = set(groups)
    problems: list[str] = []
    for o in OverridesParser.create().parse_overrides(list(overrides)):
        key = o.key_or_group
        if _role(o, groups) != "value":
            continue
        present, default = _select(defaults, key)
        if not present:
            continue
        if o.value_type == ValueType.ELEMENT:
            values: list[Any] = [o.value()]
        elif o.value_type in (ValueType.CHOICE_SWEEP, ValueType.SIMPLE_CHOICE_SWEEP,
                              ValueType.RANGE_SWEEP):  # fmt: skip
            values = list(itertools.islice(o.sweep_iterator(), 10_000))
        else:  # interval sweeps (Optuna) are drawn by their sweeper
            continue
        for value in values:
            found = type_problem(key, default, value, declared=declared.get(key))
            problems.extend(p for p in found.problems if p not in problems)
    return problems
