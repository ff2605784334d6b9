"""A contact sheet of object instances: one row per category, grasp-success colours per tile.

Each tile is a ray-cast render (:mod:`scenegrasp.vis.render`) of one canonical mesh; when grasp
labels are given, every visible surface point takes the colour of its nearest labelled point
(green: a collision-free antipodal grasp exists there, red: none). Captions give the instance id,
the labels' metric scale and the graspable fraction. The sheet is composed with matplotlib (Agg,
no pyplot state) at an exact pixel size, see :func:`grid_image_size`, and written atomically.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from scenegrasp.gripper import grasp_pose
from scenegrasp.objects.categories import (
    CATEGORY_NAMES,
    DISTRACTOR,
    get_category,
)
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.objects.object_set import ObjectSet
from scenegrasp.utils.io import atomic_path
from scenegrasp.vis.render import (
    DEFAULT_MESH_COLOR,
    GRASP_FAIL_COLOR,
    GRASP_SUCCESS_COLOR,
    auto_camera,
    draw_grippers,
    grasp_success_colors,
    render_mesh,
)

# Layout in pixels (the figure is drawn at DPI so that 1 pt = DPI / 72 px).
DPI = 100
PAD = 10
ROW_LABEL_W = 96
CAPTION_H = 44
TITLE_H = 44
NO_TITLE_H = PAD
LEGEND_H = 34
TILE_BACKGROUND = (247, 247, 249)
_ROW_ORDER = (*CATEGORY_NAMES, DISTRACTOR.name)


@dataclass
class GridItem:
    """One object instance of the sheet.

    ``mesh`` must be in the canonical frame of ``labels.points`` (centred, unit bbox diagonal).
    ``caption`` is an optional extra caption line.
    """

    category: str
    instance_id: str
    mesh: trimesh.Trimesh
    labels: GraspLabels | None = None
    caption: str | None = None


def grid_image_size(
    n_rows: int, n_cols: int, image_size: int = 160, has_title: bool = True
) -> tuple[int, int]:
    """``(width, height)`` in pixels of a sheet with ``n_rows`` categories and ``n_cols`` tiles."""
    if n_rows <= 0 or n_cols <= 0 or image_size <= 0:
        raise ValueError(
            f"rows, columns and image_size must be positive: {n_rows, n_cols, image_size}"
        )
    width = ROW_LABEL_W + n_cols * (image_size + PAD) + PAD
    height = (
        (TITLE_H if has_title else NO_TITLE_H) + n_rows * (image_size + CAPTION_H + PAD) + LEGEND_H
    )
    return width, height


def _coerce_item(item: GridItem | Mapping[str, Any], k: int) -> GridItem:
    if isinstance(item, Mapping):
        try:
            item = GridItem(**item)
        except TypeError as exc:
            raise ValueError(f"item {k}: {exc}") from exc
    if not isinstance(item, GridItem):
        raise TypeError(f"item {k} must be a GridItem or a mapping, got {type(item).__name__}")
    if not isinstance(item.mesh, trimesh.Trimesh) or len(item.mesh.faces) == 0:
        raise ValueError(f"item {k} ({item.instance_id}): mesh must be a non-empty trimesh.Trimesh")
    return item


def _check_frames(item: GridItem) -> None:
    """Labels are canonical: their points must lie on (within 5 % of) the mesh's bounding box."""
    if item.labels is None or len(item.labels.points) == 0:
        return
    lo, hi = item.mesh.bounds
    tol = 0.05 * float(np.linalg.norm(hi - lo))
    p = np.asarray(item.labels.points, dtype=np.float64)
    if np.any(p < lo - tol) or np.any(p > hi + tol):
        raise ValueError(
            f"{item.category}/{item.instance_id}: the grasp-label points (extent "
            f"{p.min(0).round(3)}..{p.max(0).round(3)}) do not lie on the mesh (bounds "
            f"{lo.round(3)}..{hi.round(3)}); the mesh must be in the labels' canonical frame "
            "(centred, unit bbox diagonal, see scenegrasp.objects.canonical.canonicalize)"
        )


def render_tile(
    item: GridItem,
    image_size: int = 160,
    azimuth_deg: float = 35.0,
    elevation_deg: float = 25.0,
    grippers: int = 0,
) -> np.ndarray:
    """(S, S, 3) uint8 render of one item, grasp-success coloured when it has labels.

    ``grippers`` > 0 draws that many successful grasps (evenly spread over the successes).
    """
    _check_frames(item)
    camera = auto_camera(item.mesh, azimuth_deg, elevation_deg, image_size)
    labels = item.labels
    point_colors = None
    if labels is not None and len(labels.points):
        point_colors = (labels.points, grasp_success_colors(labels.success))
    img = render_mesh(
        item.mesh,
        camera,
        color=DEFAULT_MESH_COLOR,
        point_colors=point_colors,
        background=TILE_BACKGROUND,
    )
    if grippers > 0 and labels is not None and np.any(labels.success):
        ok = np.flatnonzero(labels.success)
        pick = ok[np.linspace(0, len(ok) - 1, min(grippers, len(ok))).round().astype(int)]
        poses = grasp_pose(
            labels.metric_contacts()[pick],
            labels.approach[pick],
            labels.baseline[pick],
            labels.width[pick],
        )
        img = draw_grippers(img, camera, poses, labels.width[pick], scale=labels.scale)
    return img


def _caption_lines(item: GridItem, max_chars: int) -> list[str]:
    def fit(s: str) -> str:
        return s if len(s) <= max_chars else s[: max(1, max_chars - 1)] + "…"

    lines = [fit(item.instance_id)]
    if item.labels is not None:
        pct = 100.0 * item.labels.graspable_fraction
        lines.append(fit(f"s={item.labels.scale:.3f} m · {pct:.0f}% graspable"))
    else:
        lines.append(fit("no grasp labels"))
    if item.caption:
        lines.append(fit(item.caption))
    return lines


def write_object_grid(
    items: Sequence[GridItem | Mapping[str, Any]],
    path: str | os.PathLike,
    columns_per_category: int = 4,
    image_size: int = 160,
    title: str | None = None,
    *,
    azimuth_deg: float = 35.0,
    elevation_deg: float = 25.0,
    grippers_per_tile: int = 0,
) -> Path:
    """Render the items into one PNG: a row per category, up to ``columns_per_category`` each.

    Rows follow the NOCS category order with distractors last; within a row items keep their
    order and those beyond ``columns_per_category`` are left out. The PNG is
    :func:`grid_image_size` pixels large and replaces ``path`` atomically.

    Args:
        items: :class:`GridItem` records (or mappings with its fields).
        path: output ``.png``; parent folders are created.
        image_size: tile side in pixels.
        title: optional heading.
        grippers_per_tile: draw this many successful grasps on each labelled tile.
    Returns:
        The written path.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    if len(items) == 0:
        raise ValueError("write_object_grid: no items to draw (the item list is empty)")
    if columns_per_category <= 0:
        raise ValueError(f"columns_per_category must be positive, got {columns_per_category}")
    if image_size < 16:
        raise ValueError(f"image_size must be at least 16 px, got {image_size}")
    recs = [_coerce_item(it, k) for k, it in enumerate(items)]
    rows: dict[str, list[GridItem]] = {}
    for rec in recs:
        rec.category = get_category(rec.category).name
        rows.setdefault(rec.category, []).append(rec)
    names = sorted(rows, key=_ROW_ORDER.index)
    n_cols = min(columns_per_category, max(len(v) for v in rows.values()))
    width, height = grid_image_size(len(names), n_cols, image_size, title is not None)

    fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI, facecolor="white")
    FigureCanvasAgg(fig)
    top = TITLE_H if title is not None else NO_TITLE_H
    font = float(np.clip(image_size / 20.0, 5.5, 8.5))
    max_chars = int(image_size / (font * 0.62))
    if title is not None:
        fig.text(0.5, 1 - (TITLE_H / 2) / height, title, ha="center", va="center",
                 fontsize=13, fontweight="bold", color="#222222")  # fmt: skip
    cell_h = image_size + CAPTION_H + PAD
    for r, name in enumerate(names):
        y_tile_top = top + r * cell_h  # pixels from the top
        cat = get_category(name)
        label = f"{name}\n(NOCS {cat.nocs_id})"
        fig.text(PAD / width, 1 - (y_tile_top + image_size / 2) / height, label,
                 ha="left", va="center", fontsize=10, fontweight="bold", color="#333333",
                 linespacing=1.4)  # fmt: skip
        for c, rec in enumerate(rows[name][:n_cols]):
            x0 = ROW_LABEL_W + c * (image_size + PAD)
            ax = fig.add_axes(
                (x0 / width, 1 - (y_tile_top + image_size) / height,
                 image_size / width, image_size / height)
            )  # fmt: skip
            ax.imshow(
                render_tile(rec, image_size, azimuth_deg, elevation_deg, grippers_per_tile),
                interpolation="none",
            )
            ax.set_xticks([])
            ax.set_yticks([])
            for spine in ax.spines.values():
                spine.set_edgecolor("#d0d0d4")
                spine.set_linewidth(0.8)
            for k, line in enumerate(_caption_lines(rec, max_chars)):
                fig.text(
                    (x0 + image_size / 2) / width,
                    1 - (y_tile_top + image_size + 4 + k * font * 1.45 * DPI / 72) / height,
                    line, ha="center", va="top", fontsize=font,
                    fontweight="bold" if k == 0 else "normal",
                    color="#222222" if k == 0 else "#555555",
                )  # fmt: skip
    from matplotlib.artist import Artist

    handles: list[Artist] = [
        Patch(facecolor=GRASP_SUCCESS_COLOR, edgecolor="none", label="graspable point"),
        Patch(facecolor=GRASP_FAIL_COLOR, edgecolor="none", label="no collision-free grasp"),
        Patch(facecolor=DEFAULT_MESH_COLOR, edgecolor="#999999", label="unlabelled object"),
    ]
    if grippers_per_tile > 0:
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], color=(1.0, 190 / 255, 0.0), label="sampled grasp"))
    fig.legend(
        handles=handles, loc="center", ncol=len(handles), frameon=False, fontsize=9,
        bbox_to_anchor=(0.5, (LEGEND_H / 2) / height), handlelength=1.4,
    )  # fmt: skip

    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI, facecolor="white")
    return path


def load_grid_items(
    root: str | os.PathLike, per_category: int = 4, split: str = "train"
) -> list[GridItem]:
    """Read up to ``per_category`` instances per category from an object-set root.

    The root is read with :class:`~scenegrasp.objects.object_set.ObjectSet`; of an instance's
    label files the middle scale is shown.
    """
    if per_category <= 0:
        raise ValueError(f"per_category must be positive, got {per_category}")
    objects = ObjectSet(root)
    try:
        found = objects.items(split)
    except (FileNotFoundError, ValueError) as exc:
        raise ValueError(f"no objects found in split {split!r} of {root}: {exc}") from exc
    items: list[GridItem] = []
    shown: dict[str, int] = {}
    for item in found:
        if shown.get(item.category, 0) >= per_category:
            continue
        n_labels = len(item.label_paths)
        labels = ObjectSet.load_labels(item, n_labels // 2) if n_labels else None
        items.append(
            GridItem(item.category, item.instance_id, objects.load_mesh(item).mesh, labels)
        )
        shown[item.category] = shown.get(item.category, 0) + 1
    if not items:
        raise ValueError(
            f"no objects found under {objects.root / 'obj_models' / split} "
            "(expected <synset>/<instance_id>/model.obj)"
        )
    return items


def write_object_grid_from_root(
    root: str | os.PathLike,
    path: str | os.PathLike,
    per_category: int = 4,
    split: str = "train",
    title: str | None = None,
    image_size: int = 160,
    **kwargs: Any,
) -> Path:
    """:func:`load_grid_items` then :func:`write_object_grid`; the title defaults to the root."""
    items = load_grid_items(root, per_category, split)
    if title is None:
        n_lab = sum(it.labels is not None for it in items)
        title = f"{Path(root).name} / {split}: {len(items)} objects, {n_lab} with grasp labels"
    return write_object_grid(items, path, per_category, image_size, title, **kwargs)
