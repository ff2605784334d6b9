import json

import numpy as np
import pytest
import trimesh

from scenegrasp.grasps.labeller import DenseGraspLabeller, LabellerConfig
from scenegrasp.grasps.physics_validation import (
    format_markdown,
    plan_tasks,
    validate_labels_in_physics,
    write_report,
)
from scenegrasp.objects.canonical import canonicalize
from scenegrasp.objects.categories import get_category
from scenegrasp.objects.mesh_io import write_obj_models_model
from scenegrasp.objects.object_set import ObjectSet


@pytest.fixture(scope="module")
def object_set(tmp_path_factory):
    """Two 'cans' (cylinders) and one 'laptop' (a slab), labelled at two scales each."""
    root = tmp_path_factory.mktemp("objset")
    labeller = DenseGraspLabeller(LabellerConfig(n_points=256, n_approaches=8, sdf_resolution=48))
    shapes = {
        ("can", "can_train_0000"): trimesh.creation.cylinder(radius=0.3, height=1.0),
        ("can", "can_train_0001"): trimesh.creation.cylinder(radius=0.25, height=0.9),
        ("laptop", "laptop_train_0000"): trimesh.creation.box((1.0, 0.1, 0.8)),
    }
    for (cat, inst), mesh in shapes.items():
        mesh = canonicalize(mesh)
        synset = get_category(cat).synset
        write_obj_models_model(root / "obj_models", "train", synset, inst, mesh)
        for k, lab in enumerate(labeller.label(mesh, [0.1, 0.16], seed=len(inst))):
            lab.save(root / "grasp_labels" / "train" / synset / inst / f"scale_{k}.npz")
    return root


def test_plan_draws_exactly_what_is_asked_or_all_there_is(object_set):
    objects = ObjectSet(object_set)
    tasks = plan_tasks(objects, "train", 12, 7, grasps_per_task=4, seed=0)
    for cat in ("can", "laptop"):
        mine = [t for t in tasks if t.category == cat]
        assert all(t.n_positive <= 4 and t.n_negative <= 4 for t in mine)
        available = sum(
            int(ObjectSet.load_labels(item, k).success.sum())
            for item in objects.items("train", cat)
            for k in range(len(item.label_paths))
        )
        assert sum(t.n_positive for t in mine) == min(12, available)
        assert sum(t.n_negative for t in mine) == 7
    again = plan_tasks(objects, "train", 12, 7, grasps_per_task=4, seed=0)
    assert again == tasks
    with pytest.raises(ValueError, match="split 'val' not found"):
        plan_tasks(objects, "val", 1, 1, 4, 0)
    with pytest.raises(ValueError, match="no labelled instances"):
        plan_tasks(objects, "train", 1, 1, 4, 0, categories=["mug"])


def test_validation_report(object_set, tmp_path):
    rows = validate_labels_in_physics(
        object_set, positives_per_category=4, negatives_per_category=3, workers=1, progress=False
    )
    by_cat = {r["category"]: r for r in rows}
    assert set(by_cat) == {"can", "laptop", "all"}
    total = by_cat["all"]
    assert (
        total["positives_total"]
        == by_cat["can"]["positives_total"] + by_cat["laptop"]["positives_total"]
    )
    assert total["negatives_total"] == 6
    for r in rows:
        assert 0 <= r["positives_held"] <= r["positives_total"]
        assert sum(r["positive_reasons"].values()) == r["positives_total"]
        assert r["positives_held"] == r["positive_reasons"].get("held", 0)
    md, js = write_report(rows, tmp_path)
    assert json.loads(js.read_text()) == rows
    assert "| can |" in md.read_text() and format_markdown(rows) == md.read_text()
    assert np.isclose(
        by_cat["can"]["positive_hold_rate"] or 0.0,
        by_cat["can"]["positives_held"] / max(by_cat["can"]["positives_total"], 1),
    )
