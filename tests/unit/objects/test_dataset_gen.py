"""The object-set batch job with a fake generator and labeller (fast; no embree, no SDF).

The fakes are module-level functions so that they also work in ``spawn`` worker processes;
failures are injected through environment variables, which the workers inherit.
"""

from __future__ import annotations

import json
import os
import zlib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from scenegrasp.config import ConfigError, compose_config
from scenegrasp.objects.canonical import MeshError, canonicalize
from scenegrasp.objects.categories import get_category
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.tasks.generate_objects import (
    BUILD_RETRIES,
    MANIFEST_NAME,
    Backend,
    DatasetGenerationError,
    build_seed,
    generate_object_set,
    instance_seed,
    plan_instances,
)
from scenegrasp.utils.io import atomic_path

FAIL_ENV = "SCENEGRASP_TEST_FAIL_SEEDS"
CRASH_ENV = "SCENEGRASP_TEST_CRASH_SEEDS"
CALLS: list[int] = []  # seeds generated in this process (workers=0)


def _seeds(var: str) -> set[int]:
    return {int(s) for s in os.environ.get(var, "").split(",") if s}


def fake_generate(category: str, seed: int) -> trimesh.Trimesh:
    CALLS.append(seed)
    if seed in _seeds(FAIL_ENV):
        raise MeshError(f"fake: {category} seed {seed} is not watertight")
    if seed in _seeds(CRASH_ENV):
        os._exit(3)  # a segfault, as far as the parent can tell
    rng = np.random.default_rng(seed)
    return canonicalize(trimesh.creation.box(extents=rng.uniform(0.3, 1.0, 3)))


def fake_parameters(category: str, seed: int) -> dict:
    return {"category": category, "aspect": float(np.random.default_rng(seed).uniform())}


def fake_write_mesh(root, split: str, synset: str, model_id: str, mesh: trimesh.Trimesh) -> Path:
    path = Path(root) / split / get_category(synset).synset / model_id / "model.obj"
    with atomic_path(path) as tmp:
        mesh.export(tmp, file_type="obj")
    return path


class FakeLabeller:
    def __init__(self, n_points: int) -> None:
        self.n_points = n_points

    def label(self, mesh, scales, seed, meta):
        pts, _ = trimesh.sample.sample_surface(mesh, self.n_points, seed=seed)
        n = len(pts)
        rng = np.random.default_rng(seed)
        out = []
        for s in scales:
            ok = rng.uniform(size=n) < 0.5
            out.append(
                GraspLabels(
                    points=pts,
                    normals=np.tile([0.0, 0.0, 1.0], (n, 1)),
                    success=ok,
                    approach=np.tile([1.0, 0.0, 0.0], (n, 1)),
                    baseline=np.tile([0.0, 0.0, -1.0], (n, 1)),
                    width=np.full(n, 0.02),
                    width_bin=np.full(n, 2),
                    free_angles=np.full(n, 3),
                    scale=float(s),
                    meta=dict(meta),
                )
            )
        return out


def fake_make_labeller(config: dict) -> FakeLabeller:
    return FakeLabeller(min(int(config["n_points"]), 32))


FAKE = Backend(fake_generate, fake_parameters, fake_write_mesh, fake_make_labeller)


def _cfg(tmp_path: Path, *overrides: str):
    return compose_config(
        "generate_objects",
        [
            "objects=tiny",
            f"out_dir={tmp_path / 'set'}",
            "workers=0",
            "preview.enabled=false",
            *overrides,
        ],
        output_dir=tmp_path / "run",
    )


def _manifest(out: Path) -> dict:
    return json.loads((out / MANIFEST_NAME).read_text())


def _all_files(out: Path) -> list[Path]:
    return sorted(p for p in out.rglob("*") if p.is_file())


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch):
    monkeypatch.delenv(FAIL_ENV, raising=False)
    monkeypatch.delenv(CRASH_ENV, raising=False)
    CALLS.clear()


def test_plan_ids_seeds_and_scales():
    tasks = plan_instances(
        {
            "categories": ["mug", "bowl"],
            "instances": {"train": 2, "val": 1, "test": 0},
            "scales_per_instance": 3,
            "scale_distribution": "stratified",
            "base_seed": 7,
            "distractors": {"train": 1, "val": 0, "test": 0},
        },
        label_distractors=False,
    )
    ids = [t.instance_id for t in tasks]
    assert ids == [
        "mug_train_0000",
        "mug_train_0001",
        "bowl_train_0000",
        "bowl_train_0001",
        "distractor_train_0000",
        "mug_val_0000",
        "bowl_val_0000",
    ]
    for t in tasks:
        assert (
            t.seed == zlib.crc32(f"7/{t.instance_id}".encode()) == instance_seed(7, t.instance_id)
        )
        lo, hi = get_category(t.category).scale_range
        assert len(t.scales) == 3 and list(t.scales) == sorted(t.scales)
        assert all(lo <= s <= hi for s in t.scales)
        # stratified: one scale in each third of the range
        edges = np.linspace(lo, hi, 4)
        assert all(edges[k] <= s <= edges[k + 1] for k, s in enumerate(t.scales))
    distractor = tasks[4]
    assert distractor.distractor and not distractor.label and distractor.synset == "distractor"
    assert tasks[0].mesh_relpath == "obj_models/train/03797390/mug_train_0000/model.obj"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("objects.categories=[mug,spoon]", "unknown category 'spoon'"),
        ("objects.categories=[mug,mug]", "twice"),
        ("objects.instances.train=-1", "non-negative"),
        ("objects.scales_per_instance=0", "positive"),
        ("objects.scale_distribution=gaussian", "scale_distribution"),
        ("workers=-2", "workers"),
    ],
)
def test_bad_settings_are_refused(tmp_path, override, message):
    with pytest.raises(ConfigError, match=message):
        generate_object_set(_cfg(tmp_path, override), backend=FAKE)


def test_layout_manifest_and_no_temp_files(tmp_path):
    out = generate_object_set(_cfg(tmp_path), backend=FAKE)
    assert out == (tmp_path / "set").resolve()
    manifest = _manifest(out)
    assert manifest["kind"] == "scenegrasp.object_set" and manifest["format_version"] == 1
    assert len(manifest["config_hash"]) == 16
    assert manifest["summary"] == {"planned": 9, "ok": 9, "failed": 0, "pending": 0,
                                   "rebuilt_from_derived_seed": 0}  # fmt: skip
    items = {it["instance_id"]: it for it in manifest["items"]}
    mug = items["mug_train_0001"]
    assert mug["category"] == "mug" and mug["split"] == "train" and mug["synset"] == "03797390"
    assert mug["seed"] == instance_seed(0, "mug_train_0001")
    assert mug["parameters"] == fake_parameters("mug", mug["seed"])
    assert len(mug["scales"]) == 2 and mug["status"] == "ok" and mug["error"] is None
    assert mug["files"]["mesh"] == "obj_models/train/03797390/mug_train_0001/model.obj"
    assert mug["files"]["labels"] == [
        f"grasp_labels/train/03797390/mug_train_0001/scale_{k}.npz" for k in range(2)
    ]
    assert 0.0 <= mug["graspable_fraction"] <= 1.0 and mug["seconds"] >= 0
    for k, rel in enumerate(mug["files"]["labels"]):
        labels = GraspLabels.load(out / rel)
        assert labels.scale == pytest.approx(mug["scales"][k])
        assert labels.meta["instance_id"] == "mug_train_0001"
        assert labels.meta["config_hash"] == manifest["config_hash"]
    # distractors: meshes only, synset folder "distractor"
    dis = items["distractor_train_0000"]
    assert dis["files"]["labels"] == [] and dis["graspable_fraction"] is None
    assert (out / "obj_models/train/distractor/distractor_train_0000/model.obj").is_file()
    assert not (out / "grasp_labels/train/distractor").exists()
    # splits by instance
    assert (out / "obj_models/test/02880940/bowl_test_0000/model.obj").is_file()
    # resolved config next to the outputs, and nothing half-written or locked
    saved = (out / "config.yaml").read_text()
    assert "${" not in saved and "categories" in saved
    assert not [p for p in _all_files(out) if p.name.startswith(".")]
    umask = os.umask(0)
    os.umask(umask)
    assert (out / MANIFEST_NAME).stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


def test_labelled_distractors(tmp_path):
    out = generate_object_set(_cfg(tmp_path, "label_distractors=true"), backend=FAKE)
    assert (out / "grasp_labels/train/distractor/distractor_train_0000/scale_1.npz").is_file()


def test_same_config_gives_same_files(tmp_path):
    a = generate_object_set(_cfg(tmp_path / "a"), backend=FAKE)
    b = generate_object_set(_cfg(tmp_path / "b"), backend=FAKE)

    def strip(m):
        return [{k: v for k, v in it.items() if k != "seconds"} for it in m["items"]]

    assert strip(_manifest(a)) == strip(_manifest(b))
    assert _manifest(a)["config_hash"] == _manifest(b)["config_hash"]


def test_resume_redoes_only_what_is_missing(tmp_path):
    cfg = _cfg(tmp_path)
    out = generate_object_set(cfg, backend=FAKE)
    first = {p: p.stat().st_mtime_ns for p in _all_files(out)}
    seeds = {it["instance_id"]: it["seed"] for it in _manifest(out)["items"]}

    # a kill mid-instance: one label file missing, a temp file left elsewhere, one finished
    # instance whose manifest update never happened
    (out / "grasp_labels/train/03797390/mug_train_0000/scale_1.npz").unlink()
    tmp_left = out / "grasp_labels/val/02880940/bowl_val_0000/.scale_0.k1ll3d.npz"
    tmp_left.write_bytes(b"partial")
    manifest = _manifest(out)
    manifest["items"] = [it for it in manifest["items"] if it["instance_id"] != "bowl_test_0000"]
    (out / MANIFEST_NAME).write_text(json.dumps(manifest))
    # and a corrupt (truncated) label file
    corrupt = out / "grasp_labels/train/02880940/bowl_train_0001/scale_0.npz"
    corrupt.write_bytes(corrupt.read_bytes()[:50])

    CALLS.clear()
    generate_object_set(cfg, backend=FAKE)
    redone = {"mug_train_0000", "bowl_test_0000", "bowl_train_0001"}
    assert sorted(CALLS) == sorted(seeds[i] for i in redone)
    assert not tmp_left.exists()
    assert _manifest(out)["summary"]["ok"] == 9
    for path, mtime in first.items():
        if path.suffix in (".obj", ".npz") and not any(i in str(path) for i in redone):
            assert path.stat().st_mtime_ns == mtime, f"{path} was rewritten"
    GraspLabels.load(corrupt)

    CALLS.clear()
    generate_object_set(cfg, backend=FAKE)  # complete: nothing to do
    assert CALLS == []


def test_other_config_is_refused_unless_overwrite(tmp_path):
    out = generate_object_set(_cfg(tmp_path), backend=FAKE)
    old_hash = _manifest(out)["config_hash"]
    with pytest.raises(ConfigError, match=r"another config.*objects\.base_seed.*overwrite=true"):
        generate_object_set(_cfg(tmp_path, "objects.base_seed=1"), backend=FAKE)
    with pytest.raises(ConfigError, match=r"labeller\.n_points"):
        generate_object_set(_cfg(tmp_path, "labeller.n_points=100"), backend=FAKE)
    # settings that do not change the files do not count
    generate_object_set(_cfg(tmp_path, "workers=0", "threads_per_worker=2"), backend=FAKE)

    generate_object_set(_cfg(tmp_path, "objects.base_seed=1", "overwrite=true"), backend=FAKE)
    manifest = _manifest(out)
    assert manifest["config_hash"] != old_hash
    assert manifest["items"][0]["seed"] == instance_seed(1, manifest["items"][0]["instance_id"])


def test_foreign_out_dir_is_refused(tmp_path):
    (tmp_path / "set" / "obj_models" / "train").mkdir(parents=True)
    with pytest.raises(ConfigError, match="not a scenegrasp object set"):
        generate_object_set(_cfg(tmp_path, "overwrite=true"), backend=FAKE)


def test_busy_out_dir_is_refused_and_stale_lock_taken(tmp_path):
    import socket

    out = tmp_path / "set"
    out.mkdir()
    lock = out / ".lock"
    lock.write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))
    with pytest.raises(ConfigError, match="in use by another scenegrasp job"):
        generate_object_set(_cfg(tmp_path), backend=FAKE)
    lock.write_text(json.dumps({"pid": 2**22 + 12345, "host": socket.gethostname()}))
    generate_object_set(_cfg(tmp_path), backend=FAKE)
    assert not lock.exists()


def test_failure_is_recorded_and_the_job_goes_on(tmp_path, monkeypatch):
    bad = instance_seed(0, "bowl_train_0001")
    attempts = [build_seed(bad, k) for k in range(BUILD_RETRIES + 1)]
    assert len(set(attempts)) == len(attempts) and attempts[0] == bad
    monkeypatch.setenv(FAIL_ENV, ",".join(map(str, attempts)))
    cfg = _cfg(tmp_path)
    with pytest.raises(DatasetGenerationError, match=r"1 of 9 instances failed") as info:
        generate_object_set(cfg, backend=FAKE)
    assert "bowl_train_0001: MeshError" in str(info.value)
    out = tmp_path / "set"
    manifest = _manifest(out)
    assert manifest["summary"] == {"planned": 9, "ok": 8, "failed": 1, "pending": 0,
                                   "rebuilt_from_derived_seed": 0}  # fmt: skip
    item = next(it for it in manifest["items"] if it["instance_id"] == "bowl_train_0001")
    assert item["status"] == "error" and item["error"].startswith("MeshError: fake")
    assert [f["seed"] for f in item["build_failures"]] == attempts
    assert "traceback" in item
    assert not (out / "obj_models/train/02880940/bowl_train_0001").exists()

    # fixed: the rerun retries only the failed instance
    monkeypatch.delenv(FAIL_ENV)
    CALLS.clear()
    generate_object_set(cfg, backend=FAKE)
    assert CALLS == [bad]
    assert _manifest(out)["summary"]["failed"] == 0


def test_an_instance_that_does_not_build_is_rebuilt_from_a_derived_seed(tmp_path, monkeypatch):
    bad = instance_seed(0, "bowl_train_0001")
    monkeypatch.setenv(FAIL_ENV, f"{bad},{build_seed(bad, 1)}")
    cfg = _cfg(tmp_path)
    generate_object_set(cfg, backend=FAKE)  # no error: the third seed builds
    out = tmp_path / "set"
    manifest = _manifest(out)
    assert manifest["summary"]["ok"] == 9 and manifest["summary"]["rebuilt_from_derived_seed"] == 1
    item = next(it for it in manifest["items"] if it["instance_id"] == "bowl_train_0001")
    assert item["seed"] == bad and item["build_seed"] == build_seed(bad, 2)
    assert [f["seed"] for f in item["build_failures"]] == [bad, build_seed(bad, 1)]
    assert item["parameters"] == fake_parameters("bowl", build_seed(bad, 2))
    ok = next(it for it in manifest["items"] if it["instance_id"] == "bowl_train_0000")
    assert ok["build_seed"] == ok["seed"] and ok["build_failures"] == []
    # the mesh on disk is the derived seed's, and a rerun keeps it
    written = trimesh.load(
        out / "obj_models/train/02880940/bowl_train_0001/model.obj", force="mesh"
    )
    np.testing.assert_allclose(written.extents, fake_generate("bowl", build_seed(bad, 2)).extents,
                               atol=1e-5)  # fmt: skip
    CALLS.clear()
    generate_object_set(cfg, backend=FAKE)
    assert CALLS == []


def test_labeller_contract_violation_is_an_instance_error(tmp_path):
    def short_labeller(config):  # in-process only (workers=0), so a closure is fine
        class Short(FakeLabeller):
            def label(self, mesh, scales, seed, meta):
                return super().label(mesh, scales[:1], seed, meta)

        return Short(8)

    backend = Backend(fake_generate, fake_parameters, fake_write_mesh, short_labeller)
    with pytest.raises(DatasetGenerationError) as info:
        generate_object_set(_cfg(tmp_path, "objects.distractors.train=0"), backend=backend)
    assert len(info.value.failures) == 8
    assert "1 label sets for 2 scales" in info.value.failures[0]["error"]


def test_worker_processes_and_a_crashing_worker(tmp_path, monkeypatch):
    crash = instance_seed(0, "mug_val_0000")
    monkeypatch.setenv(CRASH_ENV, str(crash))
    serial = generate_object_set(_cfg(tmp_path / "serial", f"objects.base_seed={1}"), backend=FAKE)
    with pytest.raises(DatasetGenerationError) as info:
        generate_object_set(
            _cfg(tmp_path, "workers=2", "objects.distractors.train=0"), backend=FAKE
        )
    [failure] = info.value.failures
    assert failure["instance_id"] == "mug_val_0000"
    assert failure["error"].startswith("WorkerCrashed")
    manifest = _manifest(tmp_path / "set")
    assert manifest["summary"] == {"planned": 8, "ok": 7, "failed": 1, "pending": 0,
                                   "rebuilt_from_derived_seed": 0}  # fmt: skip
    assert not [p for p in _all_files(tmp_path / "set") if p.name.startswith(".")]
    assert _manifest(serial)["summary"]["ok"] == 9


def test_parallel_matches_serial(tmp_path):
    a = generate_object_set(_cfg(tmp_path / "a"), backend=FAKE)
    b = generate_object_set(_cfg(tmp_path / "b", "workers=2"), backend=FAKE)
    for item_a, item_b in zip(_manifest(a)["items"], _manifest(b)["items"], strict=True):
        assert item_a["instance_id"] == item_b["instance_id"]
        assert item_a["scales"] == item_b["scales"]
        assert item_a["graspable_fraction"] == item_b["graspable_fraction"]
