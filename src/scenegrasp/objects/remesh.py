"""Watertight remeshing of broken meshes that keeps their shape: cavities, rims, handles.

Real meshes (ShapeNet, NOCS ``obj_models``, artist meshes, scans) are rarely closed: holes, open
ends, separate intersecting parts, zero-thickness walls, flipped and duplicated faces. The
labeller needs a closed surface. Three repairs, each from a maintained library:

* ``winding`` (the default): a signed distance on a voxel grid whose sign is the generalised
  winding number (point-cloud-utils' fast winding numbers, Barill et al. 2018), so holes and open
  ends are closed where the surface implies them and intersecting parts merge into their union;
  the back side of a sheet (a zero-thickness wall: outside on both sides) is given a wall of
  ``min_wall`` behind it; the zero level set is extracted by marching cubes on the band of
  voxels around the surface. Error: about a tenth of the voxel on the surface.
* ``manifold``: point-cloud-utils' ``make_mesh_watertight`` (the Manifold algorithm, Huang et al.
  2018): wraps every surface in a thin closed shell; never fails, but a wall with a gap becomes
  two shells with a void between them and the surface moves out by about half an octree cell.
* ``meshfix``: pymeshfix (Attene 2010) per connected part, the parts united with manifold3d:
  closes holes with the smallest patch, so an open top becomes a lid and a cavity is filled.

:func:`repair_report` measures what a repair did against its source: surface distance (exact
point-to-triangle distances, both ways), volume, and the concavity (the share of the convex hull
the mesh leaves empty), which tells whether a cavity survived.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, TypeVar

import numpy as np
import trimesh

from scenegrasp.objects.canonical import MeshError

__all__ = [
    "REMESHERS",
    "RemeshConfig",
    "RepairReport",
    "concavity",
    "manifold_wrap",
    "meshfix_union",
    "oriented",
    "remesh",
    "repair_report",
    "surface_distance",
    "timed",
    "winding_remesh",
]

# the eight corners of a cube in the order point-cloud-utils' marching cubes wants
_CUBE_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                          [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])  # fmt: skip
_T = TypeVar("_T")
_COARSE = 4  # coarse-pass step, in voxels: only voxels near the surface get an exact distance
_OPEN_WINDING = 0.9  # a region away from the surface with a lower median is outside (open cup)


@dataclass(frozen=True)
class RemeshConfig:
    """Remeshing settings; lengths are fractions of the mesh's bounding-box diagonal.

    Attributes:
        method: ``winding``, ``manifold`` or ``meshfix`` (module docstring).
        voxel: grid step of ``winding`` (1/128: ~2 mm on a 25 cm object).
        min_wall: thickness given to a zero-thickness wall by ``winding`` (0.012: 3 mm on a
            25 cm object; at least a voxel, or a sheet may break up).
        manifold_resolution: octree leaves of ``manifold``.
        max_faces: ``winding`` results with more faces are decimated to this many (edge
            collapses, point-cloud-utils), kept only if still closed.
    """

    method: str = "winding"
    voxel: float = 1.0 / 128.0
    min_wall: float = 0.012
    manifold_resolution: int = 20000
    max_faces: int = 30000

    def __post_init__(self) -> None:
        if self.method not in REMESHERS:
            raise ValueError(
                f"remesh method must be one of {sorted(REMESHERS)}, got {self.method!r}"
            )
        if not 0 < self.voxel <= 0.1:
            raise ValueError(f"remesh voxel must be in (0, 0.1] of the diagonal, got {self.voxel}")
        if not self.voxel <= self.min_wall <= 0.2:
            raise ValueError(
                f"remesh min_wall must be in [voxel, 0.2] of the diagonal, got "
                f"{self.min_wall} with voxel {self.voxel}"
            )
        if self.manifold_resolution < 1000:
            raise ValueError("remesh manifold_resolution must be >= 1000")
        if self.max_faces < 100:
            raise ValueError(f"remesh max_faces must be >= 100, got {self.max_faces}")


def _arrays(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray, float]:
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    if len(f) == 0 or not np.isfinite(v).all():
        raise MeshError("mesh has no faces or non-finite vertices")
    diag = float(np.linalg.norm(np.ptp(v[f].reshape(-1, 3), axis=0)))
    if diag <= 1e-12:
        raise MeshError(f"mesh is degenerate: bounding-box diagonal {diag:g}")
    return v, f, diag


def oriented(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A copy with merged vertices, no duplicate or degenerate faces, and every connected part
    wound consistently, in the direction most of its faces had (the winding number's sign
    depends on it)."""
    out = mesh.copy()
    out.merge_vertices()
    out.update_faces(out.nondegenerate_faces())
    out.update_faces(out.unique_faces())
    out.remove_unreferenced_vertices()
    if len(out.faces) == 0:
        raise MeshError("mesh has no faces left after cleaning")
    before = out.face_normals.copy()
    trimesh.repair.fix_winding(out)  # consistent within each part, in an arbitrary direction
    flipped = np.einsum("nd,nd->n", out.face_normals, before) < 0
    part = trimesh.graph.connected_component_labels(out.face_adjacency, node_count=len(out.faces))
    # each part keeps the direction most of its faces had (an open part, such as the inside of
    # a cup, has no inside of its own to orient it by)
    share = np.bincount(part, weights=flipped) / np.bincount(part)
    faces = out.faces.copy()
    back = share[part] > 0.5
    faces[back] = faces[back][:, ::-1]
    out = trimesh.Trimesh(out.vertices, faces, process=False)
    if out.is_watertight and out.volume < 0:  # a closed mesh wound inward
        out.invert()
    return out


def _surface_terms(x: np.ndarray, mesh: trimesh.Trimesh) -> tuple[np.ndarray, ...]:
    """(N,) distance to the surface, generalised winding number, and whether the point is
    behind its nearest surface point (against the interpolated vertex normal, which lies inside
    the normal cone at edges and corners: an outside point is behind only a sheet)."""
    import point_cloud_utils as pcu

    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    x = np.ascontiguousarray(x, dtype=np.float64)
    distance, face, bary = pcu.closest_points_on_mesh(x, v, f)
    winding = np.asarray(pcu.triangle_soup_fast_winding_number(v, f, x), dtype=np.float64)
    corners = f[np.asarray(face)]  # (N, 3)
    bary = np.asarray(bary, dtype=np.float64)
    closest = np.einsum("nk,nkd->nd", bary, v[corners])
    normal = np.einsum("nk,nkd->nd", bary, np.asarray(mesh.vertex_normals)[corners])
    behind = np.einsum("nd,nd->n", x - closest, normal) < 0
    return np.asarray(distance, dtype=np.float64), winding, behind


def _open_regions(enclosed: np.ndarray, winding: np.ndarray) -> np.ndarray:
    """(X, Y, Z) bool: the 6-connected regions of ``enclosed`` whose median winding number is
    below :data:`_OPEN_WINDING` (an open cup's inside, not a solid's)."""
    from scipy import ndimage

    labels, count = ndimage.label(enclosed)
    if count == 0:
        return np.zeros_like(enclosed)
    medians = np.asarray(ndimage.median(winding, labels, np.arange(1, count + 1)))
    return np.isin(labels, 1 + np.flatnonzero(medians < _OPEN_WINDING))


def winding_remesh(mesh: trimesh.Trimesh, config: RemeshConfig | None = None) -> trimesh.Trimesh:
    """The closed surface the (possibly broken) ``mesh`` implies; see the module docstring.

    Inside is where the winding number exceeds 1/2, except in a region (away from the surface
    by more than ~a voxel) whose median winding number is below :data:`_OPEN_WINDING`: the inside
    of an open cup made of one sheet (~0.5-0.8) is outside, the inside of a closed solid with
    holes (~1) stays inside.
    """
    import point_cloud_utils as pcu

    cfg = config or RemeshConfig()
    mesh = oriented(mesh)
    v, _, diag = _arrays(mesh)
    h, wall = cfg.voxel * diag, cfg.min_wall * diag
    lo = v.min(axis=0) - (wall + 3 * h)
    dims = np.ceil((v.max(axis=0) + wall + 3 * h - lo) / h).astype(int) + 1
    grid = np.stack(np.meshgrid(*(np.arange(n) for n in dims), indexing="ij"), -1).reshape(-1, 3)
    points = lo + grid * h
    # coarse pass: voxels farther from the surface than a coarse cell take the coarse values
    coarse_idx = np.minimum(np.round(grid / _COARSE).astype(int) * _COARSE, dims - 1)
    coarse_keys, inverse = np.unique(coarse_idx @ np.array([dims[1] * dims[2], dims[2], 1]),
                                     return_inverse=True)  # fmt: skip
    coarse_points = lo + np.stack(np.unravel_index(coarse_keys, dims), -1) * h
    c_dist, c_wind, c_behind = (t[inverse.reshape(-1)] for t in _surface_terms(coarse_points, mesh))
    near = c_dist < (_COARSE * np.sqrt(3) / 2 + 2) * h + wall
    dist, wind, behind = np.full(len(points), np.inf), c_wind, c_behind
    dist[near], wind[near], behind[near] = _surface_terms(points[near], mesh)
    enclosed = (dist > 0.87 * h) & (wind > 0.5)  # 0.87 h: no 6-step crosses the surface
    outside = (wind <= 0.5) | _open_regions(enclosed.reshape(*dims), wind.reshape(*dims)).ravel()
    s = np.where(outside, dist, -dist)
    sheet_back = outside & behind
    s[sheet_back] -= wall  # the solid grows ``wall`` from a sheet into its back side
    s[np.abs(s) < 1e-6 * h] = 1e-6 * h  # a corner exactly on the level set makes MC degenerate
    cubes = np.stack(np.meshgrid(*(np.arange(n - 1) for n in dims), indexing="ij"), -1)
    corner_ids = np.ravel_multi_index(
        tuple((cubes.reshape(-1, 1, 3) + _CUBE_CORNERS[None]).transpose(2, 0, 1)), dims
    )  # (cubes, 8)
    # voxels far from the surface have no distance, only a side: a finite stand-in keeps the
    # cubes where the side changes away from the surface (across a large hole) in the surface
    s = np.where(np.isfinite(s), s, np.sign(s) * _COARSE * h)
    values = s[corner_ids]
    straddle = (values.min(axis=1) < 0) & (values.max(axis=1) > 0)
    if not straddle.any():
        raise MeshError("remeshing found no surface (the mesh encloses nothing at this voxel)")
    verts, faces = pcu.marching_cubes_sparse_voxel_grid(
        s, points, np.ascontiguousarray(corner_ids[straddle], dtype=np.int32), 0.0
    )
    out = trimesh.Trimesh(np.asarray(verts), np.asarray(faces), process=True)
    out.update_faces(out.nondegenerate_faces())
    out.remove_unreferenced_vertices()
    if not out.is_watertight:
        trimesh.repair.fill_holes(out)  # cracks of marching cubes' ambiguous faces
    trimesh.repair.fix_normals(out)
    return _decimated(out, cfg.max_faces)


def _decimated(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    import point_cloud_utils as pcu

    if len(mesh.faces) <= max_faces:
        return mesh
    v, f, _, _ = pcu.decimate_triangle_mesh(np.ascontiguousarray(mesh.vertices, np.float64),
                                            np.ascontiguousarray(mesh.faces, np.int32),
                                            int(max_faces))  # fmt: skip
    out = trimesh.Trimesh(np.asarray(v), np.asarray(f), process=True)
    if not out.is_watertight or out.volume <= 0:
        return mesh  # edge collapses broke it: the full-resolution surface is closed
    trimesh.repair.fix_normals(out)
    return out


def manifold_wrap(mesh: trimesh.Trimesh, config: RemeshConfig | None = None) -> trimesh.Trimesh:
    """point-cloud-utils' Manifold wrap (deterministic seed)."""
    import point_cloud_utils as pcu

    cfg = config or RemeshConfig(method="manifold")
    v, f, _ = _arrays(mesh)
    verts, faces = pcu.make_mesh_watertight(v, f, resolution=cfg.manifold_resolution, seed=0)
    out = trimesh.Trimesh(np.asarray(verts), np.asarray(faces), process=True)
    trimesh.repair.fix_normals(out)
    return out


def meshfix_union(mesh: trimesh.Trimesh, config: RemeshConfig | None = None) -> trimesh.Trimesh:
    """pymeshfix on every connected part (it keeps only the largest), united with manifold3d."""
    import manifold3d
    import pymeshfix

    _arrays(mesh)
    parts = []
    for part in mesh.split(only_watertight=False):
        if len(part.faces) < 4:
            continue
        fixer = pymeshfix.MeshFix(np.asarray(part.vertices, float), np.asarray(part.faces))
        fixer.repair()
        if len(fixer.faces) == 0:
            continue
        solid = manifold3d.Manifold(manifold3d.Mesh(
            vert_properties=np.asarray(fixer.points, dtype=np.float32),
            tri_verts=np.asarray(fixer.faces, dtype=np.uint32)))  # fmt: skip
        if solid.status() == manifold3d.Error.NoError and not solid.is_empty():
            parts.append(solid)
    if not parts:
        raise MeshError("meshfix closed none of the mesh's parts")
    union = manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)
    result = union.to_mesh()
    out = trimesh.Trimesh(np.asarray(result.vert_properties)[:, :3], np.asarray(result.tri_verts))
    trimesh.repair.fix_normals(out)
    return out


REMESHERS: dict[str, Callable[..., trimesh.Trimesh]] = {
    "winding": winding_remesh,
    "manifold": manifold_wrap,
    "meshfix": meshfix_union,
}


def remesh(mesh: trimesh.Trimesh, config: RemeshConfig | None = None) -> trimesh.Trimesh:
    """The closed surface of ``mesh`` by ``config.method``.

    Raises:
        MeshError: the result is not a watertight volume with positive volume.
    """
    cfg = config or RemeshConfig()
    out = REMESHERS[cfg.method](mesh, cfg)
    if not out.is_watertight or out.volume <= 0:
        raise MeshError(
            f"remeshing ({cfg.method}) gave no closed volume ({len(out.faces)} faces, "
            f"watertight {out.is_watertight}, volume {out.volume:g})"
        )
    return out


# --------------------------------------------------------------------------------------------
# What a repair did
# --------------------------------------------------------------------------------------------


def surface_distance(
    a: trimesh.Trimesh, b: trimesh.Trimesh, n: int = 20000, seed: int = 0
) -> float:
    """Mean two-sided distance between two surfaces: ``n`` area-uniform samples of each, exact
    distance to the other's triangles (no sampling floor, unlike point-to-point Chamfer)."""
    import point_cloud_utils as pcu

    rng = np.random.default_rng(seed)
    total = 0.0
    for src, dst in ((a, b), (b, a)):
        points, _ = trimesh.sample.sample_surface(src, n, seed=int(rng.integers(2**31)))
        d, _, _ = pcu.closest_points_on_mesh(np.ascontiguousarray(points, dtype=np.float64),
                                            np.ascontiguousarray(dst.vertices, dtype=np.float64),
                                            np.ascontiguousarray(dst.faces, dtype=np.int32))  # fmt: skip
        total += float(np.mean(d))
    return total / 2.0


def concavity(mesh: trimesh.Trimesh) -> float:
    """Share of the convex hull's volume a closed mesh leaves empty (0: convex)."""
    hull = mesh.convex_hull.volume
    return float(max(0.0, 1.0 - mesh.volume / hull)) if hull > 0 else 0.0


@dataclass(frozen=True)
class RepairReport:
    """What a repair did to one mesh (lengths as fractions of the source's bbox diagonal).

    Attributes:
        method: ``none`` (already closed), ``clean`` (merged, de-duplicated, holes filled by
            trimesh), ``winding``, ``manifold``, ``meshfix`` or ``hull``.
        surface_distance: :func:`surface_distance` to the source surface.
        volume: enclosed volume, source units cubed.
        concavity: :func:`concavity` of the result (a mug or bowl keeps ~0.4-0.7).
        faces_in, faces_out: face counts of source and result.
        seconds: wall time of the repair.
    """

    method: str
    surface_distance: float
    volume: float
    concavity: float
    faces_in: int
    faces_out: int
    seconds: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary(self) -> str:
        return (f"repair {self.method}: surface distance {100 * self.surface_distance:.2f} % of "
                f"the diagonal, volume {self.volume:.4g}, concavity {self.concavity:.2f}, "
                f"{self.faces_in} -> {self.faces_out} faces in {self.seconds:.1f} s")  # fmt: skip


def repair_report(
    source: trimesh.Trimesh, repaired: trimesh.Trimesh, method: str, seconds: float
) -> RepairReport:
    """Measure ``repaired`` against the ``source`` it was made from."""
    _, _, diag = _arrays(source)
    same = repaired is source
    distance = 0.0 if same else surface_distance(source, repaired) / diag
    return RepairReport(method=method, surface_distance=distance, volume=float(repaired.volume),
                        concavity=concavity(repaired), faces_in=len(source.faces),
                        faces_out=len(repaired.faces), seconds=float(seconds))  # fmt: skip


def timed(fn: Callable[[], _T]) -> tuple[_T, float]:
    """``fn()`` and its wall time in seconds."""
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start
