"""Configs read back from a run folder may not run code (``utils/safe_config.py``).

``scenegrasp retest run_dir=``, ``eval run_dir=`` and ``eval track_run=`` build objects from a
run folder's ``config.yaml``. A folder whose config names a ``_target_`` that writes a marker
file (``pathlib.Path.touch``, ``builtins.open`` mode w, ``shutil.copyfile``, ``numpy.save``,
``torch.save``, and the same reached through a scenegrasp module or a scenegrasp function),
wherever it sits (the trainer, a callback, a logger, a list entry, a deep node, a ``_partial_``
entry, a ``hydra:`` node, an ``oc.decode`` string, an allowed class's argument), is refused
with one line naming the file, the key and the target, and the marker is never written. So is
an interpolation resolver that is not OmegaConf's or Hydra's own. The reverse: every config
``conf/`` composes to, saved and read back, passes; and a real trained run still re-tests.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra.utils
import pytest
import yaml
from omegaconf import OmegaConf

from scenegrasp.config import ConfigError, available_configs, compose_config, config_dir
from scenegrasp.utils.io import resolved_container, write_resolved_config
from scenegrasp.utils.safe_config import SAFE_RESOLVERS, load_saved_config, target_refusal

from .conftest import assert_cli_refused, assert_one_line_error

MARKER = "marker.npy"  # numpy.save would add .npy to any other name
TOUCH_RESOLVER = "sg_test_touch"

#: ``name -> (payload, the target the message names)``; ``{m}`` is the marker, ``{src}`` a file.
PAYLOADS: dict[str, dict[str, Any]] = {
    "touch": {"_target_": "pathlib.Path.touch", "_args_": ["{m}"]},
    "open_w": {"_target_": "builtins.open", "file": "{m}", "mode": "w"},
    "copyfile": {"_target_": "shutil.copyfile", "src": "{src}", "dst": "{m}"},
    "numpy_save": {"_target_": "numpy.save", "file": "{m}", "arr": [1, 2, 3]},
    "torch_save": {"_target_": "torch.save", "obj": [1, 2], "f": "{m}"},
    "through_scenegrasp": {
        "_target_": "scenegrasp.training.tracking.shutil.copyfile", "src": "{src}", "dst": "{m}",
    },
    "scenegrasp_function": {
        "_target_": "scenegrasp.utils.io.write_text_atomic", "path": "{m}", "text": "x",
    },
}  # fmt: skip

#: ``place -> the key path of the refused _target_``.
PLACES = {
    "trainer": "trainer.profiler._target_",
    "callback": "callbacks.evil._target_",
    "logger": "logger.evil._target_",
    "list_entry": "trainer.plugins[1]._target_",
    "deep_node": "model.model_config.extra.deeper.node._target_",
    "partial": "model.optimizer._target_",
    "hydra_node": "hydra.callbacks.evil._target_",
    "oc_decode": "trainer.profiler._target_",
    "allowed_class_argument": "callbacks.model_checkpoint.dirpath._target_",
}


def _payload(name: str, marker: Path, src: Path) -> dict[str, Any]:
    def fill(value: Any) -> Any:
        if isinstance(value, str):
            return value.format(m=marker, src=src)
        if isinstance(value, list):
            return [fill(v) for v in value]
        return value

    return {k: fill(v) for k, v in PAYLOADS[name].items()}


def _place(config: dict[str, Any], place: str, payload: dict[str, Any]) -> None:
    """Put ``payload`` at ``place`` (see :data:`PLACES`) of the saved config ``config``."""
    if place == "trainer":
        config["trainer"]["profiler"] = payload
    elif place == "callback":
        config["callbacks"]["evil"] = payload
    elif place == "logger":
        config.setdefault("logger", {})["evil"] = payload
    elif place == "list_entry":
        config["trainer"]["plugins"] = ["bf16-mixed", payload]
    elif place == "deep_node":
        config["model"]["model_config"]["extra"] = {"deeper": {"node": payload}}
    elif place == "partial":
        config["model"]["optimizer"] = {**payload, "_partial_": True}
    elif place == "hydra_node":
        config["hydra"] = {"callbacks": {"evil": payload}}
    elif place == "oc_decode":
        flow = yaml.safe_dump(payload, default_flow_style=True, width=10_000).strip()
        config["trainer"]["profiler"] = "${oc.decode:'" + flow.replace("'", "\\'") + "'}"
    elif place == "allowed_class_argument":
        config["callbacks"]["model_checkpoint"]["dirpath"] = payload
    else:
        raise ValueError(place)


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> dict[str, dict[str, Any]]:
    """The resolved configs two training runs save (``task -> config``), composed once."""
    out = tmp_path_factory.mktemp("compose")
    return {
        task: resolved_container(compose_config(task, [], output_dir=out))
        for task in ("train_shapegrasp", "train_scenegrasp")
    }


def _run_folder(folder: Path, config: dict[str, Any], place: str, payload_name: str) -> Path:
    """A run folder whose ``config.yaml`` is ``config`` with the payload at ``place``; returns
    its marker path (which must never exist)."""
    folder.mkdir(parents=True)
    marker = folder / MARKER
    config = yaml.safe_load(yaml.safe_dump(config))  # a copy
    _place(config, place, _payload(payload_name, marker, src=folder / "config.yaml"))
    (folder / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    (folder / "metrics.json").write_text('{"best_checkpoint": "checkpoints/best.ckpt"}')
    (folder / "checkpoints").mkdir()
    (folder / "checkpoints" / "best.ckpt").write_bytes(b"not a checkpoint")
    return marker


@pytest.mark.parametrize("payload", sorted(PAYLOADS))
def test_the_payloads_write_their_marker_when_instantiated(tmp_path, payload):
    """The control: each payload, as Hydra would build it, does write the marker."""
    src = tmp_path / "src.txt"
    src.write_text("x")
    marker = tmp_path / MARKER
    result = hydra.utils.instantiate(_payload(payload, marker, src))
    if hasattr(result, "close"):
        result.close()
    assert marker.exists()


@pytest.mark.parametrize("place", sorted(PLACES))
@pytest.mark.parametrize("payload", sorted(PAYLOADS))
def test_a_saved_config_with_a_writing_target_is_refused(saved, tmp_path, place, payload):
    marker = _run_folder(tmp_path / "run", saved["train_shapegrasp"], place, payload)
    path = tmp_path / "run" / "config.yaml"
    with pytest.raises(ConfigError) as info:
        load_saved_config(path)
    assert_one_line_error(info.value, [str(path), PLACES[place], PAYLOADS[payload]["_target_"]])
    assert not marker.exists()


# (command, run task, place, payload): every place through retest, a few through eval
CLI_CASES = (
    [("retest", "train_shapegrasp", place, sorted(PAYLOADS)[i % len(PAYLOADS)])
     for i, place in enumerate(sorted(PLACES))]
    + [("eval_run_dir", "train_scenegrasp", place, payload) for place, payload in
       [("trainer", "open_w"), ("callback", "numpy_save"), ("list_entry", "touch"),
        ("oc_decode", "copyfile")]]
    + [("eval_track_run", "train_shapegrasp", place, payload) for place, payload in
       [("logger", "open_w"), ("deep_node", "touch"), ("partial", "copyfile"),
        ("hydra_node", "numpy_save"), ("allowed_class_argument", "through_scenegrasp")]]
)  # fmt: skip


@pytest.mark.parametrize(("command", "task", "place", "payload"), CLI_CASES)
def test_commands_refuse_a_run_folder_whose_config_would_write_a_file(
    run_cli, saved, tmp_path, command, task, place, payload
):
    folder = tmp_path / "received_run"
    marker = _run_folder(folder, saved[task], place, payload)
    if command == "retest":
        outcome = run_cli("retest", f"run_dir={folder}")
    elif command == "eval_run_dir":
        outcome = run_cli("eval", f"run_dir={folder}", f"out_dir={tmp_path / 'eval'}")
    else:
        outcome = run_cli("eval", f"track_run={folder}", f"out_dir={tmp_path / 'eval'}")
    target = PAYLOADS[payload]["_target_"]
    assert_cli_refused(outcome, 1, [str(folder / "config.yaml"), PLACES[place], target])
    assert not marker.exists()


# -- interpolation resolvers --------------------------------------------------------------------


@pytest.fixture
def touch_resolver(tmp_path):
    """A registered resolver that writes a file (as an ``eval``-like one could): ``name``."""
    OmegaConf.register_new_resolver(TOUCH_RESOLVER, lambda path: Path(path).touch() or "ran")
    yield TOUCH_RESOLVER
    OmegaConf.clear_resolver(TOUCH_RESOLVER)


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_a_registered_resolver_of_our_own_is_refused(tmp_path, touch_resolver):
    marker = tmp_path / MARKER
    path = _write(tmp_path / "config.yaml",
                  f"task_name: train_shapegrasp\ndata:\n  root: ${{{touch_resolver}:{marker}}}\n")  # fmt: skip
    with pytest.raises(ConfigError) as info:
        load_saved_config(path)
    assert_one_line_error(info.value, [str(path), "data.root", touch_resolver])
    assert not marker.exists()


def test_an_escaped_resolver_call_for_oc_decode_is_refused(tmp_path, touch_resolver):
    marker = tmp_path / MARKER
    path = _write(tmp_path / "config.yaml",
                  f"a: ${{oc.decode:'\\${{{touch_resolver}:{marker}}}'}}\n")  # fmt: skip
    with pytest.raises(ConfigError) as info:
        load_saved_config(path)
    assert_one_line_error(info.value, [str(path), touch_resolver])
    assert not marker.exists()


def test_a_resolver_call_assembled_for_oc_decode_does_not_run(tmp_path, touch_resolver):
    """``$`` and ``{name:...}`` in two keys, joined and decoded: no resolver name to see in
    the text, so the config is resolved with OmegaConf's and Hydra's resolvers only."""
    marker = tmp_path / MARKER
    text = (f"dollar: $\nrest: '{{{touch_resolver}:{marker}}}'\n"
            "joined: ${oc.decode:'${dollar}${rest}'}\n")  # fmt: skip
    OmegaConf.to_container(OmegaConf.create(text), resolve=True)  # the control: it does run
    assert marker.exists()
    marker.unlink()
    path = _write(tmp_path / "config.yaml", text)
    with pytest.raises(ConfigError) as info:
        load_saved_config(path)
    assert_one_line_error(info.value, [str(path), touch_resolver])
    assert not marker.exists()


@pytest.mark.parametrize("value", ["${eval:1+1}", "${${name}:x}", "${python.eval:open}"])
def test_resolvers_that_are_not_registered_or_not_named_are_refused(tmp_path, value):
    path = _write(tmp_path / "config.yaml", f"name: oc.env\nkey: '{value}'\n")
    with pytest.raises(ConfigError) as info:
        load_saved_config(path)
    assert_one_line_error(info.value, [str(path), "key", "resolver"])


def test_omegaconf_and_hydra_resolvers_are_allowed(tmp_path, monkeypatch):
    monkeypatch.setenv("SG_TEST_VALUE", "from-env")
    path = _write(tmp_path / "config.yaml",
                  "a: ${oc.env:SG_TEST_VALUE}\nb: ${oc.decode:'[1, 2]'}\nc: ${a}\n"
                  "d: ${oc.select:missing,default}\n")  # fmt: skip
    cfg = load_saved_config(path)
    assert OmegaConf.to_container(cfg) == {"a": "from-env", "b": [1, 2], "c": "from-env",
                                           "d": "default"}  # fmt: skip
    assert {"oc.env", "oc.decode", "hydra", "now"} <= SAFE_RESOLVERS


def test_every_registered_resolver_is_known():
    """No resolver of the project's (or a plugin's) that could evaluate code sneaks in: the
    registered ones, after the commands' imports, are OmegaConf's and Hydra's own."""
    import importlib

    from omegaconf.basecontainer import BaseContainer

    for module in ("scenegrasp.evaluation.run", "scenegrasp.training.retest",
                   "scenegrasp.training.train_scene", "scenegrasp.cli"):  # fmt: skip
        importlib.import_module(module)
    compose_config("train_shapegrasp")  # Hydra registers its resolvers when it runs
    assert set(BaseContainer._resolvers) <= SAFE_RESOLVERS


# -- the reverse: what conf/ makes passes -------------------------------------------------------

TRAINING = ("train_shapegrasp", "train_scenegrasp")


def _stage(option: Path) -> int | None:
    """1 or 2 for an option of one stage (``stage1_*``, ``# Ablation (stage 1)``), else None."""
    head = option.read_text()[:400]
    for stage in (1, 2):
        if option.stem.startswith(f"stage{stage}") or f"(stage {stage})" in head:
            return stage
    return None


def _groups(primary: str) -> dict[str, list[str]]:
    """Every config group of the training config ``primary`` (and ``hydra/launcher``) with the
    options for its stage (``group@package`` keys as the defaults list writes them)."""
    conf = config_dir()
    stage = TRAINING.index(primary) + 1
    groups: dict[str, list[str]] = {}
    for entry in yaml.safe_load((conf / f"{primary}.yaml").read_text())["defaults"]:
        if isinstance(entry, dict):
            key = next(iter(entry))
            folder = conf / key.split("@")[0]
            if key != "hydra":
                groups[key] = sorted(p.stem for p in folder.glob("*.yaml")
                                     if _stage(p) in (None, stage))  # fmt: skip
    groups["hydra/launcher"] = sorted(p.stem for p in (conf / "hydra/launcher").glob("*.yaml"))
    return {g: opts for g, opts in groups.items() if opts}


def test_every_target_written_in_conf_is_allowed():
    for path in sorted(config_dir().rglob("*.yaml")):
        node = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
        stack: list[Any] = [node]
        while stack:
            item = stack.pop()
            if isinstance(item, dict):
                target = item.get("_target_")
                if isinstance(target, str) and "${" not in target:
                    assert target_refusal(target) is None, f"{path}: {target}"
                stack.extend(item.values())
            elif isinstance(item, list):
                stack.extend(item)


@pytest.mark.slow  # ~30 compositions: 30-50 s on two busy cores (the test above: quick)
def test_every_config_and_option_saved_and_read_back_passes(tmp_path):
    """Every primary config, and the training configs with every option of each of their
    groups (one option of each group per composition), written as a run saves them."""
    cases: list[tuple[str, list[str]]] = [(name, []) for name in available_configs()]
    for primary in TRAINING:
        groups = _groups(primary)
        for k in range(max(len(opts) for opts in groups.values())):
            cases.append((primary, [f"{g}={opts[k % len(opts)]}" for g, opts in groups.items()]))
    for i, (name, overrides) in enumerate(cases):
        cfg = compose_config(name, overrides, output_dir=tmp_path / f"run{i}")
        path = write_resolved_config(cfg, tmp_path / f"run{i}" / "config.yaml")
        loaded = load_saved_config(path)
        assert OmegaConf.to_container(loaded) == resolved_container(cfg), (name, overrides)


def test_a_real_trained_run_still_retests(run_cli, checkpoints, tmp_path):
    outcome = run_cli("retest", f"run_dir={checkpoints['run_dir']}",
                      f"hydra.run.dir={tmp_path / 'retest'}")  # fmt: skip
    assert outcome.code == 0, outcome.text[-3000:]
    assert (tmp_path / "retest" / "metrics.json").is_file()
