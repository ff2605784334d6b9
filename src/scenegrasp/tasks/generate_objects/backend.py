"""What the object-set job calls to make a shape, write it and label it (swapped for fakes in tests)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import trimesh

from scenegrasp.config import ConfigError
from scenegrasp.objects.grasp_labels import GraspLabels


class Labeller(Protocol):
    """What the job needs of a labeller (``scenegrasp.grasps.labeller.DenseGraspLabeller``)."""

    def label(
        self, mesh: trimesh.Trimesh, scales: Sequence[float], seed: int, meta: dict[str, Any]
    ) -> list[GraspLabels]: ...


@dataclass(frozen=True)
class Backend:
    """The functions the job calls; swapped for small fakes in tests.

    All four must be picklable (module-level functions), as they travel to worker processes.

    Attributes:
        generate_object: ``(category, seed) -> canonical watertight mesh``.
        sample_parameters: ``(category, seed) -> JSON-serialisable shape parameters``.
        write_mesh: ``(obj_models_root, split, synset, model_id, mesh) -> path`` (atomic).
        make_labeller: ``(labeller config dict) -> Labeller``; called once per worker process.
        import_mesh: ``(path, category, up_axis, repair, instance_id=) -> CanonicalMesh``
            for user meshes (:func:`~scenegrasp.objects.mesh_io.import_mesh`; ``None``: that).
    """

    generate_object: Callable[[str, int], trimesh.Trimesh]
    sample_parameters: Callable[[str, int], dict[str, Any]]
    write_mesh: Callable[[Path, str, str, str, trimesh.Trimesh], Path]
    make_labeller: Callable[[dict[str, Any]], Labeller]
    import_mesh: Callable[..., Any] | None = None


def make_dense_labeller(config: dict[str, Any]) -> Labeller:
    """``DenseGraspLabeller(LabellerConfig(**config))`` (the default ``make_labeller``)."""
    from scenegrasp.grasps.labeller import DenseGraspLabeller, LabellerConfig

    return DenseGraspLabeller(LabellerConfig(**config))


def default_backend() -> Backend:
    """The real generator, OBJ writer and dense labeller.

    Raises:
        ConfigError: one of them cannot be imported (named in the message).
    """
    try:
        import scenegrasp.grasps.labeller  # noqa: F401  (fail here, not in every worker)
        from scenegrasp.objects.mesh_io import import_mesh, write_obj_models_model
        from scenegrasp.objects.procedural import generate_object, sample_parameters
    except ImportError as exc:
        raise ConfigError(
            f"the object-set job needs the procedural generator, mesh writer and labeller, "
            f"but importing them failed: {exc}"
        ) from exc
    return Backend(
        generate_object=generate_object,
        sample_parameters=sample_parameters,
        write_mesh=write_obj_models_model,
        make_labeller=make_dense_labeller,
        import_mesh=import_mesh,
    )
