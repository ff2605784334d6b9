"""Signed distance fields on a regular grid, built from watertight meshes.

The grasp labeller and the analytic grasp check test millions of gripper boxes against objects;
an exact mesh query per box is far too slow, so objects are turned once into a sampled signed
distance field (negative inside) and queried by trilinear interpolation.

How the grid is built (all vectorised, no per-point mesh queries):

1. Dense surface samples with their face normals.
2. The grid nodes nearest to samples are marked; a Euclidean distance transform gives every node
   its distance to the marked set (accurate to about one cell).
3. Nodes within a narrow band of the surface get an accurate signed distance from their nearest
   samples ``q`` with normals ``n``: ``|(x - q) . n|`` (exact on planes, second order on curved
   surfaces), never less than ``|x - q|`` minus the sampling radius, signed by a vote of the
   nearest samples' planes.
4. Outside the band the sign comes from a flood fill: band-free regions connected to the grid
   boundary are outside, the others inside. The band is several cells thick, so a watertight
   surface always separates them.

Accuracy: in the band, trilinear interpolation reproduces planes exactly and is off by at most
about half a cell near edges, tips and walls thinner than a cell; :attr:`SDFGrid.error_bound`
reports that so callers can stay conservative. Farther out the field is a lower bound of the true
distance (up to two cells short). Beyond the grid it returns the distance to the object's
bounding box, again a lower bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree

_BAND_CELLS = 2.5  # half width of the accurate band, in cells
_PAD_CELLS = 4  # grid padding around the bounding box, in cells
_SIGN_VOTES = 4  # nearest samples voting on the sign of a band node


@dataclass(frozen=True)
class SDFGrid:
    """Signed distance samples ``values[i, j, k]`` at ``origin + spacing * (i, j, k)``.

    Attributes:
        origin: (3,) position of node (0, 0, 0).
        spacing: cell size (same units as the mesh).
        values: (nx, ny, nz) float32 signed distances, negative inside.
        bounds: (2, 3) bounding box of the object itself (used beyond the grid).
    """

    origin: np.ndarray
    spacing: float
    values: np.ndarray
    bounds: np.ndarray

    @property
    def error_bound(self) -> float:
        """Half a cell: the worst interpolation error near edges and thin walls."""
        return 0.5 * self.spacing

    def scaled(self, scale: float) -> SDFGrid:
        """The field of the same object scaled about the origin: ``sdf_s(x) = s * sdf(x / s)``."""
        if not scale > 0:
            raise ValueError(f"scale must be positive, got {scale}")
        return SDFGrid(
            origin=self.origin * scale,
            spacing=self.spacing * scale,
            values=(self.values * scale).astype(np.float32),
            bounds=self.bounds * scale,
        )

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Signed distance at (M, 3) points -> (M,). Trilinear inside the grid."""
        points = np.asarray(points, dtype=np.float64)
        idx = (points - self.origin) / self.spacing
        shape = np.array(self.values.shape)
        inside = np.all((idx >= 0) & (idx <= shape - 1), axis=1)
        out = np.empty(len(points))
        if inside.any():
            out[inside] = ndimage.map_coordinates(
                self.values, idx[inside].T, order=1, mode="nearest", prefilter=False
            )
        if not inside.all():
            p = points[~inside]
            gap = np.maximum(np.maximum(self.bounds[0] - p, p - self.bounds[1]), 0.0)
            out[~inside] = np.linalg.norm(gap, axis=1)
        return out

    @classmethod
    def from_mesh(
        cls,
        mesh: trimesh.Trimesh,
        resolution: int = 96,
        samples_per_cell_area: float = 4.0,
        seed: int = 0,
    ) -> SDFGrid:
        """Build the field of a watertight mesh.

        Args:
            mesh: watertight, consistently wound (outward normals).
            resolution: number of cells along the longest bounding-box side.
            samples_per_cell_area: surface samples per cell face area (density of step 1).
            seed: for the surface sampling (the field is deterministic given the seed).
        """
        if resolution < 8:
            raise ValueError(f"SDF resolution must be at least 8, got {resolution}")
        if not mesh.is_watertight:
            raise ValueError("SDFGrid.from_mesh needs a watertight mesh (inside/outside undefined)")
        bounds = np.asarray(mesh.bounds, dtype=np.float64)
        extent = bounds[1] - bounds[0]
        spacing = float(extent.max()) / resolution
        if spacing <= 0:
            raise ValueError("mesh is degenerate: zero bounding-box extent")
        origin = bounds[0] - _PAD_CELLS * spacing
        shape = np.ceil(extent / spacing).astype(int) + 2 * _PAD_CELLS + 1

        n_samples = int(np.clip(samples_per_cell_area * mesh.area / spacing**2, 2e4, 1.5e6))
        samples, face_idx = trimesh.sample.sample_surface(mesh, n_samples, seed=seed)
        normals = mesh.face_normals[face_idx]

        marked = np.zeros(shape, dtype=bool)
        nodes = np.clip(np.rint((samples - origin) / spacing).astype(int), 0, shape - 1)
        marked[nodes[:, 0], nodes[:, 1], nodes[:, 2]] = True
        dist = ndimage.distance_transform_edt(~marked) * spacing

        grid_axes = [origin[i] + spacing * np.arange(shape[i]) for i in range(3)]
        band = dist <= _BAND_CELLS * spacing
        band_idx = np.nonzero(band)
        band_pts = np.stack([grid_axes[i][band_idx[i]] for i in range(3)], axis=1)
        tree = cKDTree(samples)
        # The bound only prunes the search: band nodes have samples well within it.
        dists, nearest = tree.query(
            band_pts, k=_SIGN_VOTES, distance_upper_bound=(_BAND_CELLS + 2.0) * spacing
        )
        found = nearest < len(samples)
        nearest = np.where(found, nearest, 0)
        plane = np.einsum("nkj,nkj->nk", band_pts[:, None, :] - samples[nearest], normals[nearest])
        plane = np.where(found, plane, 0.0)
        # Sign by a vote of the nearest samples' planes: one sample alone gets it wrong next to
        # reflex edges, where the nearest sample can lie on a face whose plane misses the point.
        sign = np.where(plane.sum(axis=1) < 0.0, -1.0, 1.0)
        # The plane distance is exact next to flat faces; the point distance minus the sampling
        # radius is a lower bound everywhere; the larger of the two keeps both properties.
        sample_radius = 2.0 * np.sqrt(mesh.area / n_samples)
        magnitude = np.maximum(np.abs(plane[:, 0]), dists[:, 0] - sample_radius)
        band_vals = np.where(found[:, 0], sign * magnitude, np.nan)

        # Flood fill: the band-free region touching the grid boundary is outside.
        labels, _ = ndimage.label(~band)
        boundary_labels = np.unique(
            np.concatenate(
                [
                    labels[[0, -1], :, :].ravel(),
                    labels[:, [0, -1], :].ravel(),
                    labels[:, :, [0, -1]].ravel(),
                ]
            )
        )
        outside = np.isin(labels, boundary_labels[boundary_labels > 0])
        # The distance transform measures to the nodes nearest the samples, up to half a cell
        # diagonal off the surface; shifting by that keeps the far field a lower bound.
        slack = 0.5 * np.sqrt(3.0) * spacing
        values = np.where(outside, np.maximum(dist - slack, 0.0), -(dist + slack))
        values[band_idx] = np.where(np.isnan(band_vals), values[band_idx], band_vals)
        return cls(origin=origin, spacing=spacing, values=values.astype(np.float32), bounds=bounds)
