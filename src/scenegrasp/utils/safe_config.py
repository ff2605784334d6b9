"""Configs read back from disk may only build what the project's own configs build.

A run folder's ``config.yaml`` is data, but its ``_target_`` entries name things that
``hydra.utils.instantiate`` calls: ``scenegrasp retest run_dir=<folder>``, ``scenegrasp eval
run_dir=`` / ``track_run=`` build objects from it. A folder someone sent could name
``shutil.copyfile``, ``builtins.open`` (mode ``w`` empties any file) or ``numpy.save``, which
Hydra calls as readily as a Trainer. :func:`load_saved_config` is the only way such a file is
read: it refuses, before anything is built, with a one-line :class:`ConfigError` naming the
file, the key and the target,

* every ``_target_`` anywhere in it (nested mappings and lists, ``_partial_`` entries, a
  ``hydra:`` node) that is not allowed (:func:`target_refusal`): a class defined in
  ``scenegrasp`` (``scenegrasp.*``, located without calling anything; a function, a module or
  a class imported into a scenegrasp module from elsewhere is refused), or one of the named
  Lightning and torch classes ``conf/`` uses (:data:`ALLOWED_TARGETS`, each in its
  ``lightning.pytorch`` and ``pytorch_lightning`` spellings);
* every interpolation resolver that is not one of OmegaConf's and Hydra's own
  (:data:`SAFE_RESOLVERS`: ``oc.env``, ``oc.decode``, ``now``, ...; none evaluates code; the
  project registers none of its own). The config is resolved with only those registered
  (``oc.decode`` of a string can call any registered resolver), then checked: what comes back
  is the resolved config, with no interpolation left to run later.

Configs composed from ``conf/`` by the commands themselves are not checked: the user chose them.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from scenegrasp.config import ConfigError

__all__ = [
    "ALLOWED_TARGETS",
    "SAFE_RESOLVERS",
    "check_resolvers",
    "check_targets",
    "load_saved_config",
    "target_refusal",
]

_PACKAGE = "scenegrasp"


def _spellings(*paths: str) -> frozenset[str]:
    """``paths`` (``lightning.pytorch.*``) and the same classes under ``pytorch_lightning.*``."""
    out = set()
    for path in paths:
        out.add(path)
        if path.startswith("lightning.pytorch."):
            out.add("pytorch_lightning." + path.removeprefix("lightning.pytorch."))
    return frozenset(out)


#: The classes outside ``scenegrasp`` that ``conf/`` instantiates (its ``_target_`` entries,
#: and the profiler ``conf/debug/profiler.yaml`` documents), by their public and their
#: defining-module names. Exact names: no wildcards.
ALLOWED_TARGETS: frozenset[str] = _spellings(
    # trainer/default.yaml
    "lightning.pytorch.Trainer",
    "lightning.pytorch.trainer.Trainer",
    "lightning.pytorch.trainer.trainer.Trainer",
    # callbacks/default.yaml
    "lightning.pytorch.callbacks.ModelCheckpoint",
    "lightning.pytorch.callbacks.model_checkpoint.ModelCheckpoint",
    "lightning.pytorch.callbacks.LearningRateMonitor",
    "lightning.pytorch.callbacks.lr_monitor.LearningRateMonitor",
    "lightning.pytorch.callbacks.TQDMProgressBar",
    "lightning.pytorch.callbacks.progress.TQDMProgressBar",
    "lightning.pytorch.callbacks.progress.tqdm_progress.TQDMProgressBar",
    # logger/tensorboard.yaml, logger/wandb.yaml
    "lightning.pytorch.loggers.TensorBoardLogger",
    "lightning.pytorch.loggers.tensorboard.TensorBoardLogger",
    "lightning.pytorch.loggers.WandbLogger",
    "lightning.pytorch.loggers.wandb.WandbLogger",
    # debug/profiler.yaml (and the PyTorchProfiler it documents)
    "lightning.pytorch.profilers.SimpleProfiler",
    "lightning.pytorch.profilers.simple.SimpleProfiler",
    "lightning.pytorch.profilers.PyTorchProfiler",
    "lightning.pytorch.profilers.pytorch.PyTorchProfiler",
    # model/shapegrasp.yaml, train_scenegrasp.yaml: optimiser and LR schedule
    "torch.optim.Adam",
    "torch.optim.adam.Adam",
    "torch.optim.lr_scheduler.StepLR",
)

#: OmegaConf's and Hydra's own resolvers: they read the environment, the clock, Hydra's
#: config or parse a literal; none runs code. Any other resolver in a saved config is refused.
SAFE_RESOLVERS: frozenset[str] = frozenset({
    "oc.create", "oc.decode", "oc.deprecated", "oc.dict.keys", "oc.dict.values", "oc.env",
    "oc.select", "hydra", "now", "python_version",
})  # fmt: skip

_TARGET = "_target_"
_RESOLVER_CALL = re.compile(r"\$\{\s*([^:{}\s]*)\s*:")


def _key(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


def _is_ours(name: str) -> bool:
    return name == _PACKAGE or name.startswith(_PACKAGE + ".")


def _locate_ours(target: str) -> tuple[bool, Any]:
    """``(found, object)`` for a ``scenegrasp.*`` target, the way Hydra walks it, importing
    scenegrasp modules only and calling nothing: not found (``False``) where Hydra's import
    would fail too."""
    parts = target.split(".")
    obj: Any = importlib.import_module(_PACKAGE)
    for i, part in enumerate(parts[1:], start=1):
        if not (
            (isinstance(obj, ModuleType) and _is_ours(obj.__name__))
            or (isinstance(obj, type) and _is_ours(obj.__module__))
        ):
            return True, obj  # walked out of the package (an imported module, a function)
        try:
            obj = getattr(obj, part)
            continue
        except AttributeError:
            if not isinstance(obj, ModuleType):
                return False, None
        try:
            obj = importlib.import_module(".".join(parts[: i + 1]))
        except Exception:  # no such module, or it does not import: instantiate fails the same
            return False, None
    return True, obj


def target_refusal(target: Any) -> str | None:
    """Why ``target`` may not be instantiated from a saved config; ``None`` when it may."""
    if not isinstance(target, str):
        return f"a _target_ must be a dotted name, not {type(target).__name__}"
    if target in ALLOWED_TARGETS:
        return None
    if not _is_ours(target):
        return "not on the allowlist (scenegrasp classes, the Lightning / torch classes conf/ uses)"
    parts = target.split(".")
    if any(not p.isidentifier() or p.startswith("_") for p in parts):
        return "scenegrasp targets are public dotted names (no private or dunder parts)"
    found, obj = _locate_ours(target)
    if not found:
        return None  # Hydra cannot import it either: the build fails, nothing runs
    if isinstance(obj, type) and _is_ours(obj.__module__):
        return None
    if isinstance(obj, ModuleType):
        what = f"the module {obj.__name__}"
    else:
        module = getattr(obj, "__module__", None) or type(obj).__module__
        what = f"{module}.{getattr(obj, '__qualname__', type(obj).__qualname__)}"
    return f"it leads to {what}, not to a class defined in scenegrasp"


def _plain(node: Any) -> Any:
    """OmegaConf nodes as plain containers (interpolations left as written)."""
    if isinstance(node, DictConfig | ListConfig):
        return OmegaConf.to_container(node, resolve=False)
    return node


def _walk(node: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    """``(key path, value)`` of every leaf under the plain containers ``node``."""
    if isinstance(node, Mapping):
        for key, value in node.items():
            yield from _walk(value, _key(path, key))
    elif isinstance(node, list | tuple):
        for i, value in enumerate(node):
            yield from _walk(value, f"{path}[{i}]")
    else:
        yield path, node


def check_targets(node: Any, source: str, path: str = "") -> None:
    """Refuse the first ``_target_`` under ``node`` that :func:`target_refusal` refuses.

    ``node``: a resolved config (plain containers or OmegaConf nodes; an interpolation is
    checked as the text it is). ``source``: the file, for the message.

    Raises:
        ConfigError: ``<source>: <key path>._target_='<target>' is not allowed in a saved
            config: <why>``, one line.
    """
    node = _plain(node)
    if isinstance(node, Mapping):
        if _TARGET in node:
            why = target_refusal(node[_TARGET])
            if why is not None:
                partial = " (a _partial_ entry)" if node.get("_partial_") else ""
                raise ConfigError(
                    f"{source}: {_key(path, _TARGET)}={node[_TARGET]!r}{partial} is not "
                    f"allowed in a saved config: {why}; nothing was built"
                )
        for key, value in node.items():
            if key != _TARGET:
                check_targets(value, source, _key(path, key))
    elif isinstance(node, list | tuple):
        for i, value in enumerate(node):
            check_targets(value, source, f"{path}[{i}]")


def _resolver_names(text: str) -> list[str]:
    """The resolvers an OmegaConf string calls (``""`` for a resolver name that is itself an
    interpolation); a string that does not parse names ``"?"``."""
    from omegaconf import grammar_parser
    from omegaconf.grammar.gen.OmegaConfGrammarParser import OmegaConfGrammarParser as P

    try:
        tree = grammar_parser.parse(text, parser_rule="configValue")
    except Exception:
        return ["?"]
    names: list[str] = []

    def visit(ctx: Any) -> None:
        if isinstance(ctx, P.ResolverNameContext):
            dynamic = any(isinstance(ctx.getChild(i), P.InterpolationContext)
                          for i in range(ctx.getChildCount()))  # fmt: skip
            names.append("" if dynamic else ctx.getText())
        for i in range(ctx.getChildCount() if hasattr(ctx, "getChildCount") else 0):
            child = ctx.getChild(i)
            if not hasattr(child, "symbol"):  # a rule, not a token
                visit(child)

    visit(tree)
    # escaped text (\${name:...}) is no call now, but oc.decode would make it one: count it
    names += [n for n in _RESOLVER_CALL.findall(text) if n not in names]
    return names


def check_resolvers(node: Any, source: str) -> None:
    """Refuse a resolver outside :data:`SAFE_RESOLVERS` in any string of ``node`` (unresolved).

    Raises:
        ConfigError: one line naming ``source``, the key and the resolver.
    """
    for path, value in _walk(_plain(node)):
        if isinstance(value, str) and "${" in value:
            for name in _resolver_names(value):
                if name not in SAFE_RESOLVERS:
                    shown = name or "<an interpolated name>"
                    raise ConfigError(
                        f"{source}: {path or '<top>'}: the interpolation resolver {shown!r} is "
                        "not allowed in a saved config (only OmegaConf's and Hydra's own: "
                        f"{', '.join(sorted(SAFE_RESOLVERS))}); nothing was built"
                    )


@contextmanager
def _only_safe_resolvers() -> Iterator[None]:
    """While resolving: only :data:`SAFE_RESOLVERS` registered (no-op when no other is)."""
    from omegaconf.basecontainer import BaseContainer

    registered = BaseContainer._resolvers
    if set(registered) <= SAFE_RESOLVERS:
        yield
        return
    BaseContainer._resolvers = {k: v for k, v in registered.items() if k in SAFE_RESOLVERS}
    try:
        yield
    finally:
        BaseContainer._resolvers = registered


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    first = text[0] if text else type(exc).__name__
    key = getattr(exc, "full_key", None)
    return f"{first} (key {key})" if key else first


def load_saved_config(path: str | Path) -> DictConfig | ListConfig:
    """Read a config file written by a run (``config.yaml``), refusing what could run code.

    Returns:
        the config fully resolved (OmegaConf, no interpolation left), every ``_target_`` in it
        allowed by :func:`target_refusal`.

    Raises:
        ConfigError: the file does not parse or resolve, or names a resolver or a target that is
            not allowed (one line: the file, the key path, the resolver or target).
    """
    path = Path(path)
    source = str(path)
    try:
        loaded = OmegaConf.load(path)
    except Exception as exc:
        raise ConfigError(f"{source}: not a readable config: {_one_line(exc)}") from exc
    check_resolvers(loaded, source)
    try:
        with _only_safe_resolvers():
            resolved = OmegaConf.to_container(loaded, resolve=True, throw_on_missing=False)
    except Exception as exc:
        raise ConfigError(f"{source}: cannot resolve: {_one_line(exc)}") from exc
    for key, value in _walk(resolved):
        if isinstance(value, str) and "${" in value:
            raise ConfigError(
                f"{source}: {key or '<top>'}: resolves to another interpolation ({value!r}); "
                "a saved config is written fully resolved: refused"
            )
    check_targets(resolved, source)
    return OmegaConf.create(resolved)
