"""The ``scenegrasp`` command: ``scenegrasp <group> <name> [--json PATH] [Hydra overrides...]``.

Every command is a row of :data:`COMMANDS`: ``(group, name)`` -> a primary config in ``conf/``
and a task function ``run(cfg: DictConfig)``, named as ``"module:function"`` so that it is only
imported when that command runs. Adding a command (``scenegrasp train shapegrasp``) is one row.

Each command runs through ``hydra.main`` with the rest of the command line, so everything Hydra
offers works the same for every command: ``key=value`` / ``group=option`` / ``+new=value``
overrides, ``-m`` sweeps, ``--cfg job`` (print the config, run nothing), ``--help`` (config
groups and defaults), ``hydra/launcher=...``. Every job writes, into its run folder (see
``conf/hydra/default.yaml``), Hydra's ``.hydra/``, a log and ``config.yaml``: the resolved
config. Commands with ``bench=True`` return :class:`~scenegrasp.utils.bench.BenchRecord` lists:
the table is printed, ``bench.json`` written to the run folder and ``--json PATH`` (a flag of
this CLI, not a Hydra override) collects the records of all jobs into one file.

Before a task runs, each job's config is checked: a value of the wrong type for its key
(``trainer.max_epochs=abc``, see :mod:`scenegrasp.config_types`; for a ``-m`` sweep every value
of the sweep, before the first job), an interpolation that does not resolve, and an ``out_dir``
(or, before Hydra makes it, the run folder; or ``--json PATH``'s folder) that is a file, sits
under one or cannot be written (:func:`scenegrasp.utils.jobs.check_out_dir`) are refused with
one line naming the key.

Exit status: 0 on success; 1 when a task fails (a :class:`~scenegrasp.config.ScenegraspError`
is printed as one message, other exceptions with Hydra's shortened traceback) or a config does
not compose (Hydra's message names the key) or is refused by the checks above; 2 for an unknown
command or bad CLI flags; 130 on Ctrl-C; 141 when stdout is closed early
(``scenegrasp --help | head``: the rest is dropped, quietly).
"""

from __future__ import annotations

import difflib
import importlib
import logging
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

import scenegrasp
from scenegrasp.config import HYDRA_VERSION_BASE, ScenegraspError, config_dir

log = logging.getLogger("scenegrasp")

PROG = "scenegrasp"
ROOT_ENV = "SCENEGRASP_ROOT"
#: exit status when stdout was closed early (128 + SIGPIPE, what a shell shows for a killed
#: writer of a pipe)
EXIT_BROKEN_PIPE = 141


@dataclass(frozen=True)
class Command:
    """One CLI command.

    Attributes:
        group: first word (``generate``, ``bench``, later ``train``, ``eval``, ...).
        name: second word, or ``None`` for a group that is a single command
            (``scenegrasp predict key=value``); a group is either one unnamed or several named.
        config: the primary config, ``conf/<config>.yaml``.
        task: ``"package.module:function"``, a function ``(cfg: DictConfig) -> Any``.
        help: one line for the command listing.
        bench: the task returns a list of ``BenchRecord`` (table, ``bench.json``, ``--json``).
    """

    group: str
    name: str | None
    config: str
    task: str
    help: str
    bench: bool = False

    @property
    def words(self) -> str:
        return f"{self.group} {self.name}" if self.name else self.group


COMMANDS: tuple[Command, ...] = (
    Command("generate", "objects", "generate_objects",
            "scenegrasp.tasks.generate_objects:generate_object_set",
            "procedural objects of the six NOCS categories with dense grasp labels"),
    Command("generate", "scenes", "generate_scenes",
            "scenegrasp.scenes.generate:run_generate_scenes",
            "synthetic RGB-D table-top scenes in the NOCS layout, with scene grasps"),
    Command("embed", "objects", "embed_objects", "scenegrasp.models.embed_objects:run_embed_objects",
            "stage-1 embeddings of a root's obj_models (the stage-2 embedding targets)"),
    Command("eval", None, "eval", "scenegrasp.tasks.eval:run_eval",
            "score predictions on a NOCS-layout split: the paper's tables and plots"),
    Command("bench", "eval", "bench_eval", "scenegrasp.evaluation.bench:run_bench_eval",
            "time the pose mAP and the analytic grasp check", bench=True),
    Command("bench", "labeller", "bench_labeller", "scenegrasp.grasps.tasks:run_bench_labeller",
            "time the dense grasp labeller on one object per category", bench=True),
    Command("bench", "repair", "bench_repair", "scenegrasp.tasks.bench_repair:run_bench_repair",
            "repair broken copies of the procedural objects and compare them with the originals",
            bench=True),
    Command("figure", "scales", "figure_scales", "scenegrasp.vis.scale_figure:run_figure_scales",
            "a trained stage-1 model's decoding of one object at several scales (Fig. 4)"),
    Command("bench", "decoder", "bench_decoder",
            "scenegrasp.models.bench_decoder:run_bench_decoder",
            "time decoding K objects in one batch", bench=True),
    Command("bench", "scenes", "bench_scenes", "scenegrasp.scenes.bench:run_bench_scenes",
            "fully labelled scene frames per second of the generator", bench=True),
    Command("check", "labels", "check_labels", "scenegrasp.grasps.tasks:run_check_labels",
            "physics check (pybullet) of an object set's grasp labels, per category"),
    Command("train", "shapegrasp", "train_shapegrasp",
            "scenegrasp.training.train:train_shapegrasp",
            "train the stage-1 shape-grasp auto-encoder"),
    Command("train", "scenegrasp", "train_scenegrasp",
            "scenegrasp.training.train_scene:train_scenegrasp",
            "train the stage-2 scene network (SceneGrasp-Net)"),
    Command("retest", None, "retest", "scenegrasp.training.retest:run_retest",
            "re-evaluate a finished training run from its saved config and a checkpoint"),
    Command("predict", None, "predict", "scenegrasp.inference.predict_task:run_predict",
            "the trained model on one RGB-D image: poses, shapes, grasps, overlay, 3D scene"),
    Command("pipeline", None, "pipeline", "scenegrasp.pipeline:run_pipeline",
            "the whole pipeline on the default data: data, both stages, tables, a prediction"),
    Command("export", None, "export", "scenegrasp.inference.export_task:run_export",
            "the trained predictor as ONNX graphs (checked against torch) for onnxruntime"),
    Command("bench", "predict", "bench_predict", "scenegrasp.inference.bench_predict:run_bench_predict",
            "end-to-end predictor frames per second per preset, size, backend and K", bench=True),
)  # fmt: skip


# --------------------------------------------------------------------------------------------
# Usage
# --------------------------------------------------------------------------------------------


def _groups() -> dict[str, list[Command]]:
    groups: dict[str, list[Command]] = {}
    for cmd in COMMANDS:
        groups.setdefault(cmd.group, []).append(cmd)
    return groups


def _check_registry() -> None:
    seen = set()
    for group, cmds in _groups().items():
        if any(c.name is None for c in cmds) and len(cmds) > 1:
            raise RuntimeError(f"command group {group!r} mixes an unnamed command with named ones")
        for c in cmds:
            if (c.group, c.name) in seen:
                raise RuntimeError(f"command {c.words!r} is registered twice")
            seen.add((c.group, c.name))


def _listing(cmds: Sequence[Command]) -> str:
    width = max(len(c.words) for c in cmds)
    return "\n".join(f"  {c.words:<{width}}  {c.help}" for c in cmds)


def usage() -> str:
    """The top-level help text: every command, the override syntax and where configs live."""
    try:
        where = str(config_dir())
    except ScenegraspError as exc:
        where = f"(not found: {exc})"
    return f"""usage: {PROG} <group> <name> [--json PATH] [key=value ...] [group=option ...]
       [-m/--multirun] [--cfg job] [--help]

commands:
{_listing(COMMANDS)}

options after a command:
  key=value, group=option   Hydra overrides, e.g. objects=tiny workers=2 objects.instances.train=4
  -m, --multirun            sweep: labeller.n_points=512,2048 runs one job per value
  --cfg job [--resolve]     print the composed config and run nothing
  --help / --hydra-help     the command's config groups and defaults / Hydra's own options
  --json PATH               bench commands: also write the records as JSON to PATH

Runs write to outputs/<task>/runs/<time>/ (.hydra/, a log, config.yaml resolved).
configs: {where}
version: {scenegrasp.__version__}"""


def group_usage(group: str) -> str:
    """Help for one group: its commands."""
    cmds = _groups()[group]
    return (
        f"usage: {PROG} {group} <name> [--json PATH] [overrides ...]\n\n"
        f"{group} commands:\n{_listing(cmds)}\n\n"
        f"'{PROG} {group} <name> --help' shows a command's config; '{PROG} --help' all commands."
    )


def _unknown(word: str, valid: Sequence[str], what: str, help_text: str) -> int:
    close = difflib.get_close_matches(word, valid, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    print(f"{PROG}: unknown {what} {word!r}{hint}\n\n{help_text}", file=sys.stderr)
    return 2


# --------------------------------------------------------------------------------------------
# Running a command through Hydra
# --------------------------------------------------------------------------------------------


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


def run_command(cmd: Command, hydra_args: Sequence[str], json_path: Path | None = None) -> int:
    """Run ``cmd`` through ``hydra.main`` with ``hydra_args``; returns the exit status."""
    import hydra
    from hydra.core.global_hydra import GlobalHydra

    try:
        conf = config_dir()
    except ScenegraspError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 1
    if not (conf / f"{cmd.config}.yaml").is_file():
        print(f"{PROG}: config {cmd.config}.yaml not found in {conf}", file=sys.stderr)
        return 1
    try:
        task = _load_task(cmd.task)
    except (ImportError, AttributeError) as exc:
        print(f"{PROG} {cmd.words}: cannot load its task {cmd.task}: {exc}", file=sys.stderr)
        return 1
    problem = _preflight(cmd, conf, hydra_args)
    if problem:
        print(f"{PROG} {cmd.words}: {problem}", file=sys.stderr)
        return 1
    state = _RunState()

    @hydra.main(config_path=str(conf), config_name=cmd.config, version_base=HYDRA_VERSION_BASE)
    def entry(cfg: DictConfig) -> Any:
        return _job(cmd, task, cfg, state)

    if "--help" in hydra_args or "-h" in hydra_args:
        print(f"{PROG} {cmd.words}: {cmd.help}\n")
    if GlobalHydra.instance().is_initialized():  # e.g. after hydra.compose in a notebook
        GlobalHydra.instance().clear()
    saved_argv = sys.argv
    saved_root = os.environ.get(ROOT_ENV)
    sys.argv = [f"{PROG} {cmd.words}", *order_hydra_args(hydra_args)]
    if not saved_root:  # conf/paths: data/ and outputs/ under the folder we run from
        os.environ[ROOT_ENV] = os.getcwd()
    code = 0
    try:
        entry()
    except SystemExit as exc:  # Hydra exits 1 on config errors (after printing them), 0 on --help
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = saved_argv
        if not saved_root:
            os.environ.pop(ROOT_ENV, None)
        sys.stdout.flush()
    if code:
        return code
    if state.errors:
        return 1
    if json_path is not None:
        if state.records:
            from scenegrasp.utils.bench import write_json

            write_json(state.records, json_path)
            print(f"{PROG}: wrote {len(state.records)} records to {json_path}", file=sys.stderr)
        elif state.jobs:
            print(
                f"{PROG}: no records came back to this process (an out-of-process launcher?); "
                "each job's bench.json is in its run folder",
                file=sys.stderr,
            )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``scenegrasp`` console script; returns the exit status.

    A stdout closed early (``scenegrasp --help | head``) ends the command quietly with
    :data:`EXIT_BROKEN_PIPE`: what was left to print goes to /dev/null, no traceback.
    """
    saved = sys.stdout
    guard = _PipeGuard(saved) if saved is not None else None
    if guard is not None:
        sys.stdout = guard
    try:
        code = _main(argv)
        if guard is not None:
            guard.flush()  # a closed pipe shows here, not in the flush at exit
    except BrokenPipeError:  # written past the guard (sys.stdout.buffer, sys.__stdout__)
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    finally:
        if sys.stdout is guard:
            sys.stdout = saved
    return EXIT_BROKEN_PIPE if guard is not None and guard.broken else code


def _main(argv: Sequence[str] | None) -> int:
    _check_registry()
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:
        print(usage(), file=sys.stderr)
        return 2
    if args[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if args[0] in ("-V", "--version"):
        print(f"{PROG} {scenegrasp.__version__}")
        return 0
    groups = _groups()
    group, rest = args[0], args[1:]
    if group not in groups:
        if group.startswith("-") or "=" in group:
            print(f"{PROG}: a command comes first, got {group!r}\n\n{usage()}", file=sys.stderr)
            return 2
        return _unknown(group, list(groups), "command", usage())
    cmds = groups[group]
    if cmds[0].name is None:
        cmd = cmds[0]
    else:
        if not rest or rest[0] in ("-h", "--help"):
            print(group_usage(group), file=sys.stdout if rest else sys.stderr)
            return 0 if rest else 2
        names = [c.name for c in cmds if c.name]
        if rest[0] not in names:
            return _unknown(rest[0], names, f"'{group}' command", group_usage(group))
        cmd = next(c for c in cmds if c.name == rest[0])
        rest = rest[1:]
    split = _split_cli_flags(cmd, rest)
    if isinstance(split, str):
        print(f"{PROG} {cmd.words}: {split}", file=sys.stderr)
        return 2
    json_path, hydra_args = split
    if json_path is not None:
        problem = _json_path_problem(json_path)
        if problem:
            print(f"{PROG} {cmd.words}: {problem}", file=sys.stderr)
            return 2
    try:
        return run_command(cmd, hydra_args, json_path)
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
