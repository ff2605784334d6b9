"""Where the Hydra configs live, how to compose them outside a run, and user-facing errors.

The config tree is found in this order:

1. ``$SCENEGRASP_CONFIG_DIR`` if set (it must be a folder);
2. the repository's ``conf/`` for a source checkout (``<repo>/src/scenegrasp/config.py`` ->
   ``<repo>/conf``);
3. the copy packaged into the wheel (``scenegrasp/conf``, see ``pyproject.toml``).

:func:`compose_config` composes a top-level config the way a run would (same search path, same
overrides grammar) and makes ``${hydra:...}`` interpolations resolvable, for tests and notebooks.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf, open_dict

CONFIG_DIR_ENV = "SCENEGRASP_CONFIG_DIR"
HYDRA_VERSION_BASE = "1.3"
_T = TypeVar("_T")


class ScenegraspError(Exception):
    """An error meant for the user: the CLI prints its message, without a traceback, and exits 1."""


class ConfigError(ScenegraspError, ValueError):
    """A config value that cannot work (unknown name, refused output folder, ...)."""


def _source_checkout_conf() -> Path | None:
    here = Path(__file__).resolve()
    # <repo>/src/scenegrasp/config.py
    if here.parent.parent.name != "src":
        return None
    candidate = here.parent.parent.parent / "conf"
    return candidate if candidate.is_dir() else None


def config_dir() -> Path:
    """The absolute path of the Hydra config tree (see the module docstring for the order)."""
    env = os.environ.get(CONFIG_DIR_ENV)
    if env:
        path = Path(env).expanduser().resolve()
        if not path.is_dir():
            raise ConfigError(f"${CONFIG_DIR_ENV}={env!r} is not a folder")
        return path
    checkout = _source_checkout_conf()
    if checkout is not None:
        return checkout
    packaged = Path(__file__).resolve().parent / "conf"
    if packaged.is_dir():
        return packaged
    raise ConfigError(
        "cannot find the scenegrasp config folder: not a source checkout (no <repo>/conf) and "
        f"no packaged scenegrasp/conf; set ${CONFIG_DIR_ENV} to a conf/ folder"
    )


def available_configs(directory: Path | None = None) -> list[str]:
    """Names of the top-level (primary) configs: ``conf/*.yaml`` without the suffix, sorted."""
    directory = directory or config_dir()
    return sorted(p.stem for p in directory.glob("*.yaml"))


def compose_config(
    config_name: str,
    overrides: Sequence[str] = (),
    *,
    output_dir: str | os.PathLike[str] | None = None,
    return_hydra_config: bool = False,
    directory: Path | None = None,
) -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with ``overrides`` outside of a Hydra run.

    ``${hydra:...}`` interpolations (``paths.output_dir``, ``hydra.runtime.choices``) resolve as
    they would in a run: :class:`hydra.core.hydra_config.HydraConfig` is set from the composed
    config, with ``hydra.runtime.output_dir`` = ``output_dir`` (default: a not-yet-created folder
    ``outputs/compose`` under the working directory).

    Args:
        config_name: a primary config, e.g. ``"generate_objects"``.
        overrides: Hydra override strings, e.g. ``["objects=tiny", "workers=0"]``.
        output_dir: what ``${hydra:runtime.output_dir}`` resolves to.
        return_hydra_config: keep the ``hydra`` node in the returned config.
        directory: config tree to use instead of :func:`config_dir`.

    Returns:
        the composed config (struct mode, like inside a run).
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    directory = directory or config_dir()
    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(directory), version_base=HYDRA_VERSION_BASE):
        cfg = compose(config_name=config_name, overrides=list(overrides), return_hydra_config=True)
    out = Path(output_dir) if output_dir is not None else Path.cwd() / "outputs" / "compose"
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(out.resolve())
        if "job" in cfg.hydra and cfg.hydra.job.get("num") is None:
            cfg.hydra.job.num = 0
    HydraConfig.instance().set_config(cfg)
    if not return_hydra_config:
        with open_dict(cfg):
            del cfg["hydra"]
    return cfg


def dataclass_from_config(cls: type[_T], value: Any, what: str) -> _T:
    """``cls(**value)`` from a config mapping (a DictConfig too), or ``value`` if already a ``cls``.

    ``None`` gives the defaults, a ``_target_`` key is ignored, and unknown keys (config typos)
    raise a :class:`ConfigError` naming them and the valid ones, instead of a ``TypeError``.
    """
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, DictConfig):
        value = OmegaConf.to_container(value, resolve=True)
    if not isinstance(value, Mapping):
        raise ConfigError(f"{what} must be a mapping of {cls.__name__} fields, got {value!r}")
    fields = {str(k): v for k, v in value.items() if k != "_target_"}
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ConfigError(
            f"{what} config has unknown fields {unknown}; {cls.__name__} takes {sorted(known)}"
        )
    return cls(**fields)
