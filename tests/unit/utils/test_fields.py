"""The shared config-field validator: coercion, bounds and one-line messages."""

from __future__ import annotations

import dataclasses
import math

import pytest

from scenegrasp.config import ConfigError
from scenegrasp.utils.fields import require_bool, require_choice, require_numbers


@dataclasses.dataclass(frozen=True)
class _Cfg:
    n: object = 3
    x: object = 0.5
    flag: object = True
    mode: object = "a"


def test_numbers_are_coerced_on_a_frozen_dataclass():
    cfg = _Cfg(n=4.0, x=2)
    require_numbers(cfg, "cfg", ("n",), integer=True, minimum=1)
    require_numbers(cfg, "cfg", ("x",), minimum=0)
    assert cfg.n == 4 and type(cfg.n) is int
    assert cfg.x == 2.0 and type(cfg.x) is float


@pytest.mark.parametrize(
    ("value", "kwargs", "message"),
    [
        (0, {"integer": True, "minimum": 1}, "cfg.n must be an int >= 1, got 0"),
        (2.5, {"integer": True}, "cfg.n must be an int, got 2.5"),
        (True, {}, "cfg.n must be a number, got True"),
        ("3", {}, "cfg.n must be a number, got '3'"),
        (math.nan, {"minimum": 0}, "cfg.n must be a number >= 0, got nan"),
        (math.inf, {}, "cfg.n must be a number, got inf"),
        (0.0, {"above": 0}, "cfg.n must be a number > 0, got 0.0"),
        (1.5, {"minimum": 0, "maximum": 1}, r"cfg.n must be a number in \[0, 1\], got 1.5"),
        (None, {"above": 0}, "cfg.n must be a number > 0, got None"),
    ],
)
def test_bad_numbers_name_the_field_the_bound_and_the_value(value, kwargs, message):
    with pytest.raises(ConfigError, match=f"^{message}$"):
        require_numbers(_Cfg(n=value), "cfg", ("n",), **kwargs)


def test_bounds_are_inclusive_where_they_say_so_and_none_can_be_allowed():
    require_numbers(_Cfg(n=0), "cfg", ("n",), minimum=0, maximum=0)
    cfg = _Cfg(n=None)
    require_numbers(cfg, "cfg", ("n",), above=0, optional=True)
    assert cfg.n is None
    with pytest.raises(ConfigError, match="must be null or a number > 0, got -1"):
        require_numbers(_Cfg(n=-1), "cfg", ("n",), above=0, optional=True)


def test_bare_names_bools_choices_and_the_error_type():
    with pytest.raises(ValueError, match=r"^n must be a number >= 0, got -1$"):
        require_numbers(_Cfg(n=-1), "", ("n",), minimum=0, error=ValueError)
    with pytest.raises(ConfigError, match=r"cfg\.flag must be true or false, got 1"):
        require_bool(_Cfg(flag=1), "cfg", ("flag",))
    require_bool(_Cfg(flag=False), "cfg", ("flag",))
    with pytest.raises(ConfigError, match=r"cfg.mode must be one of \('a', 'b'\), got 'c'"):
        require_choice(_Cfg(mode="c"), "cfg", "mode", ["a", "b"])
    require_choice(_Cfg(mode="b"), "cfg", "mode", ("a", "b"))
