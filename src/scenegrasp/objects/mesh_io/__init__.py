"""Read meshes from disk and bring them into the NOCS canonical frame.

Three entry points:

* :func:`load_mesh` reads one geometry file (.obj, .ply, .stl, .glb, .gltf, .off) into a plain
  :class:`trimesh.Trimesh` (scenes are flattened with their transforms; textures, materials and
  UVs are dropped, so vertices split only for texture seams are merged again).
* :func:`import_mesh` turns any user mesh of a known category into a :class:`CanonicalMesh`:
  axis remapping (user up axis -> +y, optional front axis -> +z), repair, canonicalisation
  (centred, unit bounding-box diagonal, REFERENCE section 2).
* :class:`NocsObjModels` reads the NOCS ``obj_models`` layout (REFERENCE section 2)::

      root/train/<synset>/<model_id>/model.obj      ShapeNet part (CAMERA), already unit diagonal
      root/val/<synset>/<model_id>/model.obj
      root/real_train/<name>.obj + <name>.txt       REAL part; txt = bbox dimensions in metres
      root/real_test/<name>.obj  + <name>.txt

  Our own generated object set is written in the same synset layout with
  :func:`write_obj_models_model`; distractors use the literal synset folder ``distractor``.
"""

from scenegrasp.objects.mesh_io.importer import import_mesh
from scenegrasp.objects.mesh_io.load import axis_rotation, load_mesh
from scenegrasp.objects.mesh_io.obj_models import (
    NocsObjModels,
    read_bbox_dims,
    write_obj_models_model,
)
from scenegrasp.objects.mesh_io.records import (
    REAL_BBOX_MISMATCH_TOL,
    SUPPORTED_SUFFIXES,
    CanonicalMesh,
    MeshFileNotFoundError,
    MeshInputError,
    ModelRecord,
    is_repair_mode,
)

__all__ = [
    "REAL_BBOX_MISMATCH_TOL",
    "SUPPORTED_SUFFIXES",
    "CanonicalMesh",
    "MeshFileNotFoundError",
    "MeshInputError",
    "ModelRecord",
    "NocsObjModels",
    "axis_rotation",
    "import_mesh",
    "is_repair_mode",
    "load_mesh",
    "read_bbox_dims",
    "write_obj_models_model",
]
