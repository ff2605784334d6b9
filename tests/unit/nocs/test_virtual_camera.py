"""Resampling frames into a virtual camera, against ray casting the same boxes in that camera."""

from __future__ import annotations

import numpy as np
import pytest

from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame, NocsInstance
from scenegrasp.nocs.virtual_camera import (
    ResampledFrames,
    camera_matrix,
    resample_frame,
    virtual_to_original,
)

K = np.array([[100.0, 0.0, 48.0], [0.0, 100.0, 32.0], [0.0, 0.0, 1.0]])
SHAPE = (64, 96)


def _boxes(helpers) -> list:
    rng = np.random.default_rng(3)
    return [
        helpers.Box(1, helpers.random_rotation(rng), np.array([0.05, 0.02, 0.6]), 0.2,
            helpers.unit_size([1.0, 0.6, 0.4])),
        helpers.Box(2, helpers.random_rotation(rng), np.array([-0.12, -0.04, 0.8]), 0.15,
            helpers.unit_size([0.5, 1.0, 0.5])),
    ]  # fmt: skip


def _frame(render, K: np.ndarray, shape: tuple[int, int], boxes: list) -> NocsFrame:
    depth, mask, coord = render(K, shape, boxes)
    rng = np.random.default_rng(0)
    instances = [NocsInstance(b.inst_id, 1, f"m{b.inst_id}", rotation=b.rotation,
                              translation=b.translation, scale=b.scale, size=b.size)
                 for b in boxes]  # fmt: skip
    return NocsFrame(color=rng.integers(0, 256, (*shape, 3), dtype=np.uint8), depth=depth,
                     mask=mask, coord=coord, intrinsics=K, instances=instances,
                     depth_clean=depth.copy(), frame_id="t/0/0")  # fmt: skip


def test_a_frame_resampled_into_a_virtual_camera_is_what_that_camera_renders(render, helpers):
    """Half the focal length, shifted so virtual pixels land on original pixels (u = 2u' + 6,
    v = 2v' - 4): the result equals ray casting the same boxes in the virtual camera, and the
    virtual pixels outside the original image are empty."""
    boxes = _boxes(helpers)
    Kv = np.array([[50.0, 0.0, 21.0], [0.0, 50.0, 18.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(virtual_to_original(K, Kv), [[2, 0, 6], [0, 2, -4]])
    shape_v = (40, 56)  # covers original u in [6, 116] and v in [-4, 74]: partly outside
    out = resample_frame(_frame(render, K, SHAPE, boxes), Kv, *shape_v)
    depth, mask, coord = render(Kv, shape_v, boxes)
    v, u = np.mgrid[0 : shape_v[0], 0 : shape_v[1]]
    inside = (2 * u + 6 < SHAPE[1]) & (2 * v - 4 >= 0) & (2 * v - 4 < SHAPE[0])
    assert out.depth.shape == out.mask.shape == shape_v and 0.3 < inside.mean() < 0.9
    np.testing.assert_array_equal(out.mask[inside], mask[inside])
    np.testing.assert_allclose(out.depth[inside], depth[inside], atol=1e-5)
    np.testing.assert_allclose(out.depth_clean[inside], depth[inside], atol=1e-5)
    np.testing.assert_allclose(out.coord[inside], coord[inside], atol=1e-4)  # NaN == NaN
    assert (out.depth[~inside] == 0).all() and (out.mask[~inside] == BACKGROUND_ID).all()
    assert np.isnan(out.coord[~inside]).all() and (out.color[~inside] == 0).all()
    np.testing.assert_array_equal(out.intrinsics, Kv)
    for a, b in zip(out.instances, boxes, strict=True):
        np.testing.assert_array_equal(a.translation, b.translation)
        np.testing.assert_array_equal(a.rotation, b.rotation)


def test_halving_about_the_image_centre_averages_each_2x2_block_of_colour(render, helpers):
    frame = _frame(render, K, SHAPE, _boxes(helpers))
    Kc = np.array([[100.0, 0.0, 47.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])  # (W - 1) / 2
    frame = NocsFrame(**{**frame.__dict__, "intrinsics": Kc})
    Kv = np.array([[50.0, 0.0, 23.5], [0.0, 50.0, 15.5], [0.0, 0.0, 1.0]])
    out = resample_frame(frame, Kv, 32, 48)
    blocks = frame.color.astype(float).reshape(32, 2, 48, 2, 3).mean(axis=(1, 3))
    assert np.abs(out.color.astype(float) - blocks).max() <= 1.0  # cv2's 1/32-px weights
    # nearest sampling never blends: every resampled depth is one of its block's four
    d = frame.depth.reshape(32, 2, 48, 2).transpose(0, 2, 1, 3).reshape(32, 48, 4)
    assert (np.abs(d - out.depth[..., None]) < 1e-7).any(axis=-1).all()


def test_the_same_camera_gives_the_frame_itself_and_a_source_wraps_any_frames(render, helpers):
    frame = _frame(render, K, SHAPE, _boxes(helpers))
    assert resample_frame(frame, K, *SHAPE) is frame
    source = ResampledFrames([frame, frame], {"fx": 50, "fy": 50, "cx": 24, "cy": 16,
                                              "width": 48, "height": 32})  # fmt: skip
    assert len(source) == 2 and source[1].depth.shape == (32, 48)


@pytest.mark.parametrize(
    ("camera", "message"),
    [
        ({"fx": 50, "fy": 50, "cx": 24, "cy": 16, "width": 48}, r"missing \['height'\]"),
        ({"fx": 50, "fy": 50, "cx": 24, "cy": 16, "width": 48, "height": 32, "f": 1},
         r"unknown \['f'\]"),
        ({"fx": 50, "fy": 50, "cx": 24, "cy": 16, "width": 48, "height": 0}, "positive ints"),
        ({"fx": 50, "fy": 50, "cx": 24, "cy": 16, "width": 48.5, "height": 32}, "positive ints"),
        ({"fx": -5, "fy": 50, "cx": 24, "cy": 16, "width": 48, "height": 32}, "data.camera"),
        ({"fx": 50, "fy": 50, "cx": 240, "cy": 16, "width": 48, "height": 32}, "data.camera"),
    ],
)  # fmt: skip
def test_a_bad_camera_is_refused_naming_the_problem(camera, message):
    with pytest.raises(ValueError, match=message):
        camera_matrix(camera, "data.camera")
