"""Image-anchored pose channels: exact round trip, the ray rotation, the robust anchor depth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scenegrasp.encoding.pose_anchor import (
    DEPTH_UNIT,
    FALLBACK_DEPTH,
    PoseAnchor,
    anchor_depth,
    anchor_for,
    decode_anchored,
    encode_anchored,
    ray_rotation,
)
from scenegrasp.encoding.pose_channels import PoseParts
from scenegrasp.losses.scene import pose_pairs, scene_loss
from scenegrasp.models.scene_net.decode import decode_batch

K = torch.tensor([[577.5, 0.0, 319.5], [0.0, 577.5, 239.5], [0.0, 0.0, 1.0]], dtype=torch.float64)


def _random_rotations(n: int, gen: torch.Generator) -> torch.Tensor:
    q, _ = torch.linalg.qr(torch.randn(n, 3, 3, generator=gen, dtype=torch.float64))
    return q * torch.linalg.det(q).sign()[:, None, None]


def _random_poses(n: int, seed: int = 0) -> PoseParts:
    gen = torch.Generator().manual_seed(seed)
    t = torch.stack(
        (
            torch.empty(n, dtype=torch.float64).uniform_(-0.3, 0.3, generator=gen),
            torch.empty(n, dtype=torch.float64).uniform_(-0.2, 0.2, generator=gen),
            torch.empty(n, dtype=torch.float64).uniform_(0.4, 1.2, generator=gen),
        ),
        dim=-1,
    )
    scale = torch.empty(n, dtype=torch.float64).uniform_(0.05, 0.4, generator=gen)
    return PoseParts(_random_rotations(n, gen), t, scale)


@pytest.mark.parametrize("representation", ["9d", "6d"])
def test_encode_then_decode_is_exact(representation: str) -> None:
    pose = _random_poses(64)
    gen = torch.Generator().manual_seed(1)
    v = torch.randint(0, 60, (64,), generator=gen)
    u = torch.randint(0, 80, (64,), generator=gen)
    z_a = torch.empty(64, dtype=torch.float64).uniform_(0.3, 1.3, generator=gen)
    k = K.expand(64, 3, 3)
    raw = encode_anchored(pose, v, u, z_a, k, 8, representation)
    back = decode_anchored(raw, v, u, z_a, k, 8, representation)
    torch.testing.assert_close(back.rotation, pose.rotation, atol=1e-9, rtol=0)
    torch.testing.assert_close(back.translation, pose.translation, atol=1e-9, rtol=0)
    torch.testing.assert_close(back.scale, pose.scale, atol=1e-9, rtol=0)


def test_channels_mean_what_the_docstring_says() -> None:
    """An object centred on a cell's sample pixel, 0.05 m behind the anchor, facing the camera
    along the optical axis: zero offsets, dz = 0.5, log(s / z), identity relative rotation."""
    z = 0.8
    u, v = 8 * 40 + 4, 8 * 30 + 4  # the sample pixel of cell (30, 40)
    t = z * torch.linalg.solve(K, torch.tensor([u, v, 1.0], dtype=torch.float64))
    pose = PoseParts(ray_rotation(t[None]), t[None], torch.tensor([0.2], dtype=torch.float64))
    raw = encode_anchored(
        pose, torch.tensor([30]), torch.tensor([40]), torch.tensor([z - 0.05], dtype=torch.float64),
        K[None], 8, "9d",
    )[0]  # fmt: skip
    torch.testing.assert_close(raw[:9], torch.eye(3, dtype=torch.float64).flatten(), atol=1e-12,
                               rtol=0)  # fmt: skip
    torch.testing.assert_close(raw[9:11], torch.zeros(2, dtype=torch.float64), atol=1e-9, rtol=0)
    assert raw[11].item() == pytest.approx(0.05 / DEPTH_UNIT)
    assert raw[12].item() == pytest.approx(np.log(0.2 / z))


def test_ray_rotation_is_a_rotation_taking_z_onto_the_ray() -> None:
    gen = torch.Generator().manual_seed(2)
    rays = torch.randn(200, 3, generator=gen, dtype=torch.float64)
    rays[:, 2] = rays[:, 2].abs() + 0.05
    rays[0] = torch.tensor([0.0, 0.0, 1.0])
    r = ray_rotation(rays)
    eye = torch.eye(3, dtype=torch.float64).expand_as(r)
    torch.testing.assert_close(r.transpose(-1, -2) @ r, eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.linalg.det(r), torch.ones(200, dtype=torch.float64))
    unit = rays / rays.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(r[:, :, 2], unit, atol=1e-12, rtol=0)
    torch.testing.assert_close(r[0], torch.eye(3, dtype=torch.float64), atol=0, rtol=0)
    # the smallest rotation: its axis is perpendicular to both z and the ray
    axis_z = (r[:, 1, 0] - r[:, 0, 1]) / 2  # z component of the rotation axis * sin(angle)
    assert axis_z.abs().max() < 1e-12


def _slow_anchor(depth: np.ndarray, b: int, i: int, j: int, s: int) -> float:
    image = depth[b, 0]

    def median(rows: range, cols: range) -> float | None:
        values = [
            image[r, c]
            for r in rows
            for c in cols
            if 0 <= r < image.shape[0] and 0 <= c < image.shape[1] and image[r, c] > 0
        ]
        return float(np.median(values)) if values else None  # fmt: skip

    for rows, cols in ((range(i * s, i * s + s), range(j * s, j * s + s)),
                       (range(i * s - s, i * s + 2 * s), range(j * s - s, j * s + 2 * s)),
                       (range(image.shape[0]), range(image.shape[1]))):  # fmt: skip
        m = median(rows, cols)
        if m is not None:
            return m
    return FALLBACK_DEPTH


def _lower_median(values: np.ndarray) -> float:
    return float(np.sort(values)[(len(values) - 1) // 2])


def test_anchor_depth_matches_a_slow_loop() -> None:
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.4, 1.5, size=(2, 1, 32, 40)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = 0.0  # holes
    depth[0, 0, 8:16, 16:24] = 0.0  # a whole cell without reading: the 3x3 block stands in
    depth[0, 0, 0:16, 0:16] = 0.0  # cell (0, 0) and its whole neighbourhood: the image median
    depth[1] = 0.0  # no reading at all: the fallback
    s = 8
    cells = [(b, i, j) for b in range(2) for i in range(4) for j in range(5)]
    b, i, j = (torch.tensor(c) for c in zip(*cells, strict=True))
    got = anchor_depth(torch.from_numpy(depth), b, i, j, s).numpy()
    image = depth[0, 0]
    for k, (bb, ii, jj) in enumerate(cells):
        if bb == 1:
            assert got[k] == FALLBACK_DEPTH
            continue
        block = image[ii * s : (ii + 1) * s, jj * s : (jj + 1) * s]
        big = image[max(0, ii * s - s) : ii * s + 2 * s, max(0, jj * s - s) : jj * s + 2 * s]
        source = block if (block > 0).any() else big if (big > 0).any() else image
        # torch's nanmedian returns the lower of the two middle values
        assert got[k] == pytest.approx(_lower_median(source[source > 0]), abs=1e-6), (ii, jj)
        assert abs(got[k] - _slow_anchor(depth, bb, ii, jj, s)) < 0.6  # same neighbourhood


def test_anchored_loss_is_zero_when_the_output_is_the_encoded_target() -> None:
    b, h, w, s = 2, 4, 5, 8
    pose = _random_poses(b * h * w, seed=4)
    targets = (
        torch.cat((pose.rotation.reshape(-1, 9), pose.translation, pose.scale[:, None]), dim=1)
        .reshape(b, h, w, 13)
        .permute(0, 3, 1, 2)
        .float()
    )
    depth = torch.rand(b, 1, h * s, w * s) + 0.5
    mask = torch.rand(b, h, w) > 0.3
    anchor = anchor_for("anchored", depth, K.float())
    assert isinstance(anchor, PoseAnchor)
    out = torch.zeros(b, 13, h, w)
    pred, target = pose_pairs(out, targets, mask, "9d", anchor)
    assert pred.shape == target.shape == (int(mask.sum()), 13)
    cells = mask.nonzero()
    out.permute(0, 2, 3, 1)[cells[:, 0], cells[:, 1], cells[:, 2]] = target
    batch = {"pose": targets, "field_mask": mask, "depth": depth, "intrinsics": K.float().expand(b, 3, 3),
             "heatmap": torch.zeros(b, 1, h * s, w * s), "segmentation": torch.zeros(b, h * s, w * s, dtype=torch.long),
             "depth_target": depth, "embedding": torch.zeros(b, 4, h, w), "embedding_mask": mask}  # fmt: skip
    outputs = {"pose": out, "heatmap": torch.zeros(b, 1, h * s, w * s),
               "segmentation": torch.zeros(b, 7, h * s, w * s), "depth": depth,
               "embedding": torch.zeros(b, 4, h, w)}  # fmt: skip
    terms = scene_loss(outputs, batch, pose_encoding="anchored")
    assert terms["loss_pose"].item() < 1e-5
    assert scene_loss(outputs, batch, pose_encoding="absolute")["loss_pose"].item() > 1e-2


def test_decode_batch_reads_anchored_poses_back() -> None:
    """A map holding an object's encoded pose at its peak cell decodes to that pose."""
    h, w, s = 6, 8, 8
    z = 0.7
    u, v = 29.0, 21.0
    t = z * torch.linalg.solve(K.float(), torch.tensor([u, v, 1.0]))
    rot = _random_rotations(1, torch.Generator().manual_seed(5)).float()
    pose = PoseParts(rot, t[None], torch.tensor([0.15]))
    depth = torch.full((1, 1, h * s, w * s), 0.66)
    cell_v, cell_u = torch.tensor([int(v) // s]), torch.tensor([int(u) // s])
    raw = encode_anchored(pose, cell_v, cell_u, torch.tensor([0.66]), K.float()[None], s, "9d")
    outputs = {"heatmap": torch.zeros(1, 1, h * s, w * s), "segmentation": torch.zeros(1, 7, h * s, w * s),
               "embedding": torch.zeros(1, 4, h, w), "pose": torch.zeros(1, 13, h, w)}  # fmt: skip
    outputs["heatmap"][0, 0, int(v), int(u)] = 0.9
    outputs["segmentation"][0, 3] = 1.0
    outputs["pose"][0, :, cell_v, cell_u] = raw.T
    (det,) = decode_batch(outputs, "9d", anchor=anchor_for("anchored", depth, K))
    assert len(det) == 1
    torch.testing.assert_close(det.translation[0], t, atol=1e-5, rtol=0)
    torch.testing.assert_close(det.rotation[0], rot[0], atol=1e-5, rtol=0)
    assert det.scale[0].item() == pytest.approx(0.15, abs=1e-6)
    # read as absolute channels the same map is a different pose
    (absolute,) = decode_batch(outputs, "9d")
    assert len(absolute) == 0 or not torch.allclose(absolute.translation[0], t, atol=1e-2)


def test_anchor_refuses_mismatched_intrinsics() -> None:
    with pytest.raises(ValueError, match=r"\(B, 3, 3\)"):
        PoseAnchor(torch.zeros(2, 1, 8, 8), torch.zeros(3, 3, 3))
    assert anchor_for("absolute", torch.zeros(1, 1, 8, 8), K) is None
    with pytest.raises(ValueError, match="pose_encoding"):
        anchor_for("relative", torch.zeros(1, 1, 8, 8), K)


def test_no_cells_give_no_anchors() -> None:
    empty = torch.zeros(0, dtype=torch.long)
    assert anchor_depth(torch.rand(1, 1, 16, 16), empty, empty, empty, 8).shape == (0,)
