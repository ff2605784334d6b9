"""Which part of a stage-1 grasp fails in the scene: the top-10 decoded grasps of each test object
(its own stage-1 embedding, its true scale, class and pose, as `scenegrasp eval
predictions=stage1`), checked by the analytic grasp test with parts replaced by the truth one at
a time (the baseline by the inward normal of the true mesh at the nearest surface point, the
width by the true mesh's thickness along it, the contact by that surface point; the approach is
always the predicted one, made orthogonal to the baseline), and the geometry of the predicted
parts against the true mesh, per category.

    python experiments/stage1_grasp_factors.py <scenes root> <stage-1 checkpoint> [frames]
"""

from __future__ import annotations

import sys

import numpy as np
import torch
import trimesh

from scenegrasp.evaluation.grasp_success import SceneGeometry, check_grasps
from scenegrasp.evaluation.oracle import evaluated_instances
from scenegrasp.evaluation.run import _mesh_lookup, _table_mode
from scenegrasp.evaluation.stage1_in_scene import Stage1InScene
from scenegrasp.gripper import grasp_pose
from scenegrasp.nocs.root import NocsRoot

TOP = 10


def main(root_dir: str, checkpoint: str, frames: int) -> None:
    root = NocsRoot(root_dir, "test", max_frames=frames)
    mesh_for = _mesh_lookup(root)
    stage1 = Stage1InScene.load(checkpoint, f"{root_dir}/embeddings.npz")
    embeddings, decoder = stage1.embeddings, stage1.decoder
    checks: dict[str, list[np.ndarray]] = {}
    geometry: dict[str, list[np.ndarray]] = {}
    for i in range(len(root)):
        frame = root[i]
        scene = SceneGeometry.from_frame(frame, mesh_for, table=_table_mode("auto"))
        for gt in evaluated_instances(frame, 1):
            s, R, t = float(gt.scale or 0.0), gt.rotation, gt.translation
            with torch.inference_mode():
                out = decoder.decode(torch.from_numpy(embeddings[gt.model_id])[None],
                                     torch.tensor([s]), torch.tensor([gt.class_id]))  # fmt: skip
            top = np.argsort(-out.grasp_prob[0].double().numpy())[:TOP]
            p = s * out.points[0].double().numpy()[top]
            a = out.approach[0].double().numpy()[top]
            b = out.baseline[0].double().numpy()[top]
            b /= np.linalg.norm(b, axis=1, keepdims=True)
            w = np.maximum(out.width[0].double().numpy()[top], 0.0)
            mesh = mesh_for(gt)
            if mesh is None:
                sys.exit(f"no mesh for {gt.model_id} in {root_dir}/obj_models")
            mesh = mesh.copy()
            mesh.apply_scale(s)
            surface, distance, face = trimesh.proximity.closest_point(mesh, p)
            inward = -mesh.face_normals[face]
            hits, rays, _ = mesh.ray.intersects_location(surface + 1e-4 * inward, inward,
                                                         multiple_hits=False)  # fmt: skip
            thickness = np.full(len(top), np.nan)
            thickness[rays] = np.linalg.norm(hits - surface[rays], axis=1)
            w_true = np.where(np.isfinite(thickness), thickness, w)
            angle = np.degrees(np.arccos(np.clip((b * inward).sum(1), -1.0, 1.0)))
            geometry.setdefault(gt.category, []).append(
                np.stack([distance, angle, w, thickness], axis=1)
            )
            variants = {"predicted": (p, b, w), "true baseline": (p, inward, w),
                        "true baseline, width": (p, inward, w_true),
                        "true baseline, width, contact": (surface, inward, w_true)}  # fmt: skip
            for name, (pp, bb, ww) in variants.items():
                aa = a - (a * bb).sum(1, keepdims=True) * bb
                c = check_grasps(scene, grasp_pose(t + pp @ R.T, aa @ R.T, bb @ R.T, ww), ww)
                checks.setdefault(name, []).append(
                    np.stack([c.collision_free, c.contact, c.in_cone, c.success], axis=1)
                )
    print(f"top {TOP} grasps of each object, {len(root)} test frames\n")
    print("| grasp | collision-free | contact | in cone | success |\n|---|---|---|---|---|")
    for name, rows in checks.items():
        print(f"| {name} | " + " | ".join(f"{v:.3f}" for v in np.concatenate(rows).mean(0)) + " |")
    print(
        "\n| category | contact to surface (mm) | baseline to inward normal (deg) "
        "| width predicted / true thickness (mm) |\n|---|---|---|---|"
    )
    for cat, rows in sorted(geometry.items()):
        g = np.concatenate(rows)
        print(
            f"| {cat} | {1000 * np.median(g[:, 0]):.1f} | {np.median(g[:, 1]):.0f} | "
            f"{1000 * np.median(g[:, 2]):.0f} / {1000 * np.nanmedian(g[:, 3]):.0f} |"
        )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 30)
