"""The ``scenegrasp`` command: routing, help, errors, Hydra integration, and every config composes."""

from __future__ import annotations

import json
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from omegaconf import OmegaConf

from scenegrasp import cli
from scenegrasp.config import (
    CONFIG_DIR_ENV,
    ConfigError,
    available_configs,
    compose_config,
    config_dir,
)
from scenegrasp.objects.canonical import canonicalize
from scenegrasp.objects.categories import get_category
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.tasks import generate_objects as dataset_gen
from scenegrasp.tasks import labels as grasp_tasks
from scenegrasp.tasks.generate_objects import job as objects_job
from scenegrasp.utils.bench import BenchRecord
from scenegrasp.utils.io import atomic_path

REPO_CONF = Path(__file__).resolve().parents[2] / "conf"


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch, restore_logging):
    """Run in a temp folder (outputs/, data/ go there) and undo Hydra's logging set-up."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("SCENEGRASP_ROOT", raising=False)
    monkeypatch.delenv(CONFIG_DIR_ENV, raising=False)
    yield


# -- routing and help ------------------------------------------------------------------------


def test_help_lists_every_command(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for cmd in cli.COMMANDS:
        assert cmd.words in out and cmd.help in out
    assert "--multirun" in out and "--json PATH" in out


def test_no_arguments_is_a_usage_error(capsys):
    assert cli.main([]) == 2
    assert "generate objects" in capsys.readouterr().err


def test_group_help_lists_its_commands(capsys):
    assert cli.main(["generate", "--help"]) == 0
    out = capsys.readouterr().out
    assert "generate objects" in out and "bench labeller" not in out
    assert cli.main(["generate"]) == 2  # a group alone is not a command


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["frobnicate"], "unknown command 'frobnicate'"),
        (["generat"], "did you mean 'generate'"),
        (["generate", "scenez"], "unknown 'generate' command 'scenez'"),
        (["objects=tiny"], "a command comes first"),
    ],
)
def test_unknown_command_is_exit_2_with_valid_commands(capsys, argv, expected):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err
    assert "generate objects" in err  # the valid ones are listed


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("scenegrasp ")


def test_command_help_shows_the_config(capsys):
    assert cli.main(["generate", "objects", "--help"]) == 0
    out = capsys.readouterr().out
    assert "procedural objects" in out  # our line
    assert "objects: default, demo, physics_check, pipeline, tiny" in out  # Hydra's group listing
    assert "scales_per_instance" in out


def test_json_flag_only_for_bench_and_needs_a_path(capsys):
    assert cli.main(["generate", "objects", "--json", "x.json"]) == 2
    assert "only for bench commands" in capsys.readouterr().err
    assert cli.main(["bench", "labeller", "--json"]) == 2
    assert "needs a file path" in capsys.readouterr().err


def test_registry_is_consistent():
    cli._check_registry()
    for cmd in cli.COMMANDS:
        assert (REPO_CONF / f"{cmd.config}.yaml").is_file(), cmd
        module, _, attr = cmd.task.partition(":")
        assert module.startswith("scenegrasp.") and attr


def test_hydra_flags_are_moved_before_overrides():
    args = ["objects=tiny", "-m", "seed=0,1", "--cfg", "job", "~preview", "--info", "defaults"]
    assert cli.order_hydra_args(args) == [
        "-m", "--cfg", "job", "--info", "defaults", "objects=tiny", "seed=0,1", "~preview",
    ]  # fmt: skip
    assert cli.order_hydra_args(["--info", "a=1"]) == ["--info", "a=1"]


# -- config errors print cleanly ---------------------------------------------------------------


def test_config_typo_names_the_key_without_a_traceback(capsys):
    assert cli.main(["generate", "objects", "objects.instancez.train=1"]) == 1
    err = capsys.readouterr().err
    assert "objects.instancez" in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) < 12


def test_unknown_preset_lists_the_options(capsys):
    assert cli.main(["generate", "objects", "objects=tinyy"]) == 1
    err = capsys.readouterr().err
    assert "objects/tinyy" in err and "tiny" in err and "Traceback" not in err


def test_cfg_job_prints_the_config_and_runs_nothing(capsys, tmp_path):
    assert cli.main(["generate", "objects", "--cfg", "job", "objects=tiny"]) == 0
    cfg = yaml.safe_load(capsys.readouterr().out)
    assert cfg["objects"]["categories"] == ["mug", "bowl"]
    assert not (tmp_path / "outputs").exists()


def test_task_errors_print_one_message(capsys, tmp_path):
    (tmp_path / "foreign" / "obj_models").mkdir(parents=True)
    argv = ["generate", "objects", "objects=tiny", f"out_dir={tmp_path / 'foreign'}"]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert "not a scenegrasp object set" in err and "Traceback" not in err


# -- config location -----------------------------------------------------------------------------


def test_config_dir_is_the_checkout_conf_or_the_env_override(tmp_path, monkeypatch):
    assert config_dir() == REPO_CONF
    monkeypatch.setenv(CONFIG_DIR_ENV, str(tmp_path))
    assert config_dir() == tmp_path.resolve()
    monkeypatch.setenv(CONFIG_DIR_ENV, str(tmp_path / "missing"))
    with pytest.raises(ConfigError, match=CONFIG_DIR_ENV):
        config_dir()


# -- every config composes and resolves ------------------------------------------------------


def _group_options() -> dict[str, list[str]]:
    return {
        d.name: sorted(p.stem for p in d.glob("*.yaml"))
        for d in sorted(REPO_CONF.iterdir())
        if d.is_dir() and d.name != "hydra" and any(d.glob("*.yaml"))
    }


def _compose_cases() -> list:
    """Every primary config, alone and with each non-default option of each group it uses."""
    cases = []
    for primary in available_configs(REPO_CONF):
        cases.append(pytest.param(primary, [], id=primary))
        defaults = yaml.safe_load((REPO_CONF / f"{primary}.yaml").read_text()).get("defaults", [])
        used = {next(iter(d)) for d in defaults if isinstance(d, dict)}
        for group, options in _group_options().items():
            if group in used:
                cases += [
                    pytest.param(primary, [f"{group}={opt}"], id=f"{primary}-{group}={opt}")
                    for opt in options
                    if opt != "default"
                ]
    return cases


@pytest.mark.parametrize(("primary", "overrides"), _compose_cases())
def test_every_config_composes_and_resolves(tmp_path, primary, overrides):
    cfg = compose_config(primary, overrides, output_dir=tmp_path, return_hydra_config=True)
    resolved = OmegaConf.to_container(cfg, resolve=True)  # every interpolation, hydra's too
    assert resolved["paths"]["output_dir"] == str(tmp_path)
    assert resolved["task_name"] == primary
    assert resolved["hydra"]["job"]["name"] == primary
    run_dir = resolved["hydra"]["run"]["dir"]
    assert run_dir.startswith(f"./outputs/{primary}/runs/") and run_dir[-7] == "_"  # microseconds
    assert resolved["hydra"]["sweep"]["subdir"] == "0"  # ${hydra.job.num}
    assert resolved["hydra"]["job_logging"]["handlers"]["console"]["stream"] == "ext://sys.stderr"


def test_labeller_config_matches_the_labeller():
    labeller = pytest.importorskip("scenegrasp.grasps.labeller")
    cfg = compose_config("generate_objects")
    node = OmegaConf.to_container(cfg.labeller, resolve=True)
    labeller.LabellerConfig(**node)
    assert set(node) == {f.name for f in fields(labeller.LabellerConfig)}


def test_objects_presets_plan(tmp_path):
    for preset in _group_options()["objects"]:
        cfg = compose_config("generate_objects", [f"objects={preset}"], output_dir=tmp_path)
        tasks = dataset_gen.plan_instances(
            OmegaConf.to_container(cfg.objects, resolve=True), cfg.label_distractors
        )
        assert tasks, preset


# -- running commands through Hydra (fake backends) --------------------------------------------


def _fake_generate(category: str, seed: int) -> trimesh.Trimesh:
    return canonicalize(trimesh.creation.box(extents=(1.0, 0.5 + (seed % 7) / 10, 0.4)))


def _fake_parameters(category: str, seed: int) -> dict:
    return {"seed": seed}


def _fake_write(root, split, synset, model_id, mesh) -> Path:
    path = Path(root) / split / get_category(synset).synset / model_id / "model.obj"
    with atomic_path(path) as tmp:
        mesh.export(tmp, file_type="obj")
    return path


class _FakeLabeller:
    def label(self, mesh, scales, seed, meta):
        pts = np.asarray(mesh.vertices, dtype=np.float64)
        n = len(pts)
        z = np.zeros((n, 3))
        return [
            GraspLabels(
                pts,
                z,
                np.ones(n, bool),
                z,
                z,
                np.zeros(n),
                np.zeros(n, int),
                np.zeros(n, int),
                float(s),
                dict(meta),
            )
            for s in scales
        ]


FAKE = dataset_gen.Backend(_fake_generate, _fake_parameters, _fake_write, lambda c: _FakeLabeller())


def test_generate_objects_run_writes_configs_next_to_outputs(tmp_path, monkeypatch):
    monkeypatch.setattr(objects_job, "default_backend", lambda: FAKE)
    argv = ["generate", "objects", "objects=tiny", "workers=0", "preview.enabled=false"]
    assert cli.main(argv) == 0
    out = tmp_path / "data" / "generated" / "objects" / "tiny"
    assert json.loads((out / "manifest.json").read_text())["summary"]["ok"] == 9
    saved = OmegaConf.load(out / "config.yaml")
    assert saved.out_dir == str(out) and saved.paths.root_dir == str(tmp_path)
    [run] = (tmp_path / "outputs" / "generate_objects" / "runs").iterdir()
    assert {p.name for p in run.iterdir()} >= {".hydra", "config.yaml", "generate_objects.log"}
    assert (run / ".hydra" / "overrides.yaml").is_file()
    assert OmegaConf.load(run / "config.yaml").paths.output_dir == str(run)


def test_multirun_jobs_get_their_own_folders(tmp_path, monkeypatch):
    monkeypatch.setattr(objects_job, "default_backend", lambda: FAKE)
    argv = [
        "generate", "objects", "objects=tiny", "workers=0", "preview.enabled=false",
        "-m", "objects.base_seed=0,1", "out_dir=${hydra:runtime.output_dir}/objects",
    ]  # fmt: skip
    assert cli.main(argv) == 0
    [sweep] = (tmp_path / "outputs" / "generate_objects" / "multiruns").iterdir()
    for num in ("0", "1"):
        assert (sweep / num / "config.yaml").is_file()
        manifest = json.loads((sweep / num / "objects" / "manifest.json").read_text())
        assert manifest["config"]["objects"]["base_seed"] == int(num)


def _fake_bench(cfg) -> list[BenchRecord]:
    n = int(cfg.labeller.n_points)
    return [
        BenchRecord("labeller/prepare_s", 0.001 * n, "s", {"n_points": n}),
        BenchRecord("labeller/graspable_fraction", 0.4, "1", {"n_points": n}),
    ]


def test_bench_prints_a_table_and_writes_json(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(grasp_tasks, "run_bench_labeller", _fake_bench)
    assert cli.main(["bench", "labeller", "--json", "b.json", "labeller.n_points=100"]) == 0
    out = capsys.readouterr().out
    assert "labeller/prepare_s" in out and "0.1" in out
    data = json.loads((tmp_path / "b.json").read_text())
    assert data == [
        {"name": "labeller/prepare_s", "value": 0.1, "unit": "s", "n_points": 100},
        {"name": "labeller/graspable_fraction", "value": 0.4, "unit": "1", "n_points": 100},
    ]
    [run] = (tmp_path / "outputs" / "bench_labeller" / "runs").iterdir()
    assert json.loads((run / "bench.json").read_text()) == data


def test_bench_sweep_collects_every_job(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(grasp_tasks, "run_bench_labeller", _fake_bench)
    argv = ["bench", "labeller", "-m", "labeller.n_points=100,200", "--json=sweep.json"]
    assert cli.main(argv) == 0
    data = json.loads((tmp_path / "sweep.json").read_text())
    assert [(r["n_points"], r["job_num"]) for r in data] == [(100, 0), (100, 0), (200, 1), (200, 1)]
    assert data[2]["overrides"] == "labeller.n_points=200"


def test_a_task_that_cannot_be_imported_is_a_clean_error(monkeypatch, capsys):
    broken = cli.Command("bench", "missing", "bench_labeller", "scenegrasp.no_such:run", "x", True)
    monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, broken))
    assert cli.main(["bench", "missing"]) == 1
    err = capsys.readouterr().err
    assert "cannot load its task scenegrasp.no_such:run" in err and "Traceback" not in err


class _ClosedPipe:
    """A stdout whose reader is gone: every write and flush is a BrokenPipeError."""

    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["generate", "--help"]])
def test_a_closed_stdout_is_exit_141_without_an_error(monkeypatch, capsys, argv):
    closed = _ClosedPipe()
    monkeypatch.setattr("sys.stdout", closed)
    assert cli.main(argv) == cli.EXIT_BROKEN_PIPE
    assert sys.stdout is closed  # put back as it was
    assert "Traceback" not in capsys.readouterr().err
