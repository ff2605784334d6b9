"""What both LightningModules share: plain hyper-parameters, optimiser and scheduler specs, and
the scalars they log."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterable, Mapping
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf
from torch import Tensor

__all__ = ["build_optimizers", "factory_spec", "log_scalar", "plain_value"]


def plain_value(value: Any) -> Any:
    """``value`` as plain JSON/YAML-able containers: DictConfig, dataclasses and tuples unfolded."""
    if isinstance(value, (DictConfig, ListConfig)):
        value = OmegaConf.to_container(value, resolve=True)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): plain_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_value(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"not a plain config value: {value!r} ({type(value).__name__})")


def _qualname(obj: Any) -> str:
    return f"{obj.__module__}.{obj.__qualname__}"


def factory_spec(spec: Any, what: str) -> dict[str, Any] | None:
    """An optimiser/scheduler spec as a plain ``{"_target_": ..., **kwargs}`` mapping.

    Accepts such a mapping (a DictConfig too), ``None``, or a ``functools.partial`` of a class
    or function with plain keyword arguments (what ``hydra.utils.instantiate`` makes from
    ``_partial_: true``): it is stored as the equivalent mapping, so that hyper-parameters stay
    plain.
    """
    if spec is None:
        return None
    if isinstance(spec, functools.partial):
        if spec.args:
            raise ValueError(f"{what}: a partial with positional arguments cannot be saved")
        spec = {"_target_": _qualname(spec.func), **spec.keywords}
    elif callable(spec) and not isinstance(spec, Mapping):
        spec = {"_target_": _qualname(spec)}
    try:
        plain = plain_value(spec)
    except TypeError as exc:
        raise ValueError(f"{what} must be a mapping of plain values: {exc}") from exc
    if not isinstance(plain, dict) or not isinstance(plain.get("_target_"), str):
        raise ValueError(
            f"{what} must be a mapping with a '_target_' (e.g. {{'_target_': "
            f"'torch.optim.Adam', 'lr': 1e-4}}), got {spec!r}"
        )
    plain.pop("_partial_", None)
    return plain


def _build(spec: Mapping[str, Any], first: Any) -> Any:
    """Call ``spec['_target_']`` with ``first`` and the rest of ``spec`` as keyword arguments."""
    from hydra.utils import get_object

    kwargs = {k: v for k, v in spec.items() if k != "_target_"}
    return get_object(spec["_target_"])(first, **kwargs)


def build_optimizers(params: Iterable[Any], optimizer: Mapping[str, Any],
                     scheduler: Mapping[str, Any] | None, interval: str) -> Any:  # fmt: skip
    """What ``configure_optimizers`` returns for plain ``_target_`` specs: the optimiser alone,
    or with its LR scheduler stepping every ``interval`` (``"epoch"`` | ``"step"``), logged as
    ``train/lr``."""
    built = _build(optimizer, params)
    if scheduler is None:
        return built
    return {
        "optimizer": built,
        "lr_scheduler": {
            "scheduler": _build(scheduler, built),
            "interval": interval,
            "frequency": 1,
            "name": "train/lr",
        },
    }


def log_scalar(value: Any) -> Tensor | float:
    """A loss term as ``self.log`` takes it: a detached float32 scalar tensor, or a float."""
    if isinstance(value, Tensor):
        return value.detach().float().reshape(())
    return float(value)
