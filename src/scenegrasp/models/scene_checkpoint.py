"""Stage-2 checkpoints: their network config checked against a run's, and the network loaded from one."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Any

from torch import Tensor, nn

from scenegrasp.config import dataclass_from_config
from scenegrasp.models.scene_net.network import (
    SceneGraspNet,
    SceneGraspNetConfig,
    add_embedding_mean,
)
from scenegrasp.models.shape_grasp_module import CHECKPOINT_KEY
from scenegrasp.utils.checkpoint_io import (
    SCENE_KIND,
    CheckpointError,
    read_checkpoint,
    require_stage,
)

RUNTIME_ONLY_FIELDS = frozenset({"check_inputs"})

NET_PREFIX = "net."


def _net_config(value: SceneGraspNetConfig | Mapping[str, Any] | None) -> SceneGraspNetConfig:
    return dataclass_from_config(SceneGraspNetConfig, value, "scene_net")


def _fields(config: SceneGraspNetConfig | Mapping[str, Any]) -> dict[str, Any]:
    net = _net_config(config) if not isinstance(config, SceneGraspNetConfig) else config
    values = {f.name: getattr(net, f.name) for f in dataclasses.fields(net)}
    return {k: v for k, v in values.items() if k not in RUNTIME_ONLY_FIELDS}


def net_config_differences(
    saved: SceneGraspNetConfig | Mapping[str, Any],
    expected: SceneGraspNetConfig | Mapping[str, Any],
) -> list[str]:
    """``"field: checkpoint A, expected B"`` for every differing network-config field."""
    a, b = _fields(saved), _fields(expected)
    return [f"{k}: checkpoint {a[k]!r}, expected {b[k]!r}" for k in sorted(a) if a[k] != b[k]]


def _checkpoint_net_config(ckpt: Mapping[str, Any], source: str) -> dict[str, Any]:
    entry = ckpt.get(CHECKPOINT_KEY)
    config: Mapping[str, Any] | None = None
    if isinstance(entry, Mapping) and isinstance(entry.get("model_config"), Mapping):
        config = entry["model_config"]
    hparams = ckpt.get("hyper_parameters")
    if config is None and isinstance(hparams, Mapping):
        if isinstance(hparams.get("net_config"), Mapping):
            config = hparams["net_config"]
    if config is not None:
        # checkpoints from before pose_encoding existed hold the paper's absolute fields
        return {"pose_encoding": "absolute", **dict(config)}
    raise CheckpointError(
        f"{source} has no network config (no 'scenegrasp' entry or hyper-parameter net_config): "
        "not a stage-2 checkpoint written by scenegrasp training (scenegrasp train scenegrasp)"
    )


def check_scene_checkpoint_config(
    ckpt: Mapping[str, Any], expected: SceneGraspNetConfig | Mapping[str, Any], source: str
) -> None:
    """Raise :class:`CheckpointError` (a ``ValueError``) naming every field where the
    checkpoint's network config differs, or saying that it is a stage-1 checkpoint."""
    require_stage(ckpt, SCENE_KIND, source)
    try:
        diff = net_config_differences(_checkpoint_net_config(ckpt, source), expected)
    except CheckpointError:
        raise
    except (TypeError, ValueError) as exc:  # fields this version does not know
        raise CheckpointError(f"{source}: its saved network config is unusable: {exc}") from exc
    if diff:
        raise CheckpointError(
            f"{source} was trained with a different network config: " + "; ".join(diff)
        )


def _tensor_problems(net: nn.Module, state: Mapping[str, Tensor]) -> list[str]:
    own = net.state_dict()
    lines = [
        f"{k}: checkpoint {tuple(v.shape)}, model {tuple(own[k].shape)}"
        for k, v in state.items()
        if k in own and tuple(own[k].shape) != tuple(v.shape)
    ]
    lines += [f"{k}: missing from the checkpoint" for k in own if k not in state]
    lines += [f"{k}: not in the model" for k in state if k not in own]
    return lines


def load_scene_weights(
    net: SceneGraspNet, path: str | os.PathLike[str], map_location: Any = "cpu"
) -> SceneGraspNet:
    """Load a stage-2 training checkpoint's network weights (only) into ``net``.

    Raises:
        CheckpointError: unreadable or refused (:func:`~scenegrasp.utils.checkpoint_io.
            read_checkpoint`), a stage-1 checkpoint, or it holds another network (the
            differing config fields and the tensors whose shapes differ, are missing or are
            extra are named), or no weights.
    """
    ckpt = read_checkpoint(path, map_location)
    require_stage(ckpt, SCENE_KIND, path)
    return _load_net_state(net, ckpt, str(path))


def load_scene_net(
    path: str | os.PathLike[str], map_location: Any = "cpu", *, what: str = "checkpoint"
) -> tuple[SceneGraspNet, dict[str, Any]]:
    """The network of a stage-2 checkpoint, built from its saved config, with its weights;
    and the checkpoint (read once, ``weights_only``). ``what`` names the file in messages.

    Raises:
        CheckpointError: unreadable, refused, a stage-1 checkpoint (said so, with where it
            goes), no or an unusable saved network config, or weights that do not fit it.
    """
    ckpt = read_checkpoint(path, map_location, what=what)
    source = f"{what} {path}" if what else str(path)
    require_stage(ckpt, SCENE_KIND, source)
    saved = _checkpoint_net_config(ckpt, source)
    try:
        net = SceneGraspNet(_net_config(saved))
    except (TypeError, ValueError) as exc:  # ConfigError too: fields this version lacks
        raise CheckpointError(
            f"{source}: its saved network config does not build a SceneGrasp-Net "
            f"({' '.join(str(exc).split())[:300]}); it was written by another scenegrasp "
            "version or edited"
        ) from None
    return _load_net_state(net, ckpt, source), ckpt


def _load_net_state(net: SceneGraspNet, ckpt: Mapping[str, Any], source: str) -> SceneGraspNet:
    state = {
        k[len(NET_PREFIX) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(NET_PREFIX)
    }
    if not state:
        raise CheckpointError(
            f"{source} holds no SceneGrasp-Net weights (no '{NET_PREFIX}*' tensors)"
        )
    add_embedding_mean(state, net.config.embedding_dim)
    problems = _tensor_problems(net, state)
    if problems:
        try:
            fields = net_config_differences(_checkpoint_net_config(ckpt, source), net.config)
        except (TypeError, ValueError):
            fields = []
        more = f" (+{len(problems) - 8} more)" if len(problems) > 8 else ""
        raise CheckpointError(
            f"cannot load the weights of {source}: "
            + (f"network config differs: {'; '.join(fields)}; " if fields else "")
            + "tensors: " + "; ".join(problems[:8]) + more
        )  # fmt: skip
    net.load_state_dict(state, strict=True)
    return net
