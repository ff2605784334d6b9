"""One command's job through Hydra: the config checks before its task, the run state, a closed stdout."""

from __future__ import annotations

import importlib
import logging
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omegaconf import DictConfig

from scenegrasp.config import ScenegraspError

if TYPE_CHECKING:
    from scenegrasp.cli import Command

log = logging.getLogger("scenegrasp")


@dataclass
class _RunState:
    """What the jobs of one invocation report back to :func:`main` (in-process launchers)."""

    jobs: int = 0
    errors: list[str] = field(default_factory=list)
    records: list[Any] = field(default_factory=list)
    results: list[Any] = field(default_factory=list)
    #: type-check baselines by (config name, overrides) they were composed with (a sweep's
    #: jobs share them)
    baselines: dict[tuple[str, ...], DictConfig] = field(default_factory=dict)


def _silence_stdout() -> None:
    """After a ``BrokenPipeError``: stdout to /dev/null, so that nothing more (the flush at exit
    included) fails on it (the recipe of the Python docs, ``signal`` module, SIGPIPE note)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)
    except (OSError, ValueError, AttributeError):  # no real stdout (None, or captured)
        pass


class _PipeGuard:
    """``sys.stdout`` while a command runs: a write or flush to a closed pipe turns stdout into
    /dev/null and sets :attr:`broken` instead of raising, so that Hydra's own printing
    (``--cfg``, ``--help``, which it would report as a traceback) and the tasks' tables end
    quietly too. Everything else is the wrapped stream's."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self.broken = False

    def write(self, text: str) -> int:
        if self.broken:
            return len(text)
        try:
            return int(self._stream.write(text))
        except BrokenPipeError:
            self._close()
            return len(text)

    def flush(self) -> None:
        if self.broken:
            return
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._close()

    def _close(self) -> None:
        self.broken = True
        _silence_stdout()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _load_task(spec: str) -> Callable[[DictConfig], Any]:
    module_name, _, attr = spec.partition(":")
    module = importlib.import_module(module_name)
    return getattr(module, attr)


def _type_baseline(cmd: Command, hydra_cfg: Any, state: _RunState) -> DictConfig | None:
    """The job's config composed without the user's value overrides (same group choices), or
    ``None`` when the job has no value override (nothing to check)."""
    from hydra import compose
    from omegaconf import OmegaConf

    from scenegrasp.config_types import baseline_overrides

    def plain(node: Any) -> list[str]:  # the strings as typed: "out_dir=${x}" unresolved
        values = OmegaConf.to_container(node, resolve=False)
        assert isinstance(values, list)
        return [str(v) for v in values]

    kept = baseline_overrides(plain(hydra_cfg.overrides.task), hydra_cfg.runtime.choices.keys())
    if not kept:
        return None
    config_name = str(hydra_cfg.job.config_name or cmd.config)  # --config-name may change it
    overrides = (config_name, *plain(hydra_cfg.overrides.hydra), *kept[0])
    if overrides not in state.baselines:
        try:
            state.baselines[overrides] = compose(config_name, list(overrides[1:]))
        except Exception as exc:  # composed once already with more overrides: not expected
            log.debug("no type check: the baseline config does not compose: %s", exc)
            return None
    return state.baselines[overrides]


def check_job_config(cmd: Command, cfg: DictConfig, hydra_cfg: Any, state: _RunState) -> None:
    """Refuse, before the task runs, a job config with a value of the wrong type, an
    interpolation that does not resolve, or an ``out_dir`` that cannot be written."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    from scenegrasp.config import ConfigError
    from scenegrasp.config_types import check_config_types
    from scenegrasp.utils.jobs import check_out_dir

    baseline = _type_baseline(cmd, hydra_cfg, state)
    if baseline is not None:
        found = check_config_types(cfg, baseline, cmd.config)
        found.raise_if_any()
        for key, value in found.coerced:  # trainer.max_epochs=3.0 -> 3
            OmegaConf.update(cfg, key, value, merge=False)
    try:
        OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
    except OmegaConfBaseException as exc:
        key = getattr(exc, "full_key", None) or "?"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(
            f"config key {key} does not resolve: {first}; fix the ${{...}} in {key} (or the "
            "key it points to)"
        ) from None
    out_dir = cfg.get("out_dir") if "out_dir" in cfg else None
    if out_dir is not None and not isinstance(out_dir, DictConfig | list):
        check_out_dir(str(out_dir), "out_dir")


def _job(cmd: Command, task: Callable[[DictConfig], Any], cfg: DictConfig, state: _RunState) -> Any:
    """The body of one Hydra job: config checks, resolved config, the task, bench outputs."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from scenegrasp.utils.bench import BenchRecord, print_table, write_json
    from scenegrasp.utils.io import write_resolved_config

    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    state.jobs += 1
    try:
        check_job_config(cmd, cfg, hydra_cfg, state)
        write_resolved_config(cfg, run_dir / "config.yaml")
        result = task(cfg)
    except ScenegraspError as exc:
        log.error("%s failed: %s", cmd.words, exc)
        state.errors.append(str(exc))
        return None
    state.results.append(result)
    if cmd.bench:
        records = list(result)
        if not all(isinstance(r, BenchRecord) for r in records):
            raise TypeError(f"{cmd.task} must return a list of BenchRecord")
        if hydra_cfg.mode == RunMode.MULTIRUN:
            for r in records:
                r.settings.setdefault("job_num", int(hydra_cfg.job.num))
                r.settings.setdefault("overrides", " ".join(hydra_cfg.overrides.task))
        print_table(records)
        write_json(records, run_dir / "bench.json")
        log.info("benchmark records written to %s", run_dir / "bench.json")
        state.records.extend(records)
    return result
