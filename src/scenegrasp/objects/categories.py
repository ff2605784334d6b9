"""The six NOCS categories, their ids, ShapeNet synsets, symmetry and real-world scale ranges.

Scale means the diagonal of the object's tight axis-aligned bounding box in its canonical frame,
in metres (REFERENCE section 2; ranges from ShapeNet-Sem).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Category:
    name: str
    nocs_id: int  # NOCS class id; 0 is the distractor/background class
    synset: str  # ShapeNet synset id used by NOCS obj_models/{train,val}
    symmetric: bool  # continuous symmetry about the canonical y axis
    scale_range: tuple[float, float]  # bbox diagonal in metres


CATEGORIES: dict[str, Category] = {
    c.name: c
    for c in (
        Category("bottle", 1, "02876657", True, (0.143, 0.573)),
        Category("bowl", 2, "02880940", True, (0.245, 0.504)),
        Category("camera", 3, "02942699", False, (0.146, 0.282)),
        Category("can", 4, "02946921", True, (0.122, 0.350)),
        Category("laptop", 5, "03642806", False, (0.233, 0.548)),
        Category("mug", 6, "03797390", False, (0.096, 0.352)),
    )
}
# Distractors (NOCS class 0) are objects of other shapes; scale range chosen to look like
# table-top clutter.
DISTRACTOR = Category("distractor", 0, "distractor", False, (0.10, 0.35))

CATEGORY_NAMES: tuple[str, ...] = tuple(CATEGORIES)
ALL_CATEGORIES: dict[str, Category] = {**CATEGORIES, DISTRACTOR.name: DISTRACTOR}
SYNSET_TO_CATEGORY: dict[str, Category] = {c.synset: c for c in CATEGORIES.values()}
ID_TO_CATEGORY: dict[int, Category] = {c.nocs_id: c for c in ALL_CATEGORIES.values()}


def instance_symmetric(class_id: int, handle_visible: bool | None) -> bool:
    """The NOCS symmetry rule of an instance: bottle, bowl and can always; a mug only when its
    handle is hidden (``handle_visible`` False; None counts as visible)."""
    if class_id == CATEGORIES["mug"].nocs_id:
        return handle_visible is False
    return ID_TO_CATEGORY[class_id].symmetric


def get_category(name: str) -> Category:
    """Look a category up by name (or NOCS synset), with an error that lists the valid names."""
    key = name.strip().lower()
    if key in ALL_CATEGORIES:
        return ALL_CATEGORIES[key]
    if key in SYNSET_TO_CATEGORY:
        return SYNSET_TO_CATEGORY[key]
    raise ValueError(
        f"unknown category {name!r}; valid categories are: {', '.join(ALL_CATEGORIES)}"
    )


def sample_scales(
    category: str, n: int, rng: np.random.Generator, distribution: str = "uniform"
) -> np.ndarray:
    """Sample ``n`` metric scales (bbox diagonal, metres) for a category.

    ``distribution``: ``"uniform"`` over the range, ``"stratified"`` (one uniform draw in each of n
    equal sub-intervals: the scale axis is covered evenly, as the stage-1 training set needs), or
    ``"loguniform"``. Returns shape (n,), sorted ascending for stratified.
    """
    lo, hi = get_category(category).scale_range
    if n <= 0:
        raise ValueError(f"number of scales must be positive, got {n}")
    if distribution == "uniform":
        return rng.uniform(lo, hi, size=n)
    if distribution == "stratified":
        edges = np.linspace(lo, hi, n + 1)
        return edges[:-1] + rng.uniform(0.0, 1.0, size=n) * np.diff(edges)
    if distribution == "loguniform":
        return np.exp(rng.uniform(np.log(lo), np.log(hi), size=n))
    raise ValueError(
        f"unknown scale distribution {distribution!r}; use uniform, stratified or loguniform"
    )
