"""Analytic grasp success against the ground-truth scene, and success rate against coverage.

The protocol (paper Table III): docs/evaluation.md#grasp-success-and-coverage.
"""

from scenegrasp.evaluation.grasp_success.bench import (
    bench_grasp_check,
    bench_scene,
    random_surface_grasps,
)
from scenegrasp.evaluation.grasp_success.check import GraspCheck, check_grasps
from scenegrasp.evaluation.grasp_success.coverage import (
    COVERAGE_LEVELS,
    SuccessCoverageCurve,
    coverage,
    curve_area,
    success_at_coverage,
    success_coverage_curve,
)
from scenegrasp.evaluation.grasp_success.metric import (
    GraspEvalResult,
    GraspSet,
    GraspSuccessCoverage,
    ScoredGrasps,
    evaluate_pooled,
)
from scenegrasp.evaluation.grasp_success.scene_geometry import (
    ObjectGeometryCache,
    SceneGeometry,
    SceneObject,
    fit_table_plane,
    posed_object,
)

__all__ = [
    "COVERAGE_LEVELS",
    "GraspCheck",
    "GraspEvalResult",
    "GraspSet",
    "GraspSuccessCoverage",
    "ObjectGeometryCache",
    "SceneGeometry",
    "SceneObject",
    "ScoredGrasps",
    "SuccessCoverageCurve",
    "bench_grasp_check",
    "bench_scene",
    "check_grasps",
    "coverage",
    "curve_area",
    "evaluate_pooled",
    "fit_table_plane",
    "posed_object",
    "random_surface_grasps",
    "success_at_coverage",
    "success_coverage_curve",
]
