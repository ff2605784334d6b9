"""Stage-2 data: items, batches, augmentation, determinism, datamodule config, embeddings."""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torch.utils.data import DataLoader

from scenegrasp.data.scene_data import (
    AugmentConfig,
    SceneDataModule,
    SceneTargetDataset,
    jitter_color,
    load_embeddings,
    load_embeddings_meta,
    save_embeddings,
)
from scenegrasp.data.scene_targets import SceneTargetConfig
from scenegrasp.data.shape_grasp import EpochSampler
from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame, NocsInstance

E, M = 4, 5
SHAPE = (48, 64)
K = np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]])


def _frame(index: int, *, clean: bool = True) -> NocsFrame:
    rng = np.random.default_rng(index)
    mask = np.full(SHAPE, BACKGROUND_ID, dtype=np.uint8)
    mask[4:28, 4 + index : 30 + index] = 1
    mask[24:46, 36:60] = 2
    instances = [
        NocsInstance(
            k,
            cls,
            f"model_{k}",
            rotation=np.eye(3),
            translation=np.array([0.05 * k, 0.0, 0.9]),
            scale=0.2,
        )
        for k, cls in ((1, 3), (2, 6))
    ]
    depth_clean = np.full(SHAPE, 0.9, dtype=np.float32)
    return NocsFrame(
        color=rng.integers(20, 230, (*SHAPE, 3), dtype=np.uint8),
        depth=depth_clean + np.float32(0.01),
        mask=mask,
        coord=None,
        intrinsics=K,
        instances=instances,
        depth_clean=depth_clean if clean else None,
        frame_id=f"test/0000/{index:04d}",
    )


FRAMES = [_frame(i) for i in range(3)]
EMBEDDINGS = {f"model_{k}": np.full(E, float(k), dtype=np.float32) for k in (1, 2)}
TARGET = SceneTargetConfig(embedding_dim=E, max_instances=M)
TARGET_KEYS = (
    "heatmap", "segmentation", "depth_target", "embedding", "pose", "field_mask",
    "embedding_mask", "field_heatmap", "instance_map", "nocs", "nocs_mask",
)  # fmt: skip
GT_KEYS = (
    "gt_inst_id", "gt_class_id", "gt_rotation", "gt_rotation_raw", "gt_translation", "gt_scale",
    "gt_size", "gt_centre_px", "gt_handle_visible", "gt_valid", "gt_embedding_valid",
)  # fmt: skip


def _noise(depth, rng):
    return depth + rng.normal(0.0, 0.01, depth.shape).astype(np.float32)


def _dataset(augment=None, seed=0, depth_noise=None, frames=FRAMES):
    return SceneTargetDataset(
        frames, EMBEDDINGS, TARGET, augment=augment, seed=seed, depth_noise=depth_noise
    )


def _assert_targets_equal(a, b):
    for key in (*TARGET_KEYS, *GT_KEYS, "intrinsics"):
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, equal_nan=True)


# --------------------------------------------------------------------------------------------
# Items and batches
# --------------------------------------------------------------------------------------------


def test_item_tensors_have_the_documented_shapes_and_dtypes():
    item = _dataset()[0]
    h, w = SHAPE
    expected = {
        "rgb": ((3, h, w), torch.float32),
        "depth": ((1, h, w), torch.float32),
        "heatmap": ((1, h, w), torch.float32),
        "segmentation": ((h, w), torch.int64),
        "depth_target": ((1, h, w), torch.float32),
        "embedding": ((E, h // 8, w // 8), torch.float32),
        "pose": ((13, h // 8, w // 8), torch.float32),
        "field_mask": ((h // 8, w // 8), torch.bool),
        "embedding_mask": ((h // 8, w // 8), torch.bool),
        "field_heatmap": ((1, h // 8, w // 8), torch.float32),
        "instance_map": ((h // 8, w // 8), torch.int64),
        "nocs": ((3, h, w), torch.float32),
        "nocs_mask": ((h, w), torch.bool),
        "gt_inst_id": ((M,), torch.int64),
        "gt_class_id": ((M,), torch.int64),
        "gt_rotation": ((M, 3, 3), torch.float32),
        "gt_rotation_raw": ((M, 3, 3), torch.float32),
        "gt_translation": ((M, 3), torch.float32),
        "gt_scale": ((M,), torch.float32),
        "gt_size": ((M, 3), torch.float32),
        "gt_centre_px": ((M, 2), torch.float32),
        "gt_handle_visible": ((M,), torch.int8),
        "gt_valid": ((M,), torch.bool),
        "gt_embedding_valid": ((M,), torch.bool),
        "intrinsics": ((3, 3), torch.float32),
    }
    assert set(item) == {*expected, "frame_id"}
    for key, (shape, dtype) in expected.items():
        assert tuple(item[key].shape) == shape and item[key].dtype == dtype, key
    assert item["frame_id"] == "test/0000/0000"
    assert 0.0 <= float(item["rgb"].min()) and float(item["rgb"].max()) <= 1.0
    np.testing.assert_allclose(
        item["rgb"].numpy().transpose(1, 2, 0), FRAMES[0].color / 255.0, atol=1e-6
    )
    np.testing.assert_array_equal(item["depth"][0].numpy(), FRAMES[0].depth)
    np.testing.assert_array_equal(item["depth_target"][0].numpy(), FRAMES[0].depth_clean)
    np.testing.assert_array_equal(item["gt_class_id"].numpy(), [3, 6, -1, -1, -1])
    assert item["embedding_mask"].any() and torch.equal(item["embedding_mask"], item["field_mask"])


def test_default_collate_makes_a_batch_of_two():
    batch = next(iter(DataLoader(_dataset(augment=AugmentConfig()), batch_size=2)))
    assert batch["rgb"].shape == (2, 3, *SHAPE) and batch["pose"].shape == (2, 13, 6, 8)
    assert batch["gt_rotation"].shape == (2, M, 3, 3) and batch["gt_valid"].dtype == torch.bool
    assert batch["frame_id"] == ["test/0000/0000", "test/0000/0001"]


def test_epoch_keys_and_integer_keys_agree():
    ds = _dataset(augment=AugmentConfig())
    ds.set_epoch(3)
    torch.testing.assert_close(ds[1]["rgb"], ds[(3, 1)]["rgb"], rtol=0, atol=0)
    with pytest.raises(IndexError):
        ds[3]


# --------------------------------------------------------------------------------------------
# Augmentation
# --------------------------------------------------------------------------------------------


def test_augmentation_changes_rgb_only_and_is_deterministic_per_seed_epoch_index():
    plain, aug = _dataset(), _dataset(augment=AugmentConfig())
    a = aug[(2, 1)]
    assert not torch.equal(a["rgb"], plain[1]["rgb"])
    assert 0.0 <= float(a["rgb"].min()) and float(a["rgb"].max()) <= 1.0
    _assert_targets_equal(a, plain[1])
    torch.testing.assert_close(a["depth"], plain[1]["depth"], rtol=0, atol=0)  # no noise model
    again = _dataset(augment=AugmentConfig())[(2, 1)]
    torch.testing.assert_close(a["rgb"], again["rgb"], rtol=0, atol=0)
    for other in (aug[(3, 1)], _dataset(augment=AugmentConfig(), seed=1)[(2, 1)]):
        assert not torch.equal(a["rgb"], other["rgb"])


def test_neutral_or_disabled_augmentation_leaves_rgb_alone():
    plain = _dataset()[0]["rgb"]
    neutral = AugmentConfig(brightness=(1, 1), contrast=(1, 1), saturation=(1, 1), hue=(0, 0))
    for cfg in (neutral, AugmentConfig(enabled=False), AugmentConfig(color_probability=0.0)):
        torch.testing.assert_close(_dataset(augment=cfg)[0]["rgb"], plain, rtol=0, atol=0)


@pytest.mark.parametrize("which", ["brightness", "contrast", "saturation", "hue"])
def test_each_jitter_changes_the_image(which):
    neutral = {"brightness": (1, 1), "contrast": (1, 1), "saturation": (1, 1), "hue": (0, 0)}
    neutral[which] = (0.1, 0.2) if which == "hue" else (1.3, 1.5)
    rgb = FRAMES[0].color.astype(np.float32) / 255
    out = jitter_color(rgb, np.random.default_rng(0), AugmentConfig(**neutral))
    assert out.dtype == np.float32 and out.shape == rgb.shape
    assert np.abs(out - rgb).mean() > 0.01 and out.min() >= 0 and out.max() <= 1


def test_depth_noise_draws_on_the_clean_depth_in_training_only():
    ds = _dataset(augment=AugmentConfig(), depth_noise=_noise)
    a = ds[(0, 2)]
    clean = torch.from_numpy(FRAMES[2].depth_clean)[None]
    residual = a["depth"] - clean
    assert 0.005 < float(residual.std()) < 0.015 and abs(float(residual.mean())) < 0.002
    torch.testing.assert_close(a["depth"], ds[(0, 2)]["depth"], rtol=0, atol=0)
    assert not torch.equal(a["depth"], ds[(1, 2)]["depth"])
    _assert_targets_equal(a, _dataset()[2])
    val = _dataset(augment=None, depth_noise=_noise)[2]
    np.testing.assert_array_equal(val["depth"][0].numpy(), FRAMES[2].depth)


def test_depth_noise_input_and_probability():
    observed = AugmentConfig(depth_noise_input="observed")
    a = _dataset(augment=observed, depth_noise=_noise)[0]
    assert abs(float((a["depth"][0] - torch.from_numpy(FRAMES[0].depth)).mean())) < 0.002
    no_clean = [_frame(0, clean=False)]
    b = _dataset(augment=AugmentConfig(), depth_noise=_noise, frames=no_clean)[0]
    np.testing.assert_array_equal(b["depth"][0].numpy(), no_clean[0].depth)
    never = _dataset(augment=AugmentConfig(depth_noise_probability=0.0), depth_noise=_noise)[0]
    np.testing.assert_array_equal(never["depth"][0].numpy(), FRAMES[0].depth)


def test_a_noise_model_must_keep_the_shape():
    with pytest.raises(ValueError, match="depth-noise model returned shape"):
        _dataset(augment=AugmentConfig(), depth_noise=lambda d, rng: d[1:])[0]


@pytest.mark.parametrize(
    "bad",
    [
        {"brightness": (1.5, 1.2)},
        {"saturation": (-0.1, 1.0)},
        {"hue": (-0.6, 0.1)},
        {"contrast": (0.9,)},
        {"color_probability": 1.5},
        {"depth_noise_input": "raw"},
    ],
)
def test_bad_augment_values_are_rejected(bad):
    with pytest.raises(ValueError, match=f"augment.{next(iter(bad))}"):
        AugmentConfig(**bad)


# --------------------------------------------------------------------------------------------
# Datamodule
# --------------------------------------------------------------------------------------------


def _module(tmp_path, monkeypatch, **kw):
    dm = SceneDataModule(tmp_path, target={"embedding_dim": E, "max_instances": M}, **kw)
    monkeypatch.setattr(dm, "_open_split", lambda split: FRAMES)
    return dm


def test_datamodule_config_typos_are_named():
    with pytest.raises(ValueError, match=r"'batchsize' \(did you mean 'batch_size'\?\)"):
        SceneDataModule.from_config({"_target_": "x", "root": "r", "batchsize": 4})
    with pytest.raises(TypeError, match="batchsize"):
        SceneDataModule("r", batchsize=4)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match=r"data.target has unknown keys 'strde'"):
        SceneDataModule("r", target=OmegaConf.create({"strde": 4}))
    with pytest.raises(ValueError, match=r"data.augment has unknown keys 'hue_range'"):
        SceneDataModule.from_config({"root": "r", "augment": {"hue_range": [0, 0.1]}})
    dm = SceneDataModule.from_config(OmegaConf.create({"root": "r", "target": {"stride": 4}}))
    assert dm.target.stride == 4 and dm.augment == AugmentConfig()


def test_datamodule_resamples_every_split_into_the_virtual_camera(tmp_path, monkeypatch):
    """Half the focal length about the image centre: half-size images and targets, the
    virtual K in the batch (what the checkpoint records), the same 3D poses."""
    camera = {"fx": 30.0, "fy": 30.0, "cx": 16.0, "cy": 12.0, "width": 32, "height": 24}
    plain, halved = _module(tmp_path, monkeypatch), _module(tmp_path, monkeypatch, camera=camera)
    for dm in (plain, halved):
        dm.setup("fit")
    for loader in ("train_dataloader", "val_dataloader"):
        a, b = (next(iter(getattr(dm, loader)())) for dm in (plain, halved))
        assert b["rgb"].shape[2:] == b["depth"].shape[2:] == (24, 32)
        assert b["pose"].shape[2:] == (3, 4)
        np.testing.assert_allclose(b["intrinsics"][0], [[30, 0, 16], [0, 30, 12], [0, 0, 1]])
        torch.testing.assert_close(b["gt_translation"], a["gt_translation"])
        torch.testing.assert_close(b["gt_valid"], a["gt_valid"])
        v = a["gt_valid"]  # u' = (u - 32) / 2 + 16, up to half a pixel of mask rounding
        assert (b["gt_centre_px"][v] - a["gt_centre_px"][v] / 2).abs().max() <= 0.5
    with pytest.raises(ValueError, match=r"data.camera must have exactly the keys"):
        SceneDataModule("r", camera={"fx": 30.0})


@dataclass
class _FakeNoiseConfig:
    enabled: bool = True
    sigma: float = 0.01


def _fake_apply_depth_noise(depth, rng, config, normals=None, intrinsics=None):
    return depth + np.float32(config.sigma)


def test_datamodule_builds_the_depth_noise_model_lazily(tmp_path, monkeypatch):
    fake = types.ModuleType("scenegrasp.scenes.noise")
    fake.DepthNoiseConfig = _FakeNoiseConfig  # type: ignore[attr-defined]
    fake.apply_depth_noise = _fake_apply_depth_noise  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "scenegrasp.scenes.noise", fake)
    with pytest.raises(ValueError, match=r"data.depth_noise has unknown keys 'sigmaa'"):
        SceneDataModule(tmp_path, depth_noise={"sigmaa": 1})
    assert SceneDataModule(tmp_path, depth_noise={"enabled": False}).depth_noise is None
    dm = _module(tmp_path, monkeypatch, depth_noise={"sigma": 0.25})
    dm.setup("fit")
    train, val = dm.datasets["train"], dm.datasets["val"]
    assert train.depth_noise is not None and val.depth_noise is None and val.augment is None
    np.testing.assert_allclose(train[0]["depth"][0].numpy(), FRAMES[0].depth_clean + 0.25)


def test_datamodule_over_a_written_root_with_the_real_noise_model(tmp_path):
    pytest.importorskip("scenegrasp.scenes.noise")
    pytest.importorskip("scenegrasp.nocs.root")
    from scenegrasp.nocs.io import write_frame

    synsets = {3: "02942699", 6: "03797390"}
    for split in ("train", "val"):
        for i in range(2):
            frame = _frame(i)
            for inst in frame.instances:
                inst.synset = synsets[inst.class_id]
            write_frame(frame, tmp_path / split / "00000" / f"{i:04d}")
    dm = SceneDataModule.from_config(
        {"root": str(tmp_path), "batch_size": 2, "depth_noise": {"random_dropout": 0.1},
         "target": {"embedding_dim": E, "max_instances": M}}
    )  # fmt: skip
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["rgb"].shape == (2, 3, *SHAPE) and batch["gt_valid"].sum() == 4
    dropped = (batch["depth"] == 0) & (batch["depth_target"] > 0)
    assert 0.02 < float(dropped.float().mean()) < 0.3
    val = next(iter(dm.val_dataloader()))
    assert not ((val["depth"] == 0) & (val["depth_target"] > 0)).any()


def test_datamodule_loaders_augment_the_training_split_only(tmp_path, monkeypatch):
    dm = _module(tmp_path, monkeypatch, batch_size=2, seed=5)
    dm.setup("fit")
    train, val = dm.train_dataloader(), dm.val_dataloader()
    assert isinstance(train.sampler, EpochSampler) and train.sampler.seed == 5
    plain = _dataset()
    batch = next(iter(val))
    for k in range(2):
        torch.testing.assert_close(batch["rgb"][k], plain[k]["rgb"], rtol=0, atol=0)
    batch = next(iter(train))
    order = list(EpochSampler(3, seed=5))[:2]
    for k, (_, index) in enumerate(order):
        assert batch["frame_id"][k] == FRAMES[index].frame_id
        assert not torch.equal(batch["rgb"][k], plain[index]["rgb"])
    with pytest.raises(ValueError, match="no test split"):
        dm.test_dataloader()


def test_datamodule_reads_and_checks_the_embeddings(tmp_path, monkeypatch):
    missing = _module(tmp_path, monkeypatch, embeddings_path=tmp_path / "none.npz")
    with pytest.raises(FileNotFoundError, match=r"none\.npz"):
        missing.setup("fit")
    path = save_embeddings(tmp_path / "emb.npz", EMBEDDINGS)
    dm = _module(tmp_path, monkeypatch, embeddings_path=path)
    dm.setup("validate")
    item = dm.datasets["val"][0]
    assert item["gt_embedding_valid"][:2].all()
    np.testing.assert_array_equal(item["embedding"][:, item["instance_map"] == 1].numpy(), 2.0)
    wrong = SceneDataModule(tmp_path, embeddings_path=path)  # embedding_dim 128
    monkeypatch.setattr(wrong, "_open_split", lambda split: FRAMES)
    with pytest.raises(ValueError, match=r"emb.npz holds 4-d embeddings.*embedding_dim is 128"):
        wrong.setup("fit")


# --------------------------------------------------------------------------------------------
# Embeddings file
# --------------------------------------------------------------------------------------------


def test_embeddings_round_trip(tmp_path):
    mapping = {"b": np.arange(3, dtype=np.float64), "a": np.ones(3)}
    path = save_embeddings(tmp_path / "sub" / "emb.npz", mapping, {"checkpoint": "best.ckpt"})
    loaded = load_embeddings(path)
    assert list(loaded) == ["a", "b"] and all(v.dtype == np.float32 for v in loaded.values())
    np.testing.assert_array_equal(loaded["b"], [0, 1, 2])
    assert load_embeddings_meta(path) == {"checkpoint": "best.ckpt"}
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["emb.npz"]  # no temp files


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        ({}, "no embeddings"),
        ({"a": np.ones(3), "b": np.ones(4)}, "different lengths"),
        ({"a": np.array([1.0, np.inf])}, "'a' is not finite"),
        ({"a": np.ones((2, 2))}, r"shape \(2, 2\)"),
        ({"": np.ones(2)}, "non-empty strings"),
    ],
)
def test_save_embeddings_refuses_bad_mappings(tmp_path, mapping, message):
    with pytest.raises(ValueError, match=message):
        save_embeddings(tmp_path / "emb.npz", mapping)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("arrays", "message"),
    [
        ({"model_ids": np.array(["a"])}, r"lacks \['embeddings'\]"),
        ({"model_ids": np.array(["a", "a"]), "embeddings": np.ones((2, 3))}, "duplicate"),
        ({"model_ids": np.array(["a"]), "embeddings": np.ones((2, 3))}, "do not match"),
        ({"model_ids": np.array(["a"]), "embeddings": np.full((1, 3), np.nan)}, "not finite"),
    ],
)
def test_load_embeddings_names_the_file_on_bad_content(tmp_path, arrays, message):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=f"bad.npz.*{message}"):
        load_embeddings(path)


def test_load_embeddings_missing_or_unreadable_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nothing\.npz"):
        load_embeddings(tmp_path / "nothing.npz")
    (tmp_path / "text.npz").write_text("not an archive")
    with pytest.raises(ValueError, match=r"text\.npz is not a readable \.npz"):
        load_embeddings(tmp_path / "text.npz")


def test_instance_embeddings_are_the_training_objects_codes_and_fit_the_network_mean():
    from types import SimpleNamespace

    from scenegrasp.models.scene_module import SceneGraspModule

    def frame(*objects: tuple[int, str]) -> SimpleNamespace:
        return SimpleNamespace(instances=[SimpleNamespace(class_id=c, model_id=m)
                                          for c, m in objects])  # fmt: skip

    codes = {"mug_a": np.full(4, 1.0, np.float32), "can_b": np.full(4, 3.0, np.float32),
             "mug_test": np.full(4, 50.0, np.float32)}  # fmt: skip
    frames = [frame((6, "mug_a"), (4, "can_b")), frame((6, "mug_a"), (0, "distractor_c"))]
    dataset = SceneTargetDataset(frames, codes)
    classes, got = dataset.instance_embeddings()
    # one row per appearance of an object of classes 1..6; no test instance, no distractor
    assert got.shape == (3, 4) and np.allclose(got.mean(0), 5.0 / 3.0)
    assert sorted(classes.tolist()) == [4, 6, 6]
    none_classes, none_codes = SceneTargetDataset(frames, None).instance_embeddings()
    assert none_classes.shape == (0,) and none_codes.shape == (0, 0)

    module = SceneGraspModule(net_config={"embedding_dim": 4})
    module._fit_embedding_mean(dataset)
    assert module.net.embedding_mean_fitted
    assert torch.allclose(module.net.embedding_mean, torch.full((4,), 5.0 / 3.0))
    module.net.embedding_mean.fill_(0.5)
    module._fit_embedding_mean(dataset)  # fitted already (resumed, or init_from): kept
    assert torch.allclose(module.net.embedding_mean, torch.full((4,), 0.5))
    by_class = SceneGraspModule(net_config={"embedding_dim": 4, "embedding_start": "class_mean"})
    by_class._fit_embedding_mean(dataset)
    rows = by_class.net.embedding_class_mean[:, 0].tolist()  # mugs 1, cans 3, the rest the mean
    assert rows == pytest.approx([5 / 3, 5 / 3, 5 / 3, 5 / 3, 3.0, 5 / 3, 1.0])
    public = SceneGraspModule(net_config={"embedding_dim": 4, "embedding_start": "random"})
    public._fit_embedding_mean(dataset)  # the public code's start predicts codes directly
    assert not public.net.embedding_mean_fitted and not public.net.embedding_mean.any()
