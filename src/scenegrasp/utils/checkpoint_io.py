"""Reading checkpoint files: ``torch.load(weights_only=True)`` with one-line errors, and the stage.

:func:`read_checkpoint` is the one place a ``.ckpt`` is opened (stage-1 and stage-2 loaders,
resuming, the retest and eval tasks). No code from the file runs: the weights-only unpickler
refuses every Python object that is not a tensor or a plain container, and a refused file is
reported as such (with the callable it would have called, when the pickle names one). Every
failure is a :class:`CheckpointError` (a :class:`~scenegrasp.config.ScenegraspError` and a
``ValueError``) whose message names the file, says what it is (missing, a folder, empty, a text
file, truncated, a plain pickle, a zip that is not a torch file, not a Lightning checkpoint) and
what is expected.

:func:`checkpoint_stage` tells a stage-1 shape-grasp checkpoint from a stage-2 SceneGrasp-Net
one (the ``"scenegrasp"`` entry's ``kind``, else the hyper-parameters, else the weight names),
and :func:`require_stage` turns a checkpoint passed in the other one's place into a message
saying which stage it is and where it goes.
"""

from __future__ import annotations

import io
import os
import pickle
import pickletools
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from scenegrasp.config import ScenegraspError

__all__ = [
    "CHECKPOINT_KEY",
    "SCENE_KIND",
    "SHAPE_KIND",
    "CheckpointError",
    "checkpoint_stage",
    "read_checkpoint",
    "require_stage",
]

#: The checkpoint entry scenegrasp training adds (model config, version, run config, kind).
CHECKPOINT_KEY = "scenegrasp"
#: ``checkpoint["scenegrasp"]["kind"]`` of a stage-1 shape-grasp auto-encoder checkpoint.
SHAPE_KIND = "shape_grasp"
#: ``checkpoint["scenegrasp"]["kind"]`` of a stage-2 SceneGrasp-Net checkpoint.
SCENE_KIND = "scenegrasp_net"

EXPECTED = "expected a .ckpt written by scenegrasp training (scenegrasp train ...)"
_PICKLE_SCAN_BYTES = 1 << 20  # how much of a refused pickle is scanned for the callables it names
_STAGE_TEXT = {
    SHAPE_KIND: "a stage-1 shape-grasp checkpoint (scenegrasp train shapegrasp)",
    SCENE_KIND: "a stage-2 scene (SceneGrasp-Net) checkpoint (scenegrasp train scenegrasp)",
}


class CheckpointError(ScenegraspError, ValueError):
    """A checkpoint file that cannot be used (unreadable, refused, another stage, other sizes)."""


def _label(path: Path, what: str) -> str:
    return f"{what} {path}" if what else str(path)


def _one_line(text: str, limit: int = 160) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


# --------------------------------------------------------------------------------------------
# Why torch.load failed


def _pickle_globals(data: bytes) -> list[str]:
    """The ``module.name`` callables a pickle imports (read with :mod:`pickletools`, which only
    parses opcodes: nothing is imported or called). Best effort; stops at the first bad opcode."""
    found: list[str] = []
    strings: list[str] = []
    try:
        for op, arg, _ in pickletools.genops(io.BytesIO(data)):
            if op.name in ("GLOBAL", "INST") and isinstance(arg, str):
                found.append(arg.replace(" ", "."))
            elif op.name == "STACK_GLOBAL" and len(strings) >= 2:
                found.append(f"{strings[-2]}.{strings[-1]}")
            elif isinstance(arg, str):
                strings.append(arg)
    except Exception:  # truncated / not a pickle past this point: keep what was found
        pass
    return list(dict.fromkeys(found))


def _torch_refused_global(message: str) -> str | None:
    match = re.search(r"GLOBAL ([\w.]+)", message)
    return match.group(1) if match else None


def _zip_members(path: Path) -> list[str] | None:
    """The member names of a zip archive, ``None`` if the central directory cannot be read."""
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.namelist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        return None


def _data_pkl(path: Path, members: list[str]) -> bytes:
    name = next((m for m in members if m.endswith("data.pkl")), None)
    if name is None:
        return b""
    try:
        with zipfile.ZipFile(path) as zf, zf.open(name) as fh:
            return fh.read(_PICKLE_SCAN_BYTES)
    except Exception:
        return b""


def _looks_like_text(head: bytes) -> bool:
    if not head or b"\x00" in head:
        return False
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        # a multi-byte character cut at the end of the sample is still text
        try:
            text = head[:-3].decode("utf-8")
        except UnicodeDecodeError:
            return False
    printable = sum(ch.isprintable() or ch in "\n\r\t" for ch in text)
    return printable >= 0.95 * max(len(text), 1)


def _refused(label: str, callables: list[str], plain_pickle: bool) -> CheckpointError:
    what = "a plain Python pickle, not a torch checkpoint" if plain_pickle else "a torch file"
    calls = (
        f"loading it would call {', '.join(callables[:3])}"
        if callables
        else "it holds pickled Python objects that are not tensors or plain containers"
    )
    return CheckpointError(
        f"{label} is {what}, and it was refused (nothing in it was run): {calls}; scenegrasp "
        "loads checkpoints with torch.load(weights_only=True) and never runs code from a file; "
        f"{EXPECTED}, from a source you trust"
    )


def _unreadable(path: Path, label: str, exc: BaseException) -> CheckpointError:
    """The :class:`CheckpointError` for a file ``torch.load`` could not read."""
    message = str(exc)
    with open(path, "rb") as fh:
        head = fh.read(_PICKLE_SCAN_BYTES)
    refused = _torch_refused_global(message)
    if refused is not None:
        return _refused(label, [refused], plain_pickle=not head.startswith(b"PK"))
    if head.startswith(b"PK"):
        members = _zip_members(path)
        if members is None:
            return CheckpointError(
                f"{label} is truncated or corrupt (a zip archive whose directory cannot be "
                f"read); {EXPECTED}: copy the file again, or use another checkpoint (e.g. "
                "last.ckpt)"
            )
        if not any(m.endswith("data.pkl") for m in members):
            shown = ", ".join(members[:4]) + (" ..." if len(members) > 4 else "")
            return CheckpointError(
                f"{label} is a zip archive but not a torch checkpoint (no data.pkl; it holds "
                f"{shown or 'nothing'}); {EXPECTED}"
            )
        callables = _pickle_globals(_data_pkl(path, members))
        if "Weights only load failed" in message:
            return _refused(label, callables, plain_pickle=False)
        return CheckpointError(
            f"{label} is a corrupt torch checkpoint ({_one_line(message)}); {EXPECTED}: copy "
            "the file again, or use another checkpoint (e.g. last.ckpt)"
        )
    if len(head) >= 2 and head[0] == 0x80 and head[1] <= pickle.HIGHEST_PROTOCOL:
        callables = _pickle_globals(head)
        if "Weights only load failed" in message and (
            callables or "Unsupported operand" in message
        ):
            return _refused(label, callables, plain_pickle=True)
        return CheckpointError(
            f"{label} is truncated or corrupt (an incomplete pickle: "
            f"{_one_line(message) or type(exc).__name__}); {EXPECTED}"
        )
    if _looks_like_text(head[:4096]):
        first = _one_line(head[:4096].decode("utf-8", "replace").splitlines()[0], 40)
        return CheckpointError(
            f"{label} is a text file (it starts {first!r}), not a checkpoint; {EXPECTED} (did "
            "you pass a config, log or metrics file?)"
        )
    return CheckpointError(
        f"{label} is not a torch checkpoint (unrecognised content, first bytes "
        f"{head[:8].hex(' ')}); {EXPECTED}"
    )


# --------------------------------------------------------------------------------------------
# Reading


def read_checkpoint(
    path: str | os.PathLike[str],
    map_location: Any = "cpu",
    *,
    what: str = "checkpoint",
    mmap: bool = False,
) -> dict[str, Any]:
    """Load a Lightning checkpoint file with ``torch.load(weights_only=True)`` (no code runs).

    Args:
        path: the ``.ckpt`` file.
        map_location: where tensors are loaded.
        what: how the file is named in messages (``"scene_checkpoint"``, ``"checkpoint"``).
        mmap: memory-map the tensors (nothing but the pickle is read).

    Raises:
        CheckpointError: missing, a folder, empty, unreadable (each said as such), refused
            (it would run code), or not a Lightning checkpoint (no ``state_dict`` of tensors).
    """
    import torch

    path = Path(path)
    label = _label(path, what)
    if path.is_dir():
        raise CheckpointError(
            f"{label} is a folder, not a checkpoint file; {EXPECTED} (e.g. "
            "<run>/checkpoints/last.ckpt)"
        )
    if not path.is_file():
        raise CheckpointError(f"{label}: checkpoint not found (no such file); {EXPECTED}")
    if path.stat().st_size == 0:
        raise CheckpointError(
            f"{label} is empty (0 bytes): its save was interrupted; {EXPECTED}: use another "
            "checkpoint (e.g. last.ckpt) or train again"
        )
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True, mmap=mmap)
    except Exception as exc:  # the file decides which: zip, pickle, text, bytes
        raise _unreadable(path, label, exc) from None
    if not isinstance(ckpt, dict):
        raise CheckpointError(
            f"{label} holds a {type(ckpt).__name__}, not a Lightning checkpoint (a dict with a "
            f"'state_dict'); {EXPECTED}"
        )
    state = ckpt.get("state_dict")
    if state is None:
        keys = ", ".join(repr(str(k)) for k in list(ckpt)[:6]) + (" ..." if len(ckpt) > 6 else "")
        bare = all(isinstance(v, torch.Tensor) for v in ckpt.values()) and bool(ckpt)
        raise CheckpointError(
            f"{label} is a torch file but not a Lightning checkpoint (no 'state_dict'; it holds "
            f"{keys or 'nothing'}"
            + ("; a bare model.state_dict() is not a checkpoint" if bare else "")
            + f"); {EXPECTED}"
        )
    if not isinstance(state, Mapping) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise CheckpointError(
            f"{label}: its 'state_dict' is not a mapping of names to tensors; {EXPECTED}"
        )
    return ckpt


# --------------------------------------------------------------------------------------------
# Stages


def checkpoint_stage(ckpt: Mapping[str, Any]) -> str | None:
    """``"shape_grasp"`` (stage 1), ``"scenegrasp_net"`` (stage 2) or ``None`` (neither).

    From the ``"scenegrasp"`` entry's ``kind`` (stage-2 checkpoints always had one, stage-1
    ones since it was added), else the hyper-parameters (``net_config`` / ``model_config``),
    else the weight names (``net.*`` / ``model.*``)."""
    entry = ckpt.get(CHECKPOINT_KEY)
    kind = entry.get("kind") if isinstance(entry, Mapping) else None
    if kind in (SHAPE_KIND, SCENE_KIND):
        return str(kind)
    hparams = ckpt.get("hyper_parameters")
    if isinstance(hparams, Mapping):
        if isinstance(hparams.get("net_config"), Mapping):
            return SCENE_KIND
        if isinstance(hparams.get("model_config"), Mapping):
            return SHAPE_KIND
    state = ckpt.get("state_dict")
    names = [str(k) for k in state] if isinstance(state, Mapping) else []
    if names and all(n.startswith("net.") for n in names):
        return SCENE_KIND
    if names and all(n.startswith("model.") for n in names):
        return SHAPE_KIND
    if isinstance(entry, Mapping) and isinstance(entry.get("model_config"), Mapping):
        return SHAPE_KIND  # an early stage-1 entry: model config, no kind
    return None


def require_stage(
    ckpt: Mapping[str, Any], expected: str, path: str | os.PathLike[str], what: str = ""
) -> None:
    """Raise :class:`CheckpointError` unless ``ckpt`` is a checkpoint of stage ``expected``: a
    checkpoint of the other stage is named as such, with where it goes instead."""
    label = _label(Path(path), what) if what else str(path)
    found = checkpoint_stage(ckpt)
    if found == expected:
        return
    want = _STAGE_TEXT[expected]
    if found is None:
        raise CheckpointError(
            f"{label} has no 'scenegrasp' entry, no model config and none of our weights: not "
            f"a checkpoint written by scenegrasp training; expected {want}"
        )
    if found == SHAPE_KIND:
        raise CheckpointError(
            f"{label} is {_STAGE_TEXT[SHAPE_KIND]}, but {want} is expected here; pass it as "
            "shape_checkpoint (scenegrasp predict / export) and give a stage-2 checkpoint as "
            "scene_checkpoint"
        )
    hparams = ckpt.get("hyper_parameters")
    used = hparams.get("shape_checkpoint") if isinstance(hparams, Mapping) else None
    raise CheckpointError(
        f"{label} is {_STAGE_TEXT[SCENE_KIND]}, but {want} is expected here; pass it as "
        "scene_checkpoint (scenegrasp predict / export / eval) and give a stage-1 checkpoint here"
        + (f" (this stage-2 run was trained on {used})" if used else "")
    )
