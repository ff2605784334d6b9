"""Physics check of predicted grasps on the ground-truth objects of their scenes, per category.

The second evaluator of REFERENCE section 6 (Contact-GraspNet's criterion): a grasp succeeds when
a floating Panda hand placed at it, closed, lifted and shaken still holds the object. The
simulation is the existing :class:`~scenegrasp.grasps.physics.PhysicsGraspChecker` (PyBullet,
convex-decomposed object, each grasp in a freshly reset world), run in its worker pool
(:func:`~scenegrasp.grasps.physics.check_grasps_parallel`, one job per object and frame).

Per frame:

1. *selection*: predictions scoring ``>= score_threshold``, the ``max_per_frame`` best of them
   (all when None);
2. the analytic check (:func:`~scenegrasp.evaluation.grasp_success.check_grasps`) names the
   object each grasp's pads touch. A grasp touching no single object is a failure without
   simulation (reason ``no_contact``, category of the object it is assigned to);
3. the rest are simulated on the object they touch, at its ground-truth pose. The existing checker
   holds one object and the hand: **the table and the other objects are not simulated**. They
   enter through the analytic collision test instead: with ``require_collision_free`` (default)
   a grasp whose open hand hits the table or any object is a failure without simulation (reason
   ``collision``); with it off such grasps are simulated as if the obstacles were absent.

The camera frame is turned into a world whose ``z`` is the table's normal (gravity against it;
the camera's ``-y``, its up in image terms, when the scene has no table), so one
:class:`~scenegrasp.grasps.physics.PhysicsConfig` (gravity along world ``-z``) serves all frames.
Reasons are the checker's (``held``, ``dropped``, ``no_contact_after_close``,
``collision_at_start``) plus the two above.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from scenegrasp.evaluation.grasp_success import SceneGeometry, ScoredGrasps, check_grasps
from scenegrasp.grasps.physics import PhysicsConfig, PhysicsJob, check_grasps_parallel

__all__ = ["PhysicsCounts", "PhysicsEvalConfig", "physics_success", "select_grasps"]


@dataclass(frozen=True)
class PhysicsEvalConfig:
    """Which predictions are simulated, and how (lengths in metres)."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    score_threshold: float = float("-inf")
    max_per_frame: int | None = 50  # top-scored kept grasps per frame; None = all
    require_collision_free: bool = True
    friction: float = 0.5  # mu of the analytic cone test (only its contact/collision are used)

    def __post_init__(self) -> None:
        if self.max_per_frame is not None and self.max_per_frame < 0:
            raise ValueError(f"max_per_frame must be >= 0 or None, got {self.max_per_frame}")


@dataclass
class PhysicsCounts:
    """Outcomes of one category's simulated (or pre-failed) grasps."""

    total: int = 0
    held: int = 0
    reasons: Counter[str] = field(default_factory=Counter)

    @property
    def success_rate(self) -> float:
        return self.held / self.total if self.total else float("nan")

    def add(self, reason: str, held: bool = False) -> None:
        self.total += 1
        self.held += int(held)
        self.reasons[reason] += 1


def select_grasps(scores: np.ndarray, threshold: float, top: int | None) -> np.ndarray:
    """(K,) indices of the kept grasps (score >= threshold), best first, at most ``top``."""
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    kept = np.nonzero(scores >= threshold)[0]
    kept = kept[np.argsort(-scores[kept], kind="stable")]
    return kept if top is None else kept[:top]


def gravity_frame(geometry: SceneGeometry) -> np.ndarray:
    """(4, 4) rotation camera -> a world whose +z is the scene's up (table normal, else -y)."""
    up = geometry.table[:3] if geometry.table is not None else np.array([0.0, -1.0, 0.0])
    up = up / np.linalg.norm(up)
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, up)
    x /= np.linalg.norm(x)
    out = np.eye(4)
    out[:3, :3] = np.stack([x, np.cross(up, x), up])  # rows: the world axes in camera coordinates
    return out


def physics_success(
    frames_and_grasps: Iterable[tuple[SceneGeometry, ScoredGrasps]],
    config: PhysicsEvalConfig | None = None,
    workers: int = 1,
) -> dict[str, PhysicsCounts]:
    """Simulate each frame's selected predictions on their GT objects; counts per category.

    Args:
        frames_and_grasps: per frame its ground-truth :class:`SceneGeometry` and its predictions
            (camera frame: (P, 4, 4) poses, (P,) widths, (P,) scores).
        config: selection and simulation settings.
        workers: worker processes of the simulation (``<= 1``: in this process).

    Returns:
        category -> :class:`PhysicsCounts`, plus ``"all"`` (every category together).
    """
    config = config if config is not None else PhysicsEvalConfig()
    counts: dict[str, PhysicsCounts] = {}
    jobs: list[PhysicsJob] = []
    job_category: list[str] = []
    for geometry, grasps in frames_and_grasps:
        keep = select_grasps(grasps.scores, config.score_threshold, config.max_per_frame)
        poses = np.asarray(grasps.poses, dtype=np.float64).reshape(-1, 4, 4)[keep]
        widths = np.asarray(grasps.widths, dtype=np.float64).reshape(-1)[keep]
        if not len(keep):
            continue
        check = check_grasps(geometry, poses, widths, open_margin=config.physics.open_margin,
                             friction=config.friction)  # fmt: skip
        category = {o.inst_id: o.category for o in geometry.objects}
        simulate = check.contact.copy()
        for k in np.nonzero(~check.contact)[0]:
            _count(counts, category.get(int(check.assigned_inst[k]), ""), "no_contact")
        if config.require_collision_free:
            for k in np.nonzero(check.contact & ~check.collision_free)[0]:
                _count(counts, category[int(check.inst_id[k])], "collision")
            simulate &= check.collision_free
        to_world = gravity_frame(geometry)
        for obj in geometry.objects:
            sel = simulate & (check.inst_id == obj.inst_id)
            if sel.any():
                jobs.append(PhysicsJob.from_mesh(obj.local_mesh(), to_world @ obj.pose,
                                                 to_world @ poses[sel], widths[sel]))  # fmt: skip
                job_category.append(obj.category)
    outcomes = check_grasps_parallel(jobs, workers=workers, config=config.physics)
    for category_name, job_outcomes in zip(job_category, outcomes, strict=True):
        for outcome in job_outcomes:
            _count(counts, category_name, outcome.reason, outcome.held)
    total = PhysicsCounts()
    for c in counts.values():
        total.total, total.held = total.total + c.total, total.held + c.held
        total.reasons.update(c.reasons)
    return {**dict(sorted(counts.items())), "all": total}


def _count(
    counts: dict[str, PhysicsCounts], category: str, reason: str, held: bool = False
) -> None:
    counts.setdefault(category or "none", PhysicsCounts()).add(reason, held)
