"""The scale figure (paper Fig. 4): one object decoded at several scales, one PNG."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from matplotlib.image import imread

from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig
from scenegrasp.vis.render import GRASP_FAIL_COLOR, GRASP_SUCCESS_COLOR
from scenegrasp.vis.scale_figure import (
    decode_at_scales,
    scale_figure_size,
    select_grasps,
    write_scale_figure,
)

SCALES = (0.1, 0.2, 0.35)


@pytest.fixture(scope="module")
def model() -> ShapeGraspAE:
    torch.manual_seed(0)
    config = ShapeGraspAEConfig(
        n_points=200, embedding_dim=8, encoder_point_widths=(8,), encoder_global_widths=(16,),
        decoder_widths=(16,),
    )  # fmt: skip
    return ShapeGraspAE(config)


@pytest.fixture(scope="module")
def points() -> np.ndarray:
    p = np.random.default_rng(0).normal(size=(128, 3))
    return 0.3 * p / np.linalg.norm(p, axis=1, keepdims=True)  # a sphere of diameter 0.6


def _near(image: np.ndarray, color, tol: float = 0.08) -> int:
    return int(np.sum(np.all(np.abs(image[..., :3] - np.asarray(color)) < tol, axis=-1)))


def test_png_has_the_expected_size_and_content(model, points, tmp_path):
    model.train()
    path = write_scale_figure(model, points, SCALES, tmp_path / "sub" / "fig.png", panel_size=200)
    assert path.is_file() and not list(path.parent.glob(".*tmp*"))  # atomic: no temp left
    image = imread(path)
    width, height = scale_figure_size(len(SCALES), 200)
    assert image.shape[:2] == (height, width)
    background = np.all(image[..., :3] > 0.98, axis=-1)
    assert 0.02 < 1 - background.mean() < 0.6  # drawn, not blank, not filled
    # predicted points in both colours (an untrained net predicts ~0.5 everywhere)
    assert _near(image, GRASP_SUCCESS_COLOR) > 20 and _near(image, GRASP_FAIL_COLOR) > 20
    assert model.training  # the mode it was in is restored


def test_decoding_is_one_embedding_at_every_scale(model, points):
    out = decode_at_scales(model, points, SCALES)
    assert out.points.shape == (3, 200, 3) and out.grasp_prob.shape == (3, 200)
    with torch.no_grad():
        emb = model.encode(torch.as_tensor(points, dtype=torch.float32)[None])
        ref = model.decode(emb, torch.tensor([SCALES[1]]))
    torch.testing.assert_close(out.points[1:2], ref.points)


def test_bad_inputs_are_refused(model, points, tmp_path):
    with pytest.raises(ValueError, match="scales"):
        write_scale_figure(model, points, [], tmp_path / "a.png")
    with pytest.raises(ValueError, match="scales"):
        write_scale_figure(model, points, [0.1, -0.2], tmp_path / "a.png")
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        write_scale_figure(model, points[:, :2], SCALES, tmp_path / "a.png")
    with pytest.raises(TypeError, match="ShapeGraspAE"):
        write_scale_figure(object(), points, SCALES, tmp_path / "a.png")
    assert not (tmp_path / "a.png").exists()


def test_selected_grasps_are_the_most_confident_and_spread():
    pts = np.array([[0.0, 0, 0], [0.01, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    prob = np.array([0.9, 0.95, 0.5, 0.1])
    assert select_grasps(pts, prob, 2, min_spacing=0.1).tolist() == [1, 2]
    assert select_grasps(pts, prob, 10, min_spacing=0.0).tolist() == [1, 0, 2, 3]
