import numpy as np
import pytest
import trimesh

from scenegrasp.geometry.sdf import SDFGrid


@pytest.fixture(scope="module")
def sphere_grid():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    return mesh, SDFGrid.from_mesh(mesh, resolution=48)


def test_sphere_matches_analytic_distance(sphere_grid):
    _mesh, grid = sphere_grid
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.34, 0.34, size=(3000, 3))  # inside the padded grid
    analytic = np.linalg.norm(pts, axis=1) - 0.3
    err = np.abs(grid(pts) - analytic)
    near = np.abs(analytic) < 2 * grid.spacing
    # tessellation of the icosphere itself is ~1e-3 off the true sphere
    assert err[near].max() < 0.25 * grid.spacing + 2e-3
    assert err.max() < 2 * grid.spacing + 2e-3
    assert np.all(
        np.sign(grid(pts[np.abs(analytic) > grid.spacing]))
        == np.sign(analytic[np.abs(analytic) > grid.spacing])
    )


def test_against_trimesh_exact_distance_on_concave_mesh():
    cup = trimesh.creation.annulus(r_min=0.2, r_max=0.25, height=0.4, sections=48)
    base = trimesh.creation.cylinder(radius=0.25, height=0.04, sections=48).apply_translation(
        (0, 0, -0.2)
    )
    mesh = trimesh.boolean.union([cup, base], engine="manifold")
    grid = SDFGrid.from_mesh(mesh, resolution=64)
    rng = np.random.default_rng(1)
    pts = rng.uniform(mesh.bounds[0], mesh.bounds[1], size=(2000, 3))
    exact = -trimesh.proximity.signed_distance(mesh, pts)  # trimesh: positive inside
    err = grid(pts) - exact
    assert np.abs(err).max() < 2 * grid.spacing
    # never claims more clearance than the error bound allows: keeps collision tests conservative
    assert np.all(err <= grid.error_bound + 1e-9)
    near = np.abs(exact) < 2 * grid.spacing
    assert np.abs(err[near]).max() < grid.error_bound


def test_scaled_field_is_scaled_distance(sphere_grid):
    _, grid = sphere_grid
    pts = np.random.default_rng(2).uniform(-0.3, 0.3, size=(500, 3))
    big = grid.scaled(2.5)
    np.testing.assert_allclose(big(pts * 2.5), 2.5 * grid(pts), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="positive"):
        grid.scaled(0.0)


def test_outside_grid_is_lower_bound(sphere_grid):
    _, grid = sphere_grid
    far = np.array([[2.0, 0.0, 0.0], [0.0, -1.5, 1.5]])
    analytic = np.linalg.norm(far, axis=1) - 0.3
    d = grid(far)
    assert np.all(d <= analytic + 1e-9) and np.all(d > 0)


def test_refuses_open_mesh():
    mesh = trimesh.creation.box()
    mesh.update_faces(np.arange(len(mesh.faces) - 1))
    with pytest.raises(ValueError, match="watertight"):
        SDFGrid.from_mesh(mesh)
