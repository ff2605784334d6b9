"""Scene-network decoding: peaks, reading objects, shapes and grasps in the camera frame."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from scenegrasp.encoding.rotation import rotation_channels, rotation_to_output
from scenegrasp.encoding.yaw_bins import yaw_angle, yaw_bin_targets
from scenegrasp.gripper import grasp_pose as grasp_pose_np
from scenegrasp.models.components.shape_grasp_decoder import gram_schmidt
from scenegrasp.models.scene_net.decode import (
    Detections,
    decode_batch,
    decode_scene,
    detection_classes,
    find_peaks,
    read_objects,
    to_camera,
    window_class,
)
from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig, ShapeGraspOutput

H, W, E = 64, 96, 8


def _gaussian(centre: tuple[int, int], height: float = 1.0, sigma: float = 3.0) -> torch.Tensor:
    v = torch.arange(H, dtype=torch.float32)[:, None]
    u = torch.arange(W, dtype=torch.float32)[None, :]
    return height * torch.exp(-((v - centre[0]) ** 2 + (u - centre[1]) ** 2) / (2 * sigma**2))


def _heatmap(*peaks: tuple[tuple[int, int], float]) -> torch.Tensor:
    maps = [_gaussian(c, h) for c, h in peaks]
    return torch.stack(maps).amax(dim=0) if maps else torch.zeros(H, W)


def _as_set(peaks: torch.Tensor) -> set[tuple[int, int]]:
    return {(int(v), int(u)) for v, u in peaks}


# ------------------------------------------------------------------------------------ peaks


def test_two_gaussians_far_apart_give_two_peaks_at_their_centres():
    peaks = find_peaks(_heatmap(((20, 30), 0.8), ((20, 60), 1.0)))
    assert peaks.dtype == torch.long and peaks.shape == (2, 2)
    assert peaks.tolist() == [[20, 60], [20, 30]]  # by value, descending


def test_two_gaussians_closer_than_min_distance_give_one():
    peaks = find_peaks(_heatmap(((20, 30), 0.9), ((20, 35), 1.0)), min_distance=10)
    assert peaks.tolist() == [[20, 35]]


def test_below_threshold_gives_none():
    peaks = find_peaks(_heatmap(((20, 30), 0.45)), threshold=0.5)
    assert peaks.shape == (0, 2) and peaks.dtype == torch.long
    assert find_peaks(torch.zeros(H, W)).shape == (0, 2)
    assert find_peaks(_heatmap(((20, 30), 0.5)), threshold=0.5).tolist() == [[20, 30]]  # >=


@pytest.mark.parametrize(("rows", "cols"), [((10, 16), (20, 26)), ((5, 45), (10, 80))])
def test_plateau_gives_exactly_one_peak_its_first_pixel(rows, cols):
    heat = torch.zeros(H, W)
    heat[rows[0] : rows[1], cols[0] : cols[1]] = 0.9
    assert find_peaks(heat, min_distance=10).tolist() == [[rows[0], cols[0]]]
    assert find_peaks(heat, min_distance=3).tolist() == [[rows[0], cols[0]]]


def test_equal_peaks_ties():
    near = _heatmap(((20, 30), 1.0), ((24, 27), 1.0))
    assert find_peaks(near, min_distance=10).tolist() == [[20, 30]]  # raster-first
    far = _heatmap(((40, 10), 1.0), ((20, 70), 1.0), ((20, 30), 1.0))
    assert find_peaks(far).tolist() == [[20, 30], [20, 70], [40, 10]]  # ties in raster order


def test_peaks_at_the_border_and_max_peaks():
    heat = _heatmap(((0, 0), 0.7), ((H - 1, W - 1), 0.9), ((30, 50), 1.0))
    assert find_peaks(heat).tolist() == [[30, 50], [H - 1, W - 1], [0, 0]]
    assert find_peaks(heat, max_peaks=2).tolist() == [[30, 50], [H - 1, W - 1]]
    assert find_peaks(heat, max_peaks=0).shape == (0, 2)


def test_nan_is_never_a_peak():
    heat = _heatmap(((20, 30), 1.0), ((40, 70), 0.9))
    heat[40, 70] = float("nan")
    assert find_peaks(heat).tolist() == [[20, 30]]


def _window_max_np(heat: np.ndarray, d: int) -> np.ndarray:
    out = np.empty_like(heat)
    for v, u in itertools.product(range(heat.shape[0]), range(heat.shape[1])):
        out[v, u] = heat[max(v - d, 0) : v + d + 1, max(u - d, 0) : u + d + 1].max()
    return out


@pytest.mark.parametrize("pairwise_limit", [1024, 0])  # candidates compared pairwise, or not
@pytest.mark.parametrize(("seed", "d"), [(0, 1), (1, 3), (2, 5)])
def test_peaks_match_a_brute_force_reference(seed, d, pairwise_limit, monkeypatch):
    import scenegrasp.encoding.peaks as peaks_module

    monkeypatch.setattr(peaks_module, "_PAIRWISE_CANDIDATES", pairwise_limit)
    gen = torch.Generator().manual_seed(seed)
    heat = torch.rand(24, 40, generator=gen)
    heat = torch.round(heat * 8) / 8  # many ties and plateaus
    peaks = find_peaks(heat, threshold=0.3, min_distance=d, max_peaks=10_000)
    h = heat.numpy()
    wmax = _window_max_np(h, d)
    values = h[peaks[:, 0], peaks[:, 1]]
    assert (values == wmax[peaks[:, 0], peaks[:, 1]]).all() and (values >= 0.3).all()
    assert (np.diff(values) <= 0).all()
    p = peaks.numpy()
    cheb = np.abs(p[:, None] - p[None]).max(axis=-1) + np.eye(len(p), dtype=int) * 10**6
    assert (cheb > d).all()
    # the rule, pixel by pixel: a candidate (window max, >= threshold) with no candidate of a
    # smaller raster index in its window
    candidate = (h == wmax) & (h >= 0.3)
    expected = set()
    for v, u in zip(*np.nonzero(candidate)):
        window = candidate[max(v - d, 0) : v + d + 1, max(u - d, 0) : u + d + 1]
        rows, cols = np.nonzero(window)
        first = (rows[0] + max(v - d, 0), cols[0] + max(u - d, 0))
        if first == (v, u):
            expected.add((int(v), int(u)))
    assert _as_set(peaks) == expected and len(expected) == len(peaks)
    # every group of candidates chained within d holds a peak
    for v, u in zip(*np.nonzero(candidate)):
        assert _chain_reaches_a_peak(candidate, (v, u), d, expected)


def _chain_reaches_a_peak(candidate: np.ndarray, start, d: int, peaks: set) -> bool:
    seen, todo = {start}, [start]
    while todo:
        v, u = todo.pop()
        if (v, u) in peaks:
            return True
        for dv, du in itertools.product(range(-d, d + 1), repeat=2):
            q = (v + dv, u + du)
            inside = 0 <= q[0] < candidate.shape[0] and 0 <= q[1] < candidate.shape[1]
            if inside and q not in seen and candidate[q]:
                seen.add(q)
                todo.append(q)
    return False


def test_find_peaks_input_checks():
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        find_peaks(torch.zeros(1, H, W))
    with pytest.raises(ValueError, match="floating"):
        find_peaks(torch.zeros(H, W, dtype=torch.long))
    with pytest.raises(ValueError, match="min_distance"):
        find_peaks(torch.zeros(H, W), min_distance=-1)
    with pytest.raises(ValueError, match="max_peaks"):
        find_peaks(torch.zeros(H, W), max_peaks=-2)
    assert find_peaks(_heatmap(((5, 5), 1.0)).double()).tolist() == [[5, 5]]


# ------------------------------------------------------------------------- reading objects


def _objects(representation: str) -> list[dict]:
    rots = Rotation.random(5, random_state=3).as_matrix()
    gen = torch.Generator().manual_seed(4)
    specs = [
        ((20, 20), 1.0, 2, 0.25),  # centre (v, u), heat, class, scale
        ((44, 70), 0.9, 6, 0.12),
        ((12, 76), 0.8, 3, 0.3),
        ((50, 20), 0.95, 0, 0.2),  # background in the segmentation: dropped
        ((30, 45), 0.85, 5, -0.1),  # non-positive scale: dropped
    ]
    return [
        {
            "centre": c,
            "heat": heat,
            "class_id": cls,
            "scale": s,
            "rotation": torch.as_tensor(rots[i], dtype=torch.float32),
            "translation": torch.randn(3, generator=gen),
            "embedding": torch.randn(E, generator=gen),
        }
        for i, (c, heat, cls, s) in enumerate(specs)
    ]


def _outputs(objects_per_image: list[list[dict]], representation: str) -> dict[str, torch.Tensor]:
    """Ground-truth-like maps: Gaussians, class discs, fields constant on 3x3 cells per object."""
    b = len(objects_per_image)
    c_rot = rotation_channels(representation)
    out = {
        "heatmap": torch.zeros(b, 1, H, W),
        "segmentation": torch.zeros(b, 7, H, W),
        "embedding": torch.zeros(b, E, H // 8, W // 8),
        "pose": torch.zeros(b, c_rot + 4, H // 8, W // 8),
    }
    out["segmentation"][:, 0] = 1.0
    v = torch.arange(H)[:, None]
    u = torch.arange(W)[None, :]
    for i, objects in enumerate(objects_per_image):
        out["heatmap"][i, 0] = _heatmap(*((o["centre"], o["heat"]) for o in objects))
        for o in objects:
            cv, cu = o["centre"]
            disc = (v - cv) ** 2 + (u - cu) ** 2 <= 36
            out["segmentation"][i, o["class_id"], disc] = 5.0
            pose = torch.cat(
                (
                    rotation_to_output(o["rotation"], representation),
                    o["translation"],
                    torch.tensor([o["scale"]]),
                )
            )
            rows = slice(max(cv // 8 - 1, 0), cv // 8 + 2)
            cols = slice(max(cu // 8 - 1, 0), cu // 8 + 2)
            out["pose"][i, :, rows, cols] = pose[:, None, None]
            out["embedding"][i, :, rows, cols] = o["embedding"][:, None, None]
    return out


@pytest.mark.parametrize("representation", ["9d", "6d"])
@pytest.mark.parametrize("onnx_safe", [False, True])
def test_targets_round_trip(representation, onnx_safe):
    objects = _objects(representation)
    out = _outputs([objects], representation)
    (dets,) = decode_batch(out, representation, onnx_safe=onnx_safe)
    kept = objects[:3]  # sorted by heat: 1.0, 0.9, 0.8 (0.95 and 0.85 are dropped)
    assert len(dets) == 3
    assert dets.class_id.tolist() == [o["class_id"] for o in kept]
    assert dets.peaks.tolist() == [list(o["centre"]) for o in kept]
    assert torch.allclose(dets.score, torch.tensor([1.0, 0.9, 0.8]))
    for i, o in enumerate(kept):
        assert torch.allclose(dets.rotation[i], o["rotation"], atol=1e-5)
        assert torch.equal(dets.translation[i], o["translation"])
        assert dets.scale[i] == torch.tensor(o["scale"])
        assert torch.equal(dets.embedding[i], o["embedding"])
    eye = torch.eye(3).expand(3, 3, 3)
    assert (dets.rotation.mT @ dets.rotation - eye).abs().max() < 1e-5
    assert (torch.linalg.det(dets.rotation) - 1).abs().max() < 1e-5


def test_batch_of_images():
    objects = _objects("9d")
    out = _outputs([objects[:1], [], objects[1:3]], "9d")
    dets = decode_batch(out, "9d")
    assert [len(d) for d in dets] == [1, 0, 2]
    assert dets[2].class_id.tolist() == [6, 3]
    assert dets[1].embedding.shape == (0, E) and dets[1].rotation.shape == (0, 3, 3)
    both = Detections.cat(dets)
    assert len(both) == 3 and both.class_id.tolist() == [2, 6, 3]
    assert len(both.select(both.class_id > 2)) == 2


@pytest.mark.parametrize("representation", ["9d", "6d"])
def test_random_fields_give_rotations(representation):
    gen = torch.Generator().manual_seed(5)
    out = _outputs([_objects(representation)[:3]], representation)
    out["pose"] = torch.randn(out["pose"].shape, generator=gen)
    out["pose"][:, -1] = 0.2  # keep them (positive scale)
    out["pose"][0, :, 2, 2] = 0.0  # the first object's cell: all zeros
    out["pose"][0, -1, 2, 2] = 0.2
    (dets,) = decode_batch(out, representation)
    assert len(dets) == 3
    eye = torch.eye(3).expand(3, 3, 3)
    assert (dets.rotation.mT @ dets.rotation - eye).abs().max() < 1e-5
    assert (torch.linalg.det(dets.rotation) - 1).abs().max() < 1e-5


@pytest.mark.parametrize("onnx_safe", [False, True])
def test_non_finite_fields_are_dropped(onnx_safe):
    objects = _objects("9d")
    objects[4]["scale"] = 0.15  # the survivor, class 5
    out = _outputs([objects], "9d")
    out["pose"][0, 4, 2, 2] = float("nan")  # the first object's rotation
    out["embedding"][0, 0, 5, 8] = float("nan")  # the second's embedding
    out["pose"][0, 10, 1, 9] = float("inf")  # the third's translation
    (dets,) = decode_batch(out, "9d", onnx_safe=onnx_safe)
    assert dets.class_id.tolist() == [5]


def test_class_is_the_window_vote():
    seg = torch.zeros(7, 20, 20)
    seg[3, 5:15, 5:15] = 1.0
    seg[2, 10, 10] = 10.0  # one loud pixel at the peak: 10 / 25 < 24 / 25
    v, u = torch.tensor([10, 0]), torch.tensor([10, 19])
    assert window_class(seg, v, u, radius=2).tolist() == [3, 0]
    assert window_class(seg, v, u, radius=0).tolist() == [2, 0]
    seg[4, 0:2, 18:20] = 2.0  # the corner window holds 3 x 3 pixels inside the image only
    assert window_class(seg, v, u, radius=2).tolist() == [3, 4]


def test_a_cell_class_head_decides_the_class_at_the_peaks_cell():
    objects = _objects("9d")[:3]  # classes 2, 6, 3 in the segmentation
    out = _outputs([objects], "9d")
    v, u = (
        torch.tensor([o["centre"][0] for o in objects]),
        torch.tensor([o["centre"][1] for o in objects]),
    )
    assert detection_classes(out, 0, v, u).tolist() == [2, 6, 3]
    cells = torch.zeros(1, 7, H // 8, W // 8)
    cells[0, 4] = 1.0  # class 4 everywhere ...
    cells[0, 0, v[1] // 8, u[1] // 8] = 5.0  # ... but background at the second object's cell
    cells[0, 1, (v[2] + 7) // 8, u[2] // 8] = 5.0  # the next cell down (not the third's) says 1
    out["cell_class"] = cells
    assert detection_classes(out, 0, v, u).tolist() == [4, 0, 4]
    (dets,) = decode_batch(out, "9d")
    assert dets.class_id.tolist() == [4, 4]  # the background one is dropped
    with pytest.raises(ValueError, match="cell_class must have shape"):
        decode_batch(dict(out, cell_class=cells[:, :6]), "9d")


def test_yaw_bins_set_the_yaw_of_the_classes_without_a_symmetry_axis():
    objects = _objects("9d")[:3]  # classes 2 (bowl: symmetric), 6 (mug), 3 (camera)
    out = _outputs([objects], "9d")
    (plain,) = decode_batch(out, "9d")
    bins, target = 8, 2.0
    index, residual = yaw_bin_targets(torch.tensor([target]), bins)
    yaw = torch.zeros(1, 2 * bins, H // 8, W // 8)
    yaw[0, index] = 5.0
    yaw[0, bins:] = residual
    (dets,) = decode_batch({**out, "yaw": yaw}, "9d")
    assert dets.class_id.tolist() == plain.class_id.tolist() == [2, 6, 3]
    assert torch.allclose(dets.rotation[0], plain.rotation[0])  # the bowl keeps its rotation
    got = yaw_angle(dets.rotation[1:].double(), dets.translation[1:].double())
    assert torch.allclose(got, torch.full((2,), target, dtype=torch.float64), atol=1e-5)
    assert torch.allclose(dets.rotation[1:, :, 1], plain.rotation[1:, :, 1], atol=1e-6)  # up
    assert torch.equal(dets.translation, plain.translation)
    yaw[0, 0, objects[1]["centre"][0] // 8, objects[1]["centre"][1] // 8] = float("nan")
    (dropped,) = decode_batch({**out, "yaw": yaw}, "9d")
    assert dropped.class_id.tolist() == [2, 3]  # a non-finite yaw drops the detection
    with pytest.raises(ValueError, match="yaw must have shape"):
        decode_batch({**out, "yaw": yaw[:, :7]}, "9d")


def test_read_objects_peaks_on_the_border():
    o = _objects("9d")[0]
    o["centre"] = (H - 1, W - 1)
    out = _outputs([[o]], "9d")
    dets = read_objects(out, 0, torch.tensor([[H - 1, W - 1], [0, 0]]), "9d")
    assert dets.class_id.tolist() == [2]  # (0, 0) is background
    assert torch.equal(dets.embedding[0], o["embedding"])


def test_output_checks():
    out = _outputs([_objects("9d")[:1]], "9d")
    with pytest.raises(ValueError, match="lack"):
        decode_batch({k: v for k, v in out.items() if k != "pose"}, "9d")
    with pytest.raises(ValueError, match="pose must have shape"):
        decode_batch(out, "6d")
    bad = dict(out, embedding=out["embedding"][..., :-2])
    with pytest.raises(ValueError, match="embedding must have shape"):
        decode_batch(bad, "9d")
    with pytest.raises(ValueError, match="peaks must have shape"):
        read_objects(out, 0, torch.zeros(3, dtype=torch.long), "9d")


# ------------------------------------------------------------------------- camera frame


def _random_detections(k: int, seed: int, dtype=torch.float64) -> Detections:
    gen = torch.Generator().manual_seed(seed)
    return Detections(
        class_id=torch.randint(1, 7, (k,), generator=gen),
        score=torch.rand(k, generator=gen, dtype=dtype),
        embedding=torch.randn(k, E, generator=gen, dtype=dtype),
        rotation=torch.as_tensor(Rotation.random(k, random_state=seed).as_matrix(), dtype=dtype),
        translation=torch.randn(k, 3, generator=gen, dtype=dtype),
        scale=0.1 + 0.4 * torch.rand(k, generator=gen, dtype=dtype),
        peaks=torch.randint(0, 64, (k, 2), generator=gen),
    )


def _random_decoded(k: int, n: int, seed: int) -> ShapeGraspOutput:
    gen = torch.Generator().manual_seed(seed)
    raw = torch.randn(k, n, 20, generator=gen, dtype=torch.float64)
    baseline, approach = gram_schmidt(raw[..., 4:7], raw[..., 7:10])
    logit = raw[..., 3]
    logit[0, :4] = 0.3  # tied successes: the order falls back to the point index
    return ShapeGraspOutput(
        points=raw[..., :3] * 0.3,
        grasp_logit=logit,
        width_logits=raw[..., 10:],
        baseline=baseline,
        approach=approach,
    )


def _reference(dets: Detections, decoded: ShapeGraspOutput, gs_threshold: float) -> list[dict]:
    """The slow way: one point at a time, NumPy, :func:`scenegrasp.gripper.grasp_pose`."""
    out = []
    prob, width = decoded.grasp_prob.numpy(), decoded.width.numpy()
    for k in range(len(dets)):
        r, t, s = dets.rotation[k].numpy(), dets.translation[k].numpy(), float(dets.scale[k])
        points, poses = [], []
        for n in range(decoded.points.shape[1]):
            p = t + r @ (s * decoded.points[k, n].numpy())
            a = r @ decoded.approach[k, n].numpy()
            b = r @ decoded.baseline[k, n].numpy()
            points.append(p)
            poses.append(grasp_pose_np(p, a, b, width[k, n]))
        order = sorted((n for n in range(len(points)) if prob[k, n] > gs_threshold),
                       key=lambda n: -prob[k, n])  # fmt: skip
        out.append({"points": np.array(points), "poses": np.array(poses), "order": order})
    return out


@pytest.mark.parametrize("gs_threshold", [0.5, 0.8])
def test_to_camera_matches_a_per_point_loop(gs_threshold):
    dets, decoded = _random_detections(4, seed=6), _random_decoded(4, 40, seed=7)
    objects = to_camera(dets, decoded, gs_threshold=gs_threshold)
    reference = _reference(dets, decoded, gs_threshold)
    assert len(objects) == 4
    assert sum(len(o.grasp_index) for o in objects) > 0
    assert sum(len(o.grasp_index) for o in objects) < 4 * 40
    for k, (obj, ref) in enumerate(zip(objects, reference)):
        assert obj.grasp_index.tolist() == ref["order"]
        np.testing.assert_allclose(obj.points.numpy(), ref["points"], atol=1e-12)
        np.testing.assert_allclose(obj.grasp_poses.numpy(), ref["poses"][ref["order"]], atol=1e-12)
        np.testing.assert_allclose(obj.grasp_contacts.numpy(), ref["points"][ref["order"]])
        assert torch.equal(obj.grasp_width, decoded.width[k, obj.grasp_index])
        assert torch.equal(obj.grasp_success, decoded.grasp_prob[k, obj.grasp_index])
        assert (obj.grasp_success > gs_threshold).all()
        assert (obj.grasp_success.diff() <= 0).all()
        assert torch.equal(obj.points_canonical, decoded.points[k])
        assert obj.class_id == dets.class_id[k] and obj.scale == dets.scale[k]
        size = dets.scale[k] * (decoded.points[k].amax(0) - decoded.points[k].amin(0))
        assert torch.allclose(obj.size, size)
        pose = obj.pose
        canonical_h = torch.cat(
            (dets.scale[k] * decoded.points[k], torch.ones(40, 1, dtype=torch.float64)), dim=1
        )
        assert torch.allclose((canonical_h @ pose.T)[:, :3], obj.points, atol=1e-12)


def test_to_camera_grasp_frames_are_rotations():
    objects = to_camera(_random_detections(3, seed=8), _random_decoded(3, 30, seed=9))
    for obj in objects:
        r = obj.grasp_poses[:, :3, :3]
        assert torch.allclose(r.mT @ r, torch.eye(3, dtype=r.dtype).expand_as(r), atol=1e-12)
        assert torch.allclose(torch.linalg.det(r), torch.ones(len(r), dtype=r.dtype))


def test_to_camera_length_mismatch():
    with pytest.raises(ValueError, match="3 objects for 2 detections"):
        to_camera(_random_detections(2, seed=1), _random_decoded(3, 8, seed=1))


def test_decode_scene_one_decoder_pass_equals_per_image():
    torch.manual_seed(0)
    ae = ShapeGraspAE(ShapeGraspAEConfig(n_points=24, embedding_dim=E)).eval()
    objects = _objects("9d")
    out = _outputs([objects[:2], [], objects[2:3]], "9d")
    with torch.no_grad():
        result = decode_scene(out, ae, "9d")
        per_image = [
            to_camera(d, ae.decode(d.embedding, d.scale)) if len(d) else []
            for d in decode_batch(out, "9d")
        ]
    assert [len(r) for r in result] == [2, 0, 1]
    for got, expected in zip(itertools.chain(*result), itertools.chain(*per_image)):
        assert got.class_id == expected.class_id
        assert torch.allclose(got.points, expected.points, atol=1e-5)
        assert torch.equal(got.grasp_index, expected.grasp_index)
        assert torch.allclose(got.grasp_poses, expected.grasp_poses, atol=1e-5)
    assert decode_scene(_outputs([[], []], "9d"), ae, "9d") == [[], []]


@pytest.mark.parametrize("d", [0, 1, 2, 3, 7, 10, 25])
@pytest.mark.parametrize("shape", [(1, 1), (3, 5), (17, 9), (48, 64)])
def test_window_max_equals_max_pool(d, shape):
    """The separable doubling window max against max_pool2d (-inf padding), NaN included."""
    from scenegrasp.encoding.peaks import _window_max

    torch.manual_seed(d)
    for dtype in (torch.float32, torch.float64):
        x = torch.rand(1, 1, *shape, dtype=dtype)
        x[0, 0, shape[0] // 2, shape[1] // 3] = float("nan") if x.numel() > 4 else x.max()
        want = torch.nn.functional.max_pool2d(x, 2 * d + 1, stride=1, padding=d)
        got = _window_max(x, d)
        assert torch.equal(torch.isnan(got), torch.isnan(want))
        assert torch.equal(torch.nan_to_num(got, nan=-5.0), torch.nan_to_num(want, nan=-5.0))


def test_centre_suppression_drops_lower_duplicates_of_one_object_only():
    from scenegrasp.models.scene_net.decode import Detections, centre_suppression

    t = torch.tensor([[0.0, 0.0, 0.8], [0.02, 0.0, 0.8], [0.3, 0.0, 0.8], [0.01, 0.0, 0.8]])
    det = Detections(
        class_id=torch.tensor([1, 1, 1, 2]),
        score=torch.tensor([0.6, 0.9, 0.7, 0.5]),
        embedding=torch.zeros(4, 3),
        rotation=torch.eye(3).expand(4, 3, 3),
        translation=t,
        scale=torch.tensor([0.2, 0.2, 0.2, 0.2]),
        peaks=torch.zeros(4, 2, dtype=torch.long),
    )
    # 0 is 2 cm from the better-scoring 1 (< 0.5 x 0.2 m): dropped; 2 is 30 cm away and 3 is
    # another class: kept
    assert centre_suppression(det, 0.5).tolist() == [False, True, True, True]
    assert centre_suppression(det, 0.05).tolist() == [True, True, True, True]
