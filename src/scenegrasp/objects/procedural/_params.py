"""Seeded, recorded parameter draws: every generator samples through a :class:`ParamSampler`.

Drawing and building are split so that a manifest can store the drawn parameters (plain JSON
values) and an object can be rebuilt from them without the seed.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence

import numpy as np

ParamValue = float | int | str
Params = dict[str, ParamValue]


def check_seed(seed: int) -> int:
    """Return ``seed`` as a Python int, or raise ValueError unless it is a non-negative integer."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ValueError(
            f"seed must be a non-negative integer, got {seed!r} ({type(seed).__name__})"
        )
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    return int(seed)


def rng_for(category: str, seed: int) -> np.random.Generator:
    """A generator that depends on both the category and the seed, stable across runs.

    ``zlib.crc32`` (not ``hash()``, which is salted per process) mixes the category name in, so
    bottle seed 3 and mug seed 3 draw different numbers.
    """
    return np.random.default_rng([zlib.crc32(category.encode("utf-8")), check_seed(seed)])


class ParamSampler:
    """Draw named parameters from a seeded generator and record them as JSON-serialisable values."""

    def __init__(self, category: str, seed: int) -> None:
        self.rng = rng_for(category, seed)
        self.params: Params = {"category": category, "seed": check_seed(seed)}

    def _record(self, name: str, value: ParamValue) -> None:
        if name in self.params:
            raise ValueError(f"parameter {name!r} drawn twice")
        self.params[name] = value

    def uniform(self, name: str, lo: float, hi: float) -> float:
        """Uniform float in [lo, hi)."""
        if hi < lo:
            raise ValueError(f"{name}: empty range [{lo}, {hi}]")
        value = float(self.rng.uniform(lo, hi))
        self._record(name, value)
        return value

    def integer(self, name: str, lo: int, hi: int) -> int:
        """Uniform integer in [lo, hi] (both inclusive)."""
        if hi < lo:
            raise ValueError(f"{name}: empty range [{lo}, {hi}]")
        value = int(self.rng.integers(lo, hi + 1))
        self._record(name, value)
        return value

    def flag(self, name: str, p: float) -> int:
        """1 with probability ``p``, else 0 (stored as int to keep values float | int | str)."""
        value = int(self.rng.uniform() < p)
        self._record(name, value)
        return value

    def choice(self, name: str, options: Sequence[str], p: Sequence[float] | None = None) -> str:
        """One of ``options`` (optionally weighted by ``p``, normalised here)."""
        if not options:
            raise ValueError(f"{name}: no options to choose from")
        weights = None
        if p is not None:
            w = np.asarray(p, dtype=float)
            if w.shape != (len(options),) or np.any(w < 0) or w.sum() <= 0:
                raise ValueError(f"{name}: need {len(options)} non-negative weights, got {p}")
            weights = w / w.sum()
        value = str(options[int(self.rng.choice(len(options), p=weights))])
        self._record(name, value)
        return value


def get_float(params: Mapping[str, ParamValue], name: str) -> float:
    """Read a float parameter with an error naming the missing key."""
    if name not in params:
        raise ValueError(f"missing shape parameter {name!r}; have {sorted(params)}")
    return float(params[name])


def get_str(params: Mapping[str, ParamValue], name: str) -> str:
    """Read a string parameter with an error naming the missing key."""
    if name not in params:
        raise ValueError(f"missing shape parameter {name!r}; have {sorted(params)}")
    return str(params[name])
