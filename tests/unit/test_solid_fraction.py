"""Accuracy of the sub-cell solid fraction of sphere clumps (error stated in coupler.native.solid)."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.native.grid import Grid
from coupler.native.solid import solid_fraction


@pytest.mark.parametrize(("cells_per_d", "tolerance"), [(8, 5e-3), (16, 1e-3)])
def test_sphere_volume_error_at_stated_bound(cells_per_d, tolerance):
    d = 0.1
    dx = d / cells_per_d
    n = 2 * cells_per_d
    grid = Grid((0.0, 0.0, 0.0), (n, n, n), (dx, dx, dx))
    rng = np.random.default_rng(11)
    exact = np.pi / 6.0 * d**3
    for _ in range(4):
        centre = np.full((1, 3), d) + rng.uniform(-0.5 * dx, 0.5 * dx, (1, 3))
        solid = solid_fraction(grid, centre, np.array([0.5 * d]), np.array([0]), 1, n_sub=4)
        for loc in ("ccc", "fcc", "cfc", "ccf"):
            vol = solid.alpha[loc].sum() * grid.cell_volume
            assert abs(vol / exact - 1.0) <= tolerance, (loc, vol / exact - 1.0)
        assert abs(solid.body_volume()[0] / exact - 1.0) <= tolerance


def test_overlapping_spheres_of_one_grain_count_once():
    """Two overlapping spheres of one grain: the lens is counted once (union volume)."""
    r = 0.04
    sep = 0.04  # centre distance; lens volume pi (4r + s)(2r - s)^2 / 12
    union = 2 * (4.0 / 3.0 * np.pi * r**3) - np.pi * (4 * r + sep) * (2 * r - sep) ** 2 / 12.0
    dx = 0.005
    grid = Grid((0.0, 0.0, 0.0), (40, 24, 24), (dx, dx, dx))
    centres = np.array([[0.08, 0.06, 0.06], [0.12, 0.06, 0.06]])
    solid = solid_fraction(grid, centres, np.array([r, r]), np.array([0, 0]), 1, n_sub=4)
    assert abs(solid.solid_volume() / union - 1.0) <= 2e-3
    assert solid.alpha["ccc"].max() <= 1.0 + 1e-12


def test_periodic_grain_across_the_boundary_keeps_its_volume():
    d = 0.08
    dx = 0.01
    grid = Grid((0.0, 0.0, 0.0), (12, 12, 12), (dx, dx, dx), (True, True, False))
    centre = np.array([[0.001, 0.119, 0.06]])
    solid = solid_fraction(grid, centre, np.array([0.5 * d]), np.array([0]), 1, n_sub=4)
    exact = np.pi / 6.0 * d**3
    assert abs(solid.solid_volume() / exact - 1.0) <= 1e-2
    assert np.array_equal(solid.alpha["fcc"][0], solid.alpha["fcc"][-1])
    assert np.array_equal(solid.alpha["cfc"][:, 0], solid.alpha["cfc"][:, -1])
