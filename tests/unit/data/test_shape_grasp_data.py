"""Stage-1 data: items and batches of the contract, determinism, instance splits, errors."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from scenegrasp.data.shape_grasp import (
    BATCH_KEYS,
    EpochSampler,
    ShapeGraspDataModule,
    ShapeGraspDataset,
    assert_disjoint_instances,
)
from scenegrasp.objects.grasp_labels import GraspLabels

CLASS_ID = {"can": 4, "mug": 6}


def _class_of(instance_id: str) -> int:
    return CLASS_ID[instance_id.split("_", 1)[0]]


def test_items_follow_the_contract(tiny_object_set, tiny_object_set_spec):
    scales = tiny_object_set_spec["scales"]
    ds = ShapeGraspDataset(tiny_object_set, "train", n_points=64)
    assert len(ds) == 2 * 2 * 2  # categories x instances x scales
    assert ds.categories == ["can", "mug"] and len(ds.instance_ids) == 4
    for i in range(len(ds)):
        item = ds[i]
        assert set(item) == set(BATCH_KEYS)
        assert item["points"].shape == item["gt_points"].shape == (64, 3)
        for key in ("gt_approach", "gt_baseline"):
            assert item[key].shape == (64, 3) and item[key].dtype == torch.float32
        for key in ("gt_success", "gt_width"):
            assert item[key].shape == (64,) and item[key].dtype == torch.float32
        assert item["gt_width_bin"].dtype == torch.int64 and item["gt_width_bin"].shape == (64,)
        assert item["points"].dtype == torch.float32 and torch.equal(
            item["points"], item["gt_points"]
        )
        assert item["scale"].dtype == torch.float32 and item["scale"].shape == ()
        assert item["category"].dtype == torch.int64
        assert int(item["category"]) == _class_of(item["instance_id"])
        assert float(item["scale"]) == pytest.approx(scales[i % 2])  # scale_0, scale_1
        assert set(item["gt_success"].unique().tolist()) <= {0.0, 1.0}
        assert item["gt_width_bin"].min() >= -1 and item["gt_width_bin"].max() < 10

        # the item's points are distinct rows of its label file, with their own labels
        labels = GraspLabels.load(ds.path(i))
        rows = {tuple(p): j for j, p in enumerate(labels.points.tolist())}
        picked = [rows[tuple(p)] for p in item["gt_points"].tolist()]
        assert len(set(picked)) == 64  # without replacement
        np.testing.assert_array_equal(item["gt_success"].numpy(), labels.success[picked])
        np.testing.assert_array_equal(item["gt_baseline"].numpy(), labels.baseline[picked])
        np.testing.assert_array_equal(item["gt_width_bin"].numpy(), labels.width_bin[picked])
        np.testing.assert_array_equal(item["gt_width"].numpy(), labels.width[picked])


def test_sampling_is_deterministic_per_seed_epoch_and_index(tiny_object_set, tiny_object_set_spec):
    n_file = tiny_object_set_spec["n_points"]
    ds = ShapeGraspDataset(tiny_object_set, "train", n_points=32, seed=7)
    again = ShapeGraspDataset(tiny_object_set, "train", n_points=32, seed=7)
    other_seed = ShapeGraspDataset(tiny_object_set, "train", n_points=32, seed=8)
    a = ds[(3, 5)]["gt_points"]
    _ = [again[(3, i)] for i in (7, 6, 0)]  # load order does not matter
    assert torch.equal(again[(3, 5)]["gt_points"], a)
    assert not torch.equal(ds[(4, 5)]["gt_points"], a)
    assert not torch.equal(other_seed[(3, 5)]["gt_points"], a)
    assert torch.equal(ds[5]["gt_points"], ds[(0, 5)]["gt_points"])  # int key: epoch 0
    ds.set_epoch(3)
    assert torch.equal(ds[5]["gt_points"], a)
    # n_points = all of the file's points: a permutation of them
    full = ShapeGraspDataset(tiny_object_set, "train", n_file)[(0, 1)]["gt_points"]
    file_points = torch.from_numpy(GraspLabels.load(ds.path(1)).points)
    assert not torch.equal(full, file_points)
    assert torch.equal(full[full[:, 0].argsort()], file_points[file_points[:, 0].argsort()])
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_epoch_sampler_shuffles_per_epoch_reproducibly():
    sampler = EpochSampler(10, seed=1)
    first = list(sampler)
    assert sorted(i for _, i in first) == list(range(10)) and {e for e, _ in first} == {0}
    assert list(EpochSampler(10, seed=1)) == first
    sampler.set_epoch(1)
    second = list(sampler)
    assert {e for e, _ in second} == {1} and [i for _, i in second] != [i for _, i in first]
    assert [i for _, i in EpochSampler(4, shuffle=False)] == [0, 1, 2, 3]


def test_too_few_points_in_a_file_is_a_clear_error(tiny_object_set, tiny_object_set_spec):
    n = tiny_object_set_spec["n_points"] + 1
    with pytest.raises(ValueError, match=f"holds {n - 1} labelled points, fewer than n_points={n}"):
        ShapeGraspDataset(tiny_object_set, "train", n_points=n)


def test_categories_and_augment(tiny_object_set):
    mugs = ShapeGraspDataset(tiny_object_set, "train", n_points=16, categories=["mug"])
    assert len(mugs) == 4 and all(i.startswith("mug_") for i in mugs.instance_ids)
    assert all(int(mugs[i]["category"]) == 6 for i in range(len(mugs)))
    with pytest.raises(ValueError, match="unknown category"):
        ShapeGraspDataset(tiny_object_set, "train", n_points=16, categories=["teapot"])
    with pytest.raises(FileNotFoundError, match="no grasp label files"):
        ShapeGraspDataset(tiny_object_set, "train", n_points=16, categories=["laptop"])
    plain = ShapeGraspDataset(tiny_object_set, "train", n_points=16)
    jittered = ShapeGraspDataset(tiny_object_set, "train", n_points=16, augment=True)
    p, j = plain[(2, 3)], jittered[(2, 3)]
    assert torch.equal(p["gt_points"], j["gt_points"]) and torch.equal(p["points"], j["gt_points"])
    delta = (j["points"] - j["gt_points"]).abs()
    assert 0 < delta.max() < 0.02


def test_datamodule_batches(tiny_object_set):
    dm = ShapeGraspDataModule(tiny_object_set, batch_size=3, n_points=32, seed=0)
    dm.setup("fit")
    loader = dm.train_dataloader()
    batches = list(loader)
    assert [len(b["instance_id"]) for b in batches] == [3, 3, 2]
    batch = batches[0]
    assert set(batch) == set(BATCH_KEYS)
    shapes = {
        "points": (3, 32, 3), "scale": (3,), "category": (3,), "gt_points": (3, 32, 3),
        "gt_success": (3, 32), "gt_approach": (3, 32, 3), "gt_baseline": (3, 32, 3),
        "gt_width": (3, 32), "gt_width_bin": (3, 32),
    }  # fmt: skip
    for key, shape in shapes.items():
        assert batch[key].shape == shape, key
        expected = torch.int64 if key in ("category", "gt_width_bin") else torch.float32
        assert batch[key].dtype == expected, key
    assert all(isinstance(i, str) for i in batch["instance_id"])
    assert batch["category"].tolist() == [_class_of(i) for i in batch["instance_id"]]
    seen = sorted(i for b in batches for i in b["instance_id"])
    assert seen == sorted(dm.datasets["train"].instance_ids * 2)  # every (instance, scale) once

    # the same seed gives the same epoch; the next epoch is shuffled and sampled anew
    again = ShapeGraspDataModule(tiny_object_set, batch_size=3, n_points=32, seed=0)
    again.setup("fit")
    assert torch.equal(next(iter(again.train_dataloader()))["points"], batch["points"])
    loader.sampler.set_epoch(1)  # what Lightning does before each epoch
    assert not torch.equal(next(iter(loader))["points"], batch["points"])

    val = list(dm.val_dataloader())
    assert sum(len(b["instance_id"]) for b in val) == 4
    assert torch.equal(next(iter(dm.val_dataloader()))["points"], val[0]["points"])  # fixed
    dm.setup("test")
    assert {i for b in dm.test_dataloader() for i in b["instance_id"]} == {
        "can_test_0000",
        "mug_test_0000",
    }
    assert not loader.persistent_workers and not loader.pin_memory


def test_workers_load_the_same_batches(tiny_object_set):
    def first(workers: int) -> dict:
        dm = ShapeGraspDataModule(tiny_object_set, batch_size=4, n_points=16, num_workers=workers)
        dm.setup("fit")
        loader = dm.train_dataloader()
        assert loader.persistent_workers == (workers > 0)
        return next(iter(loader))

    a, b = first(0), first(1)
    assert a["instance_id"] == b["instance_id"] and torch.equal(a["points"], b["points"])


def test_instance_splits_must_be_disjoint(tiny_object_set, tmp_path):
    splits = [ShapeGraspDataset(tiny_object_set, s, n_points=8) for s in ("train", "val", "test")]
    assert_disjoint_instances(*splits)
    assert_disjoint_instances(["a", "b"], ["c"], None)
    with pytest.raises(ValueError, match=r"train and test share 1 instance.*mug_0003"):
        assert_disjoint_instances(["mug_0001", "mug_0003"], ["mug_0002"], ["mug_0003"])

    # a set whose val split repeats a training instance is refused by setup
    root = tmp_path / "leaky"
    shutil.copytree(tiny_object_set, root)
    for tree in ("obj_models", "grasp_labels"):
        src = next((root / tree / "train").glob("*/can_train_0000"))
        shutil.copytree(src, root / tree / "val" / src.parent.name / src.name)
    dm = ShapeGraspDataModule(root, batch_size=2, n_points=8)
    with pytest.raises(ValueError, match=r"splits train and val share 1.*can_train_0000"):
        dm.setup("fit")


def test_missing_root_or_split_says_how_to_make_one(tiny_object_set, tmp_path):
    with pytest.raises(FileNotFoundError, match=r"not found.*scenegrasp generate objects"):
        ShapeGraspDataModule(tmp_path / "nowhere", batch_size=2).setup("fit")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"no obj_models.*scenegrasp generate objects"):
        ShapeGraspDataset(tmp_path / "empty", "train", n_points=8)
    dm = ShapeGraspDataModule(tiny_object_set, batch_size=2, n_points=8, val_split="real_val")
    with pytest.raises(FileNotFoundError, match=r"split 'real_val' not found.*generate objects"):
        dm.setup("fit")
    no_val = ShapeGraspDataModule(tiny_object_set, batch_size=2, n_points=8, val_split=None)
    no_val.setup("fit")
    assert no_val.val_dataloader() == []


@pytest.mark.filterwarnings("ignore:The .train_dataloader. does not have many workers")
@pytest.mark.filterwarnings("ignore:You passed in a .val_dataloader. but have no .validation_step.")
def test_lightning_advances_the_epoch_of_the_training_sampler(tiny_object_set):
    """A real ``Trainer.fit``: Lightning's ``set_epoch`` reaches the sampler, so epochs differ."""
    import lightning.pytorch as pl

    seen: list[tuple[int, torch.Tensor]] = []

    class Probe(pl.LightningModule):
        def __init__(self) -> None:
            super().__init__()
            self.layer = torch.nn.Linear(3, 1)

        def training_step(self, batch, batch_idx):
            seen.append((self.current_epoch, batch["points"].clone()))
            return self.layer(batch["points"]).mean()

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.0)

    dm = ShapeGraspDataModule(tiny_object_set, batch_size=4, n_points=16, seed=3, val_split=None)
    trainer = pl.Trainer(
        max_epochs=2,
        limit_train_batches=1,
        limit_val_batches=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator="cpu",
    )
    trainer.fit(Probe(), datamodule=dm)
    assert [e for e, _ in seen] == [0, 1]
    assert not torch.equal(seen[0][1], seen[1][1])
    sampler = EpochSampler(len(dm.datasets["train"]), seed=3)
    for epoch, points in seen:
        sampler.set_epoch(epoch)
        keys = list(sampler)[:4]
        expected = torch.stack([dm.datasets["train"][k]["points"] for k in keys])
        assert torch.equal(points, expected)
