"""The command line around Hydra: this CLI's own flags, Hydra's flags in order, and the checks before Hydra runs."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from scenegrasp.config import HYDRA_VERSION_BASE, ScenegraspError

if TYPE_CHECKING:
    from scenegrasp.cli import Command


ROOT_ENV = "SCENEGRASP_ROOT"


def _split_cli_flags(cmd: Command, args: list[str]) -> tuple[Path | None, list[str]] | str:
    """Take our own flags (``--json PATH``) out of ``args``; an error message on misuse, and for
    Hydra's ``--experimental-rerun`` (it unpickles a file)."""
    json_path: Path | None = None
    rest: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        if arg.split("=", 1)[0] == "--experimental-rerun":
            return ("--experimental-rerun is refused: it unpickles the run's config.pickle, "
                    "which can run any code; rerun with the run's overrides "
                    "(.hydra/overrides.yaml), or `scenegrasp retest run_dir=<run>`")  # fmt: skip
        if arg == "--json" or arg.startswith("--json="):
            if not cmd.bench:
                return f"--json is only for bench commands, not '{cmd.words}'"
            if arg == "--json":
                if i + 1 >= len(args) or args[i + 1].startswith("-"):
                    return "--json needs a file path: --json PATH"
                value = args[i + 1]
                i += 1
            else:
                value = arg.split("=", 1)[1]
            if not value:
                return "--json needs a file path: --json PATH"
            json_path = Path(value)
        else:
            rest.append(arg)
        i += 1
    return json_path, rest


# Hydra's flags that take a value (the next word), and --info's optional one.
_HYDRA_VALUE_FLAGS = frozenset(
    {"--cfg", "-c", "--package", "-p", "--config-path", "-cp", "--config-name", "-cn",
     "--config-dir", "-cd"}
)  # fmt: skip


_HYDRA_INFO_FLAGS = frozenset({"--info", "-i"})

_HYDRA_INFO_CHOICES = frozenset(
    {"all", "config", "defaults", "defaults-tree", "plugins", "searchpath"}
)


def split_hydra_args(args: Sequence[str]) -> tuple[list[str], list[str]]:
    """``(flags with their values, overrides)`` of Hydra's command line, each in the order given."""
    flags: list[str] = []
    overrides: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        if arg.startswith("-"):
            flags.append(arg)
            name = arg.split("=", 1)[0]
            takes_value = "=" not in arg and name in _HYDRA_VALUE_FLAGS
            optional = "=" not in arg and name in _HYDRA_INFO_FLAGS
            if i + 1 < len(args) and (
                takes_value or (optional and args[i + 1] in _HYDRA_INFO_CHOICES)
            ):
                flags.append(args[i + 1])
                i += 1
        else:
            overrides.append(arg)
        i += 1
    return flags, overrides


def order_hydra_args(args: Sequence[str]) -> list[str]:
    """Flags (with their values) first, then overrides, each in the order given.

    Hydra parses with argparse, which stops taking overrides once a flag came between them
    (``objects=tiny -m seed=0,1`` fails); moving the flags first makes any order work.
    """
    flags, overrides = split_hydra_args(args)
    return [*flags, *overrides]


# Flags with which Hydra prints something and runs no job (nothing to check first).
_HYDRA_NO_RUN_FLAGS = frozenset(
    {"--help", "-h", "--hydra-help", "--cfg", "-c", "--info", "-i", "--shell-completion", "-sc",
     "--version"}
)  # fmt: skip


def _literal_dir(value: Any) -> str | None:
    """The folder part of a path override that Hydra will create: the value itself, or for
    ``/x/y/run_${now:...}`` the folder before the first interpolation; ``None`` if none."""
    if not isinstance(value, str) or not value:
        return None
    if "${" not in value:
        return value
    prefix = value[: value.index("${")]
    folder = prefix if prefix.endswith("/") else os.path.dirname(prefix)
    return folder or None


def _run_folder_problem(overrides: Sequence[str], multirun: bool) -> str | None:
    """Why Hydra could not make the run folder (it is a file, under one, or not writable),
    checked before Hydra makes it (its own error is a traceback); ``None`` if it can."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import ValueType

    from scenegrasp.utils.jobs import check_out_dir

    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
    except Exception:  # Hydra reports a bad override itself
        return None
    values = {o.key_or_group: o.value() for o in parsed
              if o.value_type == ValueType.ELEMENT and not o.is_delete()}  # fmt: skip
    run_key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    root = os.environ.get(ROOT_ENV) or os.getcwd()
    candidates = [(key, values[key]) for key in (run_key, "paths.log_dir", "paths.root_dir")
                  if key in values]  # fmt: skip
    key, value = candidates[0] if candidates else ("paths.log_dir", os.path.join(root, "outputs"))
    folder = _literal_dir(value)
    if folder is None:
        return None
    try:
        check_out_dir(folder, key)
    except ScenegraspError as exc:
        return str(exc)
    return None


def _sweep_type_problems(cmd: Command, conf: Path, overrides: Sequence[str]) -> list[str]:
    """Every value of a ``-m`` sweep's value overrides against the command's baseline config
    (:mod:`scenegrasp.config_types`), before Hydra starts the first job."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from scenegrasp.config_types import baseline_overrides, check_override_values

    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
    except Exception:  # Hydra reports a bad override itself
        return []
    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    problems: list[str] = []
    with initialize_config_dir(config_dir=str(conf), version_base=HYDRA_VERSION_BASE):
        hydra_app = GlobalHydra.instance().hydra
        assert hydra_app is not None
        loader = hydra_app.config_loader
        groups = {o.key_or_group for o in parsed
                  if "." not in o.key_or_group and not o.is_hydra_override()
                  and loader.get_group_options(o.key_or_group)}  # fmt: skip
        for kept in baseline_overrides(overrides, groups) or []:
            try:
                baseline = compose(cmd.config, kept)
            except Exception:  # Hydra reports it when it composes the jobs
                continue
            found = check_override_values(overrides, baseline, groups, cmd.config)
            problems.extend(p for p in found if p not in problems)
    return problems


def _preflight(cmd: Command, conf: Path, hydra_args: Sequence[str]) -> str | None:
    """What must be refused before Hydra starts (a one-line message), or ``None``."""
    flags, overrides = split_hydra_args(hydra_args)
    names = {f.split("=", 1)[0] for f in flags}
    if names & _HYDRA_NO_RUN_FLAGS:
        return None
    multirun = bool(names & {"-m", "--multirun"})
    problem = _run_folder_problem(overrides, multirun)
    if problem:
        return problem
    other_config = names & {"--config-name", "-cn", "--config-path", "-cp", "--config-dir", "-cd"}
    if multirun and not other_config:  # (with another config the jobs' own check still runs)
        problems = _sweep_type_problems(cmd, conf, overrides)
        if problems:
            return "; ".join(problems)
    return None


def _json_path_problem(path: Path) -> str | None:
    """Why ``--json PATH`` could not be written at the end (checked before any job runs)."""
    from scenegrasp.utils.jobs import check_out_dir

    if path.is_dir():
        return f"--json {path} is a folder: give a file path, e.g. --json {path / 'bench.json'}"
    try:
        check_out_dir(path.parent, what=f"--json {path}: its folder {path.parent}")
    except ScenegraspError as exc:
        return str(exc)
    return None
