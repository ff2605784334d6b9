"""Why the bowl made of one sheet loses its grasps after repair: the labeller's collision SDF.

The `sheet` breakage leaves a bowl's wall as one skin; `winding` rebuilds it `min_wall` thick
(2.9 mm at the bench's scale, against the original's 7.6 mm). This labels the intact bowl and
the repaired one with the fast labeller at three SDF resolutions and prints the graspable
fractions. A collision SDF whose cells are not much finer than the wall fuses it, and the
top-down pinches of the rim collide.

    python experiments/repair_thin_wall_sdf.py            # ~1 min on one core
"""

from __future__ import annotations

import dataclasses

from omegaconf import OmegaConf

from scenegrasp.config import compose_config
from scenegrasp.grasps.labeller import DenseGraspLabeller, LabellerConfig
from scenegrasp.objects.breakage import break_mesh
from scenegrasp.objects.categories import get_category
from scenegrasp.objects.procedural import generate_object
from scenegrasp.objects.remesh import RemeshConfig, remesh


def main() -> None:
    cfg = compose_config("bench_repair", ["labeller=fast"])
    base = LabellerConfig(**OmegaConf.to_container(cfg.labeller, resolve=True))
    scale = get_category("bowl").scale_range[0]  # the bench's labelling scale
    original = generate_object("bowl", 0)
    repaired = remesh(break_mesh(original, "sheet", 0), RemeshConfig(method="winding"))
    print(f"bowl seed 0 at {scale:.3f} m; volume of the repaired / the original: "
          f"{repaired.volume / original.volume:.2f}")  # fmt: skip
    print("| sdf_resolution | cell (mm) | graspable, original | graspable, repaired |")
    print("|---|---|---|---|")
    for resolution in (48, 96, 160):
        labeller = DenseGraspLabeller(dataclasses.replace(base, sdf_resolution=resolution))
        fractions = [
            labeller.label_scale(labeller.prepare(mesh, seed=0), scale).graspable_fraction
            for mesh in (original, repaired)
        ]
        cell_mm = 1000 * scale * float(original.extents.max()) / resolution
        print(f"| {resolution} | {cell_mm:.1f} | {fractions[0]:.3f} | {fractions[1]:.3f} |")


if __name__ == "__main__":
    main()
