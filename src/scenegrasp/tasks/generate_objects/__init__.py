"""`scenegrasp generate objects`: procedural (or the user's) meshes x metric scales x dense grasp
labels, resumable, in parallel worker processes. The files and the manifest: docs/data_engine.md#the-object-set-job."""

from scenegrasp.tasks.generate_objects.backend import (
    Backend,
    Labeller,
    default_backend,
    make_dense_labeller,
)
from scenegrasp.tasks.generate_objects.job import DatasetGenerationError, generate_object_set
from scenegrasp.tasks.generate_objects.manifest import (
    MANIFEST_FORMAT_VERSION,
    MANIFEST_KIND,
    MANIFEST_NAME,
)
from scenegrasp.tasks.generate_objects.plan import (
    BUILD_RETRIES,
    SCALE_DISTRIBUTIONS,
    SCALE_STREAM,
    SPLITS,
    InstanceTask,
    build_seed,
    hashed_config,
    instance_id,
    instance_scales,
    instance_seed,
    plan_instances,
)

__all__ = [
    "BUILD_RETRIES",
    "MANIFEST_FORMAT_VERSION",
    "MANIFEST_KIND",
    "MANIFEST_NAME",
    "SCALE_DISTRIBUTIONS",
    "SCALE_STREAM",
    "SPLITS",
    "Backend",
    "DatasetGenerationError",
    "InstanceTask",
    "Labeller",
    "build_seed",
    "default_backend",
    "generate_object_set",
    "hashed_config",
    "instance_id",
    "instance_scales",
    "instance_seed",
    "make_dense_labeller",
    "plan_instances",
]
