"""The physics check of a mesh's dense grasp labels (`scenegrasp check labels`)."""

from __future__ import annotations

import time
from collections import Counter
from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from scenegrasp.grasps.physics.checker import PhysicsGraspChecker
from scenegrasp.grasps.physics.config import GraspOutcome, PhysicsConfig
from scenegrasp.gripper import grasp_pose
from scenegrasp.objects.grasp_labels import GraspLabels


def y_up_to_z_up() -> np.ndarray:
    """(4, 4) rotation taking the canonical frame (y up, REFERENCE section 2) to a z-up world."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # y -> z, z -> -y
    return T


def _random_perpendicular(b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(N, 3) random unit vectors perpendicular to the unit rows of ``b`` (N, 3)."""
    out = np.empty_like(b)
    for i, bi in enumerate(b):
        while True:
            v = rng.normal(size=3)
            v -= v.dot(bi) * bi
            n = np.linalg.norm(v)
            if n > 1e-6:
                out[i] = v / n
                break
    return out


def label_grasp_poses(
    labels: GraspLabels, indices: np.ndarray, rng: np.random.Generator, w_max: float, d0: float
) -> tuple[np.ndarray, np.ndarray]:
    """Grasp poses (K, 4, 4) in the object's metric canonical frame and widths (K,) of labels.

    Points without a usable approach (zero, or parallel to the baseline) get a random approach
    perpendicular to the baseline; points without a width (no opposite contact) get ``w_max``.
    """
    idx = np.asarray(indices, dtype=np.int64)
    contacts = labels.metric_contacts()[idx]
    b = labels.baseline[idx].astype(np.float64)
    bn = np.linalg.norm(b, axis=1, keepdims=True)
    if np.any(bn < 1e-9):
        raise ValueError("some selected labels have a zero baseline")
    b = b / bn
    a = labels.approach[idx].astype(np.float64)
    a_perp = a - np.sum(a * b, axis=1, keepdims=True) * b
    bad = np.linalg.norm(a_perp, axis=1) < 1e-3
    if np.any(bad):
        a[bad] = _random_perpendicular(b[bad], rng)
    w = labels.width[idx].astype(np.float64)
    w = np.where(w > 1e-6, w, w_max)
    return grasp_pose(contacts, a, b, w, d0=d0), w


def check_labels(
    mesh_canonical: trimesh.Trimesh,
    labels: GraspLabels,
    n_positive: int,
    n_negative: int,
    rng: np.random.Generator,
    config: PhysicsConfig | None = None,
    object_pose: np.ndarray | None = None,
    checker: PhysicsGraspChecker | None = None,
) -> dict[str, Any]:
    """Physics check of a sample of one object-scale's dense labels.

    Samples up to ``n_positive`` points labelled successful and ``n_negative`` labelled not,
    builds their grasps (:func:`label_grasp_poses`) on ``mesh_canonical * labels.scale``, placed at
    ``object_pose`` (default :func:`y_up_to_z_up`: canonical y along world up), and simulates them.

    ``checker``: reuse an open checker (its config wins over ``config``); else one is opened
    and closed here.

    Returns:
        ``positives_held``, ``positives_total``, ``negatives_failed``, ``negatives_total`` (ints),
        ``positive_reasons`` / ``negative_reasons`` (reason code -> count) and ``seconds``.
    """
    if n_positive < 0 or n_negative < 0:
        raise ValueError("n_positive and n_negative must be >= 0")
    own = checker is None
    checker = checker if checker is not None else PhysicsGraspChecker(config)
    gr = checker.gripper
    pose = y_up_to_z_up() if object_pose is None else np.asarray(object_pose, dtype=np.float64)
    mesh = mesh_canonical.copy()
    mesh.apply_scale(labels.scale)
    pos_idx = np.flatnonzero(labels.success)
    neg_idx = np.flatnonzero(~labels.success)
    pos_idx = rng.choice(pos_idx, size=min(n_positive, len(pos_idx)), replace=False)
    neg_idx = rng.choice(neg_idx, size=min(n_negative, len(neg_idx)), replace=False)
    t0 = time.perf_counter()
    results: dict[str, list[GraspOutcome]] = {}
    try:
        for name, idx in (("positive", pos_idx), ("negative", neg_idx)):
            if len(idx) == 0:
                results[name] = []
                continue
            poses, widths = label_grasp_poses(labels, idx, rng, gr.max_width, gr.d0)
            results[name] = checker.check(mesh, pose, pose @ poses, widths)
    finally:
        if own:
            checker.close()
    pos, neg = results["positive"], results["negative"]
    return {
        "positives_held": sum(o.held for o in pos),
        "positives_total": len(pos),
        "negatives_failed": sum(not o.held for o in neg),
        "negatives_total": len(neg),
        "positive_reasons": dict(Counter(o.reason for o in pos)),
        "negative_reasons": dict(Counter(o.reason for o in neg)),
        "seconds": time.perf_counter() - t0,
    }
