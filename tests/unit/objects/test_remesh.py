"""Watertight remeshing against analytic volumes and surfaces, and the broken-mesh benchmark."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from scenegrasp import cli
from scenegrasp.grasps.labeller import DenseGraspLabeller, LabellerConfig
from scenegrasp.objects.canonical import MeshError
from scenegrasp.objects.procedural import generate_object
from scenegrasp.objects.remesh import (
    RemeshConfig,
    concavity,
    oriented,
    remesh,
    repair_report,
    surface_distance,
)
from scenegrasp.tasks.bench_repair import BREAKAGES, break_mesh, run_case

COARSE = RemeshConfig(voxel=1 / 64, min_wall=0.03)


def _box(extents=(1.0, 0.6, 0.8), centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents, trimesh.transformations.translation_matrix(centre))


def _open_cup() -> trimesh.Trimesh:
    """A box without its top face, as a single zero-thickness sheet of 5 faces (subdivided)."""
    box = _box((1.0, 1.0, 1.0)).subdivide().subdivide()
    keep = box.face_normals[:, 1] < 0.5
    return trimesh.Trimesh(box.vertices, box.faces[keep], process=True)


def test_a_closed_box_with_a_hole_is_closed_again_at_its_own_volume():
    box = _box().subdivide().subdivide()
    centres = box.triangles_center
    holed = trimesh.Trimesh(box.vertices, box.faces[np.linalg.norm(centres - centres[0], axis=1) > 0.15],
                            process=False)  # fmt: skip
    assert not holed.is_watertight
    out = remesh(holed, COARSE)
    assert out.is_watertight
    assert out.volume == pytest.approx(0.48, rel=0.02)
    assert surface_distance(box, out) < 0.004 * np.linalg.norm(box.extents)


def test_a_one_sheet_cup_keeps_its_cavity_with_a_wall_of_min_wall():
    cup = _open_cup()
    diag = np.sqrt(3.0)
    out = remesh(cup, COARSE)
    wall = COARSE.min_wall * diag
    assert out.is_watertight
    # five unit faces with a wall grown behind them: about 5 x wall, nowhere near the 1.0 box
    assert out.volume == pytest.approx(5.0 * wall, rel=0.25)
    assert concavity(out) > 0.7  # a filled cup has 0
    filled = remesh(cup, RemeshConfig(method="meshfix"))
    assert filled.volume == pytest.approx(1.0, rel=0.05)  # meshfix puts a lid on: no cavity


def test_intersecting_closed_parts_become_their_union():
    parts = trimesh.util.concatenate([_box((1, 1, 1)), _box((1, 1, 1), (0.5, 0.0, 0.0))])
    out = remesh(parts, COARSE)
    assert out.is_watertight and out.volume == pytest.approx(1.5, rel=0.02)


def test_flipped_and_duplicated_faces_do_not_change_the_solid():
    box = _box().subdivide().subdivide()
    rng = np.random.default_rng(1)
    faces = box.faces.copy()
    flip = rng.random(len(faces)) < 0.3
    faces[flip] = faces[flip][:, ::-1]
    soup = trimesh.Trimesh(box.vertices, np.concatenate([faces, faces[:20]]), process=False)
    cleaned = oriented(soup)
    assert len(cleaned.faces) == len(box.faces) and cleaned.is_winding_consistent
    assert cleaned.volume == pytest.approx(0.48, rel=1e-6)  # outward, as most faces were
    out = remesh(soup, COARSE)
    assert out.volume == pytest.approx(0.48, rel=0.02)


def test_a_part_wound_inward_by_most_of_its_faces_is_kept_as_its_author_wound_it():
    """An open part has no inside to orient it by: the majority of its faces decides."""
    cup = _open_cup()
    inward = trimesh.Trimesh(cup.vertices, cup.faces[:, ::-1], process=False)
    faces = oriented(inward).faces
    assert (oriented(inward).face_normals * inward.face_normals).sum(1).min() > 0.99
    assert len(faces) == len(cup.faces)


@pytest.mark.parametrize("method", ["manifold", "meshfix"])
def test_the_other_remeshers_close_a_holed_box(method):
    box = _box().subdivide()
    holed = trimesh.Trimesh(box.vertices, box.faces[4:], process=False)
    out = remesh(holed, RemeshConfig(method=method))
    assert out.is_watertight and out.volume > 0
    assert surface_distance(box, out) < 0.02 * np.linalg.norm(box.extents)


def test_surface_distance_of_concentric_spheres_is_their_gap():
    a, b = trimesh.creation.icosphere(4, 1.0), trimesh.creation.icosphere(4, 1.05)
    assert surface_distance(a, b) == pytest.approx(0.05, rel=0.05)
    assert surface_distance(a, a) < 1e-9


def test_repair_report_of_the_source_itself_is_zero_distance():
    box = _box()
    report = repair_report(box, box, "clean", 0.0)
    assert report.surface_distance == 0 and report.volume == pytest.approx(0.48)
    assert report.concavity == pytest.approx(0.0, abs=1e-9)
    assert "repair clean: surface distance 0.00 %" in report.summary()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"method": "pymeshlab"}, "method must be one of"), ({"voxel": 0.5}, "voxel must be in"),
     ({"min_wall": 0.001}, "min_wall must be in"), ({"max_faces": 10}, "max_faces")],
)  # fmt: skip
def test_bad_remesh_settings_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RemeshConfig(**kwargs)


def test_an_empty_mesh_is_a_mesh_error():
    with pytest.raises(MeshError, match="no faces"):
        remesh(trimesh.Trimesh(np.zeros((3, 3)), np.zeros((0, 3), int)), COARSE)


@pytest.mark.parametrize("breakage", sorted(BREAKAGES))
def test_every_breakage_breaks_a_watertight_object(breakage):
    mug = generate_object("mug", 0)
    broken = break_mesh(mug, breakage, seed=0)
    assert mug.is_watertight and not broken.is_watertight
    assert broken.bounds == pytest.approx(mug.bounds, abs=0.05)


def test_a_repaired_case_is_compared_with_its_original():
    mug = generate_object("mug", 0)
    labeller = DenseGraspLabeller(LabellerConfig(n_points=256, n_approaches=4, sdf_resolution=32))
    [case] = run_case(mug, "mug", "open_top", ["winding"], 0.1, labeller, config=COARSE)
    assert case.ok and not case.watertight_before
    assert case.surface_distance < 0.01 and case.volume_ratio == pytest.approx(1.0, abs=0.05)
    assert case.concavity == pytest.approx(case.concavity_original, abs=0.05)
    assert 0.8 < case.label_agreement <= 1.0 and case.graspable_original > 0.2


def test_bench_repair_writes_its_tables(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["bench", "repair", "categories=[can]", "breakages=[holes]", "methods=[winding]",
            "labeller.n_points=256", "labeller.n_approaches=4", "labeller.sdf_resolution=32",
            "remesh.voxel=0.015625", "remesh.min_wall=0.03", f"hydra.run.dir={tmp_path / 'run'}"]  # fmt: skip
    assert cli.main(argv) == 0
    summary = (tmp_path / "run" / "repair_summary.md").read_text()
    assert "| winding | 1 / 1 |" in summary and "| original, relabelled | 1 / 1 |" in summary
    itself, case = json.loads((tmp_path / "run" / "repair_cases.json").read_text())
    assert case["category"] == "can" and case["ok"] and case["surface_distance"] < 0.01
    assert itself["breakage"] == "none" and 0.5 < itself["label_agreement"] <= 1.0
    typo = [a if not a.startswith("breakages") else "breakages=[hole]" for a in argv]
    assert cli.main(typo) != 0
