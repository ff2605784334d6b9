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
import logging
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

import scenegrasp
from scenegrasp.cli.hydra_args import (
    ROOT_ENV,
    _json_path_problem,
    _preflight,
    _split_cli_flags,
    order_hydra_args,
)
from scenegrasp.cli.hydra_job import _job, _load_task, _PipeGuard, _RunState, _silence_stdout
from scenegrasp.config import HYDRA_VERSION_BASE, ScenegraspError, config_dir

log = logging.getLogger("scenegrasp")


PROG = "scenegrasp"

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
            "scenegrasp.tasks.generate_scenes:run_generate_scenes",
            "synthetic RGB-D table-top scenes in the NOCS layout, with scene grasps"),
    Command("embed", "objects", "embed_objects", "scenegrasp.tasks.embed_objects:run_embed_objects",
            "stage-1 embeddings of a root's obj_models (the stage-2 embedding targets)"),
    Command("eval", None, "eval", "scenegrasp.tasks.eval:run_eval",
            "score predictions on a NOCS-layout split: the paper's tables and plots"),
    Command("bench", "eval", "bench_eval", "scenegrasp.tasks.bench_eval:run_bench_eval",
            "time the pose mAP and the analytic grasp check", bench=True),
    Command("bench", "labeller", "bench_labeller", "scenegrasp.tasks.labels:run_bench_labeller",
            "time the dense grasp labeller on one object per category", bench=True),
    Command("bench", "repair", "bench_repair", "scenegrasp.tasks.bench_repair:run_bench_repair",
            "repair broken copies of the procedural objects and compare them with the originals",
            bench=True),
    Command("figure", "scales", "figure_scales", "scenegrasp.tasks.figure_scales:run_figure_scales",
            "a trained stage-1 model's decoding of one object at several scales (Fig. 4)"),
    Command("bench", "decoder", "bench_decoder",
            "scenegrasp.tasks.bench_decoder:run_bench_decoder",
            "time decoding K objects in one batch", bench=True),
    Command("bench", "scenes", "bench_scenes", "scenegrasp.tasks.bench_scenes:run_bench_scenes",
            "fully labelled scene frames per second of the generator", bench=True),
    Command("check", "labels", "check_labels", "scenegrasp.tasks.labels:run_check_labels",
            "physics check (pybullet) of an object set's grasp labels, per category"),
    Command("train", "shapegrasp", "train_shapegrasp",
            "scenegrasp.training.train:train_shapegrasp",
            "train the stage-1 shape-grasp auto-encoder"),
    Command("train", "scenegrasp", "train_scenegrasp",
            "scenegrasp.training.train_scene:train_scenegrasp",
            "train the stage-2 scene network (SceneGrasp-Net)"),
    Command("retest", None, "retest", "scenegrasp.training.retest:run_retest",
            "re-evaluate a finished training run from its saved config and a checkpoint"),
    Command("predict", None, "predict", "scenegrasp.tasks.predict:run_predict",
            "the trained model on one RGB-D image: poses, shapes, grasps, overlay, 3D scene"),
    Command("pipeline", None, "pipeline", "scenegrasp.tasks.pipeline:run_pipeline",
            "the whole pipeline on the default data: data, both stages, tables, a prediction"),
    Command("export", None, "export", "scenegrasp.tasks.export:run_export",
            "the trained predictor as ONNX graphs (checked against torch) for onnxruntime"),
    Command("bench", "predict", "bench_predict", "scenegrasp.tasks.bench_predict:run_bench_predict",
            "end-to-end predictor frames per second per preset, size, backend and K", bench=True),
)  # fmt: skip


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
