"""Ablations of the paper's design choices, CPU-sized: one sweep per stage, one Markdown table.

    python experiments/ablations.py                      # everything (about 4.7 h on 2 cores)
    python experiments/ablations.py --stage 1            # stage 1 only (about 3.6 h)
    python experiments/ablations.py --stage 2 --only baseline,rotation_6d
    python experiments/ablations.py --dry-run            # print the commands, run nothing
    python experiments/ablations.py --table-only --runs-dir outputs/ablations/<stamp>
    python experiments/ablations.py --tiny --objects-root <tiny set> --scenes-root <tiny scenes>
    python experiments/ablations.py --size small --stage 1 --seeds 0,1,2 --only baseline,no_gate

Every ablation is a config delta in ``conf/experiment/ablation/`` on top of a base experiment;
each stage is ONE Hydra sweep over ``experiment/ablation=<names>`` (``scenegrasp train <stage>
-m ...``, in this process, the basic launcher; ``--set hydra/launcher=parallel`` runs two jobs
at a time). Stage 2 adds the REAL fine-tune: the baseline's best checkpoint fine-tuned
(``experiment/ablation=finetune init_from=<it>``) on ``--real-root`` (a NOCS root: Real/train,
validated on Real/test) or, without one, on the same synthetic root as a stand-in; both
checkpoints are then re-tested on the same split (``scenegrasp.training.retest``).

CPU budget (2 cores; stage 1 measured at ~5.5 min per epoch of stage1_cpu, stage 2 at 3.1-3.3 s
per batch of 8 at 640x480 for scene_net=fast and ~4x that for scene_net=paper,
experiments/results/scene_net_cost.json):

* stage 1: ``experiment=stage1_cpu trainer.max_epochs=4`` (capped at 30 min): ~24 min per job
  (4 epochs of 225 steps, the Chamfer gate opens in epoch 2-3), 9 jobs: ~3.6 h;
* stage 2: ``experiment=stage2_cpu data.max_frames=240 trainer.max_epochs=4``: ~10 min per job
  with scene_net=fast (baseline, rotation_6d), ~40 min with scene_net=paper (capped at 60 min),
  the fine-tune 2 epochs ~5 min, two re-tests ~1 min each: ~70 min.

Sizes (``--size``): ``cpu`` above; ``small`` (experiments/ablations_small.sh, experiments/README.md's
table) trains stage 1 with the pipeline's network (N = 512) on the default object set for 3
epochs of its 225 steps (~8 min a run; at most 250 steps an epoch on a larger set) and stage 2
on the pipeline's demo scenes for 6 epochs; ``tiny`` (``--tiny``) uses experiment=stage1_tiny /
stage2_tiny for one epoch each (seconds per job): the test of this script. ``--seeds 0,1,2``
runs every selected ablation once per seed (folders ``<name>/seed<k>/``); the table then gives
the mean ± sample std over the seeds.

Run folders go to ``--runs-dir`` (default ``outputs/ablations/<time>/``),
one per ablation (and seed): ``stage1/<name>/``, ``stage2/<name>/``, ``stage2_finetune/``,
``stage2_retest/{baseline,finetune}/``. Running the script again with the same ``--runs-dir``
resumes every unfinished job from its last checkpoint (finished ones return at once). The table (``--out``, default ``experiments/results/ablations/``) is
``ablations.md``; ``ablations.json`` has every run with all its test metrics,
``ablations_summary.json`` the mean and std per ablation (``ablations``) and the differences from
the baseline paired by seed (``paired``, also a second table).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from scenegrasp import cli
from scenegrasp.config import compose_config, config_dir
from scenegrasp.utils.io import read_json, write_json_atomic, write_text_atomic
from scenegrasp.utils.markdown import markdown_table


@dataclass(frozen=True)
class Stage:
    """One stage's sweep: its command, ablations, base overrides per size and table columns."""

    number: int
    command: str
    ablations: tuple[str, ...]
    sizes: Mapping[str, tuple[str, ...]]  # size name -> the base overrides of every job
    columns: tuple[tuple[str, str], ...]  # (metric key, column title)


SIZES = ("tiny", "small", "cpu")
STAGE1 = Stage(
    1, "shapegrasp",
    ("baseline", "no_scale_input", "no_gate", "theta_chamfer_low", "theta_chamfer_high",
     "loss_grasp_x10", "loss_6dof_1", "top_k_all", "top_k_small"),
    {
        "cpu": ("experiment=stage1_cpu", "trainer.max_epochs=4", "trainer.max_time=00:00:30:00",
                "scale_figure.enabled=false"),
        # the pipeline's network (N = 512) on the default object set: 3 epochs (225 steps each on
        # its 3600 training items; at most 250 on a larger set)
        "small": ("experiment=pipeline_stage1", "data.root=${paths.data_dir}/generated/objects/default",
                  "trainer.max_epochs=3", "+trainer.limit_train_batches=250",
                  "model.scheduler.step_size=300", "trainer.max_time=00:00:20:00",
                  "scale_figure.enabled=false"),
        "tiny": ("experiment=stage1_tiny", "trainer=cpu", "trainer.max_epochs=1",
                 "scale_figure.enabled=false"),
    },
    (("test/chamfer_cm", "Chamfer (cm)"), ("test/gs_ap", "gs AP"), ("test/gs_acc", "gs acc"),
     ("test/width_acc", "width acc"), ("test/approach_err_deg", "approach err (deg)")),
)  # fmt: skip
STAGE2 = Stage(
    2, "scenegrasp",
    ("baseline", "backbone_paper", "rotation_6d"),
    {
        "cpu": ("experiment=stage2_cpu", "data.max_frames=240", "trainer.max_epochs=4",
                "trainer.max_time=00:01:00:00"),
        # the pipeline's demo scenes (320x256, 180 training frames): 6 epochs of 23 steps
        "small": ("experiment=pipeline_stage2", "trainer.max_epochs=6",
                  "trainer.max_time=00:00:12:00"),
        "tiny": ("experiment=stage2_tiny", "trainer=cpu", "trainer.max_epochs=1"),
    },
    (("test/loss", "loss"), ("test/loss_pose", "pose loss"),
     ("test/loss_embedding", "embedding loss"), ("test/iou50", "IoU50"),
     ("test/10deg10cm", "10deg10cm")),
)  # fmt: skip
STAGES = {1: STAGE1, 2: STAGE2}
FINETUNE_EPOCHS = {"cpu": 2, "small": 2, "tiny": 1}


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------


def _sweep_args(stage: Stage, size: str, names: Sequence[str], extra: Sequence[str],
                sweep_dir: Path, seeds: Sequence[int] = ()) -> list[str]:  # fmt: skip
    # one folder per ablation name (and seed), not per job number: a rerun with another --only
    # or --seeds selection resumes each run from its own checkpoints, never from another's
    subdir = "${hydra.runtime.choices.experiment/ablation}"
    seed = []
    if seeds:
        subdir += "/seed${seed}"
        seed = ["seed=" + ",".join(str(s) for s in seeds)]
    # the seed axis first: Hydra's basic sweeper nests the later axes inside the earlier ones,
    # so every ablation runs for one seed before any runs for the next (a cut-off sweep stays
    # a balanced comparison)
    return ["train", stage.command, "-m", *stage.sizes[size], *extra, *seed,
            "experiment/ablation=" + ",".join(names), f"hydra.sweep.dir={sweep_dir}",
            f"hydra.sweep.subdir={subdir}"]  # fmt: skip


def _data_root(root: str | None) -> list[str]:
    return [f"data.root={Path(root).resolve()}"] if root else []


def _real_data(real_root: str | None, for_test: bool) -> list[str]:
    """Overrides that point stage-2 data at a NOCS root's REAL splits (nothing without one)."""
    if not real_root:
        return []
    root = Path(real_root).resolve()
    common = [f"data.root={root}", "data.flavour=real", "data.target.unposed=ignore",
              f"data.embeddings_path={root / 'embeddings.npz'}"]  # fmt: skip
    if for_test:
        return [*common, "data.test_split=Real/test"]
    return [*common, "data.train_split=Real/train", "data.val_split=Real/test",
            "data.test_split=null"]  # fmt: skip


def _run(argv: list[str], dry_run: bool) -> int:
    print("$ scenegrasp " + " ".join(argv), flush=True)
    return 0 if dry_run else cli.main(argv)


def run_finetune(
    args: argparse.Namespace, size: str, extra: Sequence[str], runs: Path
) -> tuple[int, list[str]]:
    """Fine-tune the stage-2 baseline's best checkpoint, then re-test both on the same split.

    Returns the exit status and the commands (as a person would type them).
    """
    from scenegrasp.training.retest import run_retest

    seeds = _job_dirs(runs / "stage2").get("baseline", {})
    # with --seeds the fine-tune starts from the baseline of the first seed
    baseline = seeds[min(seeds, key=lambda s: s or 0)] if seeds else runs / "stage2" / "baseline"
    summary = baseline / "metrics.json"
    if not args.dry_run and not summary.is_file():
        print("fine-tune skipped: the stage-2 baseline did not finish", file=sys.stderr)
        return 1, []
    best = baseline / read_json(summary)["best_checkpoint"] if summary.is_file() else "<best>"
    ft_dir = runs / "stage2_finetune"
    argv = ["train", "scenegrasp", *STAGE2.sizes[size], *extra, "experiment/ablation=finetune",
            f"init_from={best}", f"trainer.max_epochs={FINETUNE_EPOCHS[size]}",
            *_real_data(args.real_root, for_test=False), f"hydra.run.dir={ft_dir}"]  # fmt: skip
    test_data = _list(_real_data(args.real_root, for_test=True))
    retests = [(run_dir, runs / "stage2_retest" / name)
               for name, run_dir in (("baseline", baseline), ("finetune", ft_dir))]  # fmt: skip
    retest_lines = [f'python -m scenegrasp.training.retest run_dir={run_dir} '
                    f'"overrides={test_data}" hydra.run.dir={out}' for run_dir, out in retests]  # fmt: skip
    commands = ["scenegrasp " + " ".join(argv), *retest_lines]
    if _run(argv, args.dry_run) != 0 or args.dry_run:
        return (0 if args.dry_run else 1), commands
    for (run_dir, out), line in zip(retests, retest_lines):
        print(f"$ {line}", flush=True)
        cfg = compose_config("retest", [f"run_dir={run_dir}", f"overrides={test_data}"],
                             output_dir=out)  # fmt: skip
        run_retest(cfg)
    return 0, commands


def _list(items: Sequence[str]) -> str:
    """A Hydra list override value of ``key=value`` strings (quoted: ``=`` is grammar)."""
    return "[" + ",".join(f"'{i}'" for i in items) + "]"


# --------------------------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------------------------


def _job_dirs(sweep_dir: Path) -> dict[str, dict[int | None, Path]]:
    """Ablation name -> seed (None: not swept) -> job folder, from each job's overrides.yaml."""
    jobs: dict[str, dict[int | None, Path]] = {}
    if not sweep_dir.is_dir():
        return jobs
    for overrides in sorted(sweep_dir.glob("**/.hydra/overrides.yaml")):
        values = dict(str(item).partition("=")[::2] for item in OmegaConf.load(overrides))
        name = values.get("experiment/ablation")
        if name is not None:
            seed = int(values["seed"]) if "seed" in values else None
            jobs.setdefault(name, {})[seed] = overrides.parent.parent
    return jobs


def describe(name: str) -> str:
    """What an ablation changes, from its config file: ``loss.gate=False``, ``scene_net=paper``."""
    path = config_dir() / "experiment" / "ablation" / f"{name}.yaml"
    node = OmegaConf.load(path) if path.is_file() else None
    if node is None or not OmegaConf.to_container(node):
        return "-"
    data = OmegaConf.to_container(node, resolve=False)
    assert isinstance(data, dict)
    changes = []
    for entry in data.pop("defaults", []) or []:
        for key, value in entry.items() if isinstance(entry, dict) else []:
            changes.append(f"{key.replace('override /', '')}={value}")

    def flat(value: Any, prefix: str) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                flat(v, f"{prefix}{k}.")
        else:
            changes.append(f"{prefix[:-1]}={'<checkpoint>' if value == '???' else value}")

    flat(data, "")
    return ", ".join(f"`{c}`" for c in changes)


def _minutes(job: Path) -> float | None:
    start, end = job / ".hydra" / "config.yaml", job / "metrics.json"
    if not (start.is_file() and end.is_file()):
        return None
    return round((end.stat().st_mtime - start.stat().st_mtime) / 60.0, 1)


def _row(stage: int, name: str, change: str, job: Path | None, test: Mapping[str, Any] | None,
         summary: Mapping[str, Any] | None, seed: int | None = None) -> dict[str, Any]:  # fmt: skip
    return {
        "stage": stage,
        "ablation": name,
        "seed": seed,
        "change": change,
        "run_dir": str(job) if job else None,
        "status": "done" if test is not None else "failed or missing",
        "global_step": (summary or {}).get("global_step"),
        "minutes": _minutes(job) if job else None,
        "test": dict(test or {}),
    }


def collect_rows(runs: Path, stages: Sequence[int]) -> list[dict[str, Any]]:
    """One row per ablation job (and the two re-tested fine-tune rows) of ``runs``."""
    rows = []
    for number in stages:
        stage = STAGES[number]
        jobs = _job_dirs(runs / f"stage{number}")
        for name in stage.ablations:
            for seed, job in sorted(jobs.get(name, {}).items(), key=lambda kv: kv[0] or 0):
                metrics = job / "metrics.json"
                summary = read_json(metrics) if metrics.is_file() else None
                rows.append(_row(number, name, describe(name), job,
                                 (summary or {}).get("test") if summary else None, summary,
                                 seed))  # fmt: skip
        retest = runs / "stage2_retest"
        if number == 2 and retest.is_dir():
            for name in ("baseline", "finetune"):
                metrics = retest / name / "metrics.json"
                result = read_json(metrics) if metrics.is_file() else None
                label = f"{'no fine-tune' if name == 'baseline' else 'fine-tuned'} (re-tested)"
                tuned = runs / "stage2_finetune"
                summary = read_json(tuned / "metrics.json") if name == "finetune" and (
                    tuned / "metrics.json").is_file() else None  # fmt: skip
                row = _row(2, label, describe("finetune") if name == "finetune" else "-",
                           tuned if name == "finetune" else None, (result or {}).get("test"),
                           summary)  # fmt: skip
                row["run_dir"] = str(retest / name)
                rows.append(row)
    return rows


def summarize(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One entry per (stage, ablation), in row order: its seeds, and the mean and sample
    standard deviation (ddof 1; None for one run) of every test metric over its finished runs."""
    groups: dict[tuple[int, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((int(r["stage"]), str(r["ablation"])), []).append(r)
    out = []
    for (stage, name), runs in groups.items():
        done = [r for r in runs if r["status"] == "done"]
        keys = sorted({k for r in done for k in r["test"]})
        mean, std = {}, {}
        for k in keys:
            values = [float(r["test"][k]) for r in done if r["test"].get(k) is not None]
            if not values:
                continue
            mean[k] = statistics.fmean(values)
            std[k] = statistics.stdev(values) if len(values) > 1 else None
        steps = [r["global_step"] for r in done if r["global_step"] is not None]
        minutes = [r["minutes"] for r in done if r["minutes"] is not None]
        out.append({
            "stage": stage, "ablation": name, "change": runs[0]["change"],
            "seeds": [r["seed"] for r in done], "runs": len(runs), "done": len(done),
            "global_step": max(steps) if steps else None,
            "minutes": round(statistics.fmean(minutes), 1) if minutes else None,
            "mean": mean, "std": std,
        })  # fmt: skip
    return out


def paired_differences(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per ablation with at least two seeds in common with its stage's baseline: the mean and
    sample std over those seeds of ``ablation - baseline`` for every test metric both have.

    Pairing by seed removes what the seed changes in both runs alike (data order, most of the
    initialisation), so a difference is judged against its own spread, not the runs' spread.
    """
    done = [r for r in rows if r["status"] == "done" and r["seed"] is not None]
    base = {(int(r["stage"]), r["seed"]): r for r in done if r["ablation"] == "baseline"}
    by_name: dict[tuple[int, str], list[Mapping[str, Any]]] = {}
    for r in done:
        if r["ablation"] != "baseline" and (int(r["stage"]), r["seed"]) in base:
            by_name.setdefault((int(r["stage"]), str(r["ablation"])), []).append(r)
    out = []
    for (stage, name), runs in by_name.items():
        if len(runs) < 2:
            continue
        pairs = [(r["test"], base[(stage, r["seed"])]["test"]) for r in runs]
        mean, std = {}, {}
        for k in sorted(set.intersection(*(set(a) & set(b) for a, b in pairs))):
            diffs = [float(a[k]) - float(b[k]) for a, b in pairs
                     if a[k] is not None and b[k] is not None]  # fmt: skip
            if len(diffs) >= 2:
                mean[k], std[k] = statistics.fmean(diffs), statistics.stdev(diffs)
        out.append({"stage": stage, "ablation": name, "seeds": [r["seed"] for r in runs],
                    "mean": mean, "std": std})  # fmt: skip
    return out


def _paired_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The Markdown of :func:`paired_differences` ('' when there is none)."""
    pairs = paired_differences(rows)
    if not pairs:
        return ""
    metric_cols = _metric_columns(pairs)
    table_rows = [[p["stage"], p["ablation"], ",".join(str(s) for s in p["seeds"]),
                   *_metric_cells(p, metric_cols, _signed)] for p in pairs]  # fmt: skip
    columns = ["stage", "ablation", "seeds", *[t for _, t in metric_cols]]
    return (
        "\n\nDifferences from the baseline, paired by seed (ablation - baseline, mean ± "
        "sample std over the seeds both ran):\n\n" + markdown_table(columns, table_rows)
    )


def _metric_columns(entries: Sequence[Mapping[str, Any]]) -> list[tuple[str, str]]:
    """(metric key, ``S<stage> <title>``) of every stage's table column some entry has a mean of."""
    columns: list[tuple[str, str]] = []
    for number in sorted({e["stage"] for e in entries}):
        present = {k for e in entries if e["stage"] == number for k in e["mean"]}
        columns += [(k, f"S{number} {t}") for k, t in STAGES[number].columns if k in present]
    return columns


def _metric_cells(entry: Mapping[str, Any], columns: Sequence[tuple[str, str]],
                  cell: Callable[[Any, Any], Any]) -> list[Any]:  # fmt: skip
    """``cell(mean, std)`` for the columns of the entry's own stage, None for the others'."""
    own = {k for k, _ in STAGES[entry["stage"]].columns}
    return [cell(entry["mean"].get(k), entry["std"].get(k)) if k in own else None
            for k, _ in columns]  # fmt: skip


def _signed(mean: float | None, std: float | None) -> str | None:
    return None if mean is None or std is None else f"{mean:+.3g} ± {std:.2g}"


def _cell(mean: float | None, std: float | None) -> str | float | None:
    if mean is None or std is None:
        return mean
    return f"{mean:.4g} ± {std:.2g}"


def render(rows: Sequence[Mapping[str, Any]], header: str) -> str:
    """The Markdown document: a header and ONE comparison table, a line per ablation (the
    mean ± sample std over its seeds where it has several)."""
    groups = summarize(rows)
    metric_cols = _metric_columns(groups)
    columns = ["stage", "ablation", "change", "runs", "steps", "min", *[t for _, t in metric_cols]]
    table_rows = []
    for g in groups:
        values = _metric_cells(g, metric_cols, _cell)
        name = g["ablation"]
        if g["done"] < g["runs"]:
            name += f" ({g['runs'] - g['done']} failed or missing)"
        runs = str(g["done"]) if g["seeds"] in ([], [None]) else (
            f"{g['done']} (seeds {','.join(str(s) for s in g['seeds'])})")  # fmt: skip
        table_rows.append([g["stage"], name, g["change"], runs, g["global_step"], g["minutes"],
                           *values])  # fmt: skip
    return header + "\n" + markdown_table(columns, table_rows) + _paired_table(rows)


def _recorded_overrides(runs: Path) -> list[str]:
    """``<job>: <overrides>`` of every job under ``runs`` (Hydra's ``.hydra/overrides.yaml``)."""
    lines = []
    for path in sorted(runs.glob("stage*/**/.hydra/overrides.yaml")):
        overrides = OmegaConf.to_container(OmegaConf.load(path))
        job = path.parent.parent.relative_to(runs)
        lines.append(f"{job.as_posix()}: " + " ".join(str(o) for o in overrides))
    return lines


def _header(args: argparse.Namespace, size: str, runs: Path, commands: Sequence[str]) -> str:
    lines = [
        "# Ablations",
        "",
        f"Generated by `python experiments/ablations.py` on {dt.datetime.now():%Y-%m-%d %H:%M} "
        f"({platform.platform()}, {os.cpu_count()} CPUs), size `{size}`, runs in `{runs}`.",
        "Each row is the base experiment with one config delta of "
        "`conf/experiment/ablation/` (`change`); metrics are the test metrics of its best "
        "checkpoint (stage 1: the object set's test split; stage 2: the scene test split; the "
        "two fine-tune rows re-test both checkpoints on the same split). `runs`: finished "
        "runs (seeds); with several, a cell is the mean ± sample std over them. `steps`: "
        "optimizer steps, `min`: mean wall clock of a run.",
        "",
        "Commands:",
        "",
        *[f"    {c}" for c in commands],
        "",
    ]
    if not args.real_root:
        lines += ["No `--real-root`: the fine-tune rows fine-tune on the same synthetic root "
                  "(a stand-in for NOCS REAL).", ""]  # fmt: skip
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------------


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--stage", choices=("1", "2", "all"), default="all")
    p.add_argument("--only", default=None, help="comma-separated ablation names")
    p.add_argument("--size", choices=SIZES, default="cpu", help="the base config of every job")
    p.add_argument("--tiny", action="store_true", help="the same as --size tiny")
    p.add_argument(
        "--seeds",
        default=None,
        help="comma-separated seeds: every selected ablation runs once per seed",
    )
    p.add_argument("--objects-root", default=None, help="stage-1 data.root")
    p.add_argument("--scenes-root", default=None, help="stage-2 data.root")
    p.add_argument("--real-root", default=None, help="a NOCS root for the REAL fine-tune")
    p.add_argument("--runs-dir", default=None, help="default outputs/ablations/<time>")
    p.add_argument("--out", default="experiments/results/ablations", help="table folder")
    p.add_argument("--set", action="append", default=[], help="override for every job")
    p.add_argument("--set1", action="append", default=[], help="override for stage-1 jobs")
    p.add_argument("--set2", action="append", default=[], help="override for stage-2 jobs")
    p.add_argument("--no-finetune", action="store_true", help="skip the stage-2 fine-tune")
    p.add_argument("--dry-run", action="store_true", help="print the commands only")
    p.add_argument("--table-only", action="store_true", help="only rebuild the table")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the sweeps, write the table; the exit status (1 when a job failed)."""
    args = parse_args(argv)
    size = "tiny" if args.tiny else args.size
    try:
        seeds = [int(x) for x in args.seeds.split(",")] if args.seeds else []
    except ValueError:
        print(f"--seeds {args.seeds!r}: expected comma-separated integers", file=sys.stderr)
        return 2
    stages = [1, 2] if args.stage == "all" else [int(args.stage)]
    only = set(args.only.split(",")) if args.only else None
    stamp = dt.datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    runs = Path(args.runs_dir or Path("outputs") / "ablations" / stamp).resolve()
    known = set(STAGE1.ablations) | set(STAGE2.ablations) | {"finetune"}
    if only and only - known:
        print(f"unknown ablations {sorted(only - known)}; known: {sorted(known)}", file=sys.stderr)
        return 2
    status, commands = 0, []
    for number in stages:
        stage = STAGES[number]
        names = [n for n in stage.ablations if only is None or n in only]
        if number == 2 and only and "finetune" in only and "baseline" not in names:
            names.insert(0, "baseline")  # the fine-tune starts from it
        if not names:
            continue
        root = args.objects_root if number == 1 else args.scenes_root
        extra = [*_data_root(root), *args.set, *(args.set1 if number == 1 else args.set2)]
        argv = _sweep_args(stage, size, names, extra, runs / f"stage{number}", seeds)
        commands.append("scenegrasp " + " ".join(argv))
        if not args.table_only:
            status = max(status, _run(argv, args.dry_run))
        finetune = not args.no_finetune and (only is None or "finetune" in only)
        if number == 2 and finetune and not args.table_only:
            code, more = run_finetune(args, size, extra, runs)
            status, commands = max(status, code), [*commands, *more]
    if args.dry_run:
        return 0
    rows = collect_rows(runs, stages)
    if args.table_only:  # the runs' own overrides, not the ones this invocation would use
        commands = _recorded_overrides(runs)
    out = Path(args.out)
    text = render(rows, _header(args, size, runs, commands))
    write_text_atomic(out / "ablations.md", text)
    write_json_atomic(out / "ablations.json", rows)
    write_json_atomic(out / "ablations_summary.json",
                      {"ablations": summarize(rows), "paired": paired_differences(rows)})  # fmt: skip
    print(text)
    print(f"wrote {out / 'ablations.md'} ({len(rows)} rows)", file=sys.stderr)
    return 1 if status or any(r["status"] != "done" for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
