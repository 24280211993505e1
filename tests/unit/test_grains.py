"""Grains: union mass properties (closed forms, quadrature order, invariance), shapes, thesis classes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coupler.grains import Grain, GrainError, describe, thesis_classes, union_mass_properties


def lens_union(r1: float, r2: float, d: float):
    """Closed-form union of two spheres on the x axis (sphere - lens caps), unit density.

    Returns volume, centroid x and the inertia about the centroid (axial, transverse),
    from the standard spherical-cap formulas (cap height h of a sphere of radius R:
    V = pi h^2 (3R - h)/3, centroid at R - 3(2R - h)^2 / (4(3R - h)) from the centre,
    axial moment pi h^3 (20 R^2 - 15 R h + 3 h^2)/30).
    """

    def cap(R, h):
        v = math.pi * h * h * (3 * R - h) / 3
        zc = 3 * (2 * R - h) ** 2 / (4 * (3 * R - h))  # from the centre, towards the cap
        i_axial = math.pi * h**3 * (20 * R * R - 15 * R * h + 3 * h * h) / 30
        # Second moment along the axis about the sphere centre: integral of z^2 over the cap.
        z2 = math.pi * ((R * R * (R**3 - (R - h) ** 3) / 3) - (R**5 - (R - h) ** 5) / 5)
        return v, zc, i_axial, z2

    s = (d * d + r1 * r1 - r2 * r2) / (2 * d)
    h1, h2 = r1 - s, r2 - (d - s)
    v1, v2 = 4 / 3 * math.pi * r1**3, 4 / 3 * math.pi * r2**3
    c1v, c1z, c1a, c1z2 = cap(r1, h1)  # cap of sphere 1 beyond the plane (towards +x)
    c2v, c2z, c2a, c2z2 = cap(r2, h2)  # cap of sphere 2 beyond the plane (towards -x)
    volume = v1 + v2 - c1v - c2v
    first = v2 * d - c1v * c1z - c2v * (d - c2z)
    xg = first / volume
    axial = 0.4 * v1 * r1**2 + 0.4 * v2 * r2**2 - c1a - c2a
    # integral of x^2 over the union, then u^2 part = axial / 2
    x2 = (v1 * r1**2 / 5) + (v2 * (r2**2 / 5 + d * d)) - c1z2 - (c2z2 - 2 * d * c2v * c2z + d * d * c2v)
    transverse = axial / 2 + x2 - xg * xg * volume
    return volume, xg, axial, transverse


def test_one_sphere_exact():
    g = Grain.from_spheres([[0.1, -0.2, 0.3]], [0.025], 2650.0)
    v = 4 / 3 * math.pi * 0.025**3
    assert abs(g.volume / v - 1) < 1e-12
    assert abs(g.mass / (2650 * v) - 1) < 1e-12
    np.testing.assert_allclose(g.centre_of_mass, [0.1, -0.2, 0.3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.inertia, np.eye(3) * 0.4 * 2650 * v * 0.025**2, rtol=1e-12, atol=0)
    assert abs(g.equivalent_diameter / 0.05 - 1) < 1e-12


def test_two_spheres_match_closed_form_lens():
    r1, r2, d = 0.02, 0.015, 0.025
    volume, xg, axial, transverse = lens_union(r1, r2, d)
    g = Grain.from_spheres([[0, 0, 0], [d, 0, 0]], [r1, r2], 1.0)
    assert abs(g.volume / volume - 1) < 1e-3  # issue: within 0.1% (closed form: round-off)
    assert abs(g.volume / volume - 1) < 1e-12
    assert abs(g.centre_of_mass[0] - xg) < 1e-15
    np.testing.assert_allclose(np.diag(g.inertia), [axial, transverse, transverse], rtol=1e-10, atol=0)
    # The column quadrature agrees with the closed form to within 0.1%.
    vq, cq, iq = union_mass_properties([[0, 0, 0], [d, 0, 0], [d, 0, 0]], [r1, r2, r2 * 0.5])
    assert abs(vq / volume - 1) < 1e-3
    assert np.abs(iq - g.inertia).max() / np.abs(g.inertia).max() < 1e-3


def test_quadrature_order_at_least_one():
    """Volume error of the column quadrature against the closed form at rising resolution."""
    r1, r2, d = 0.02, 0.015, 0.025
    exact, *_ = lens_union(r1, r2, d)
    centres = [[0, 0, 0], [d, 0, 0], [0.5 * d, 0, 0]]
    radii = [r1, r2, 0.004]  # the third sphere lies inside: the union is the two-sphere lens union
    resolutions = np.array([8, 16, 32, 64, 128])
    errors = np.array([abs(union_mass_properties(centres, radii, n)[0] / exact - 1) for n in resolutions])
    order = -np.polyfit(np.log(resolutions), np.log(errors), 1)[0]
    assert order >= 1.0, (errors, order)
    assert errors[-1] < 1e-3


@pytest.mark.parametrize("seed", [0, 1])
def test_invariant_under_rotation_and_translation(seed):
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=seed).as_matrix()
    shift = rng.normal(size=3)
    # Closed-form (two spheres): 1e-9.
    c2 = np.array([[0, 0, 0], [0.03, 0.01, -0.005]])
    r2 = np.array([0.025, 0.02])
    a, b = Grain.from_spheres(c2, r2, 2650), Grain.from_spheres(c2 @ rot.T + shift, r2, 2650)
    assert abs(a.volume / b.volume - 1) < 1e-9
    np.testing.assert_allclose(b.principal_moments, a.principal_moments, rtol=1e-9, atol=0)
    np.testing.assert_allclose(b.centre_of_mass, a.centre_of_mass @ rot.T + shift, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.inertia, rot @ a.inertia @ rot.T, rtol=0, atol=1e-9 * np.abs(a.inertia).max())
    # Quadrature (a clump): within the stated integration error (2e-3 at the default resolution).
    g = Grain.from_axes(0.06, 0.045, 0.033, 2650, seed=seed)
    h = Grain.from_spheres(g.centres @ rot.T + shift, g.radii, 2650)
    assert abs(h.volume / g.volume - 1) < 2e-3
    np.testing.assert_allclose(h.principal_moments, g.principal_moments, rtol=2e-3, atol=0)


def test_elongated_clump_long_axis_along_its_length():
    direction = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    centres = np.outer(np.linspace(-0.04, 0.04, 5), direction)
    g = Grain.from_spheres(centres, np.full(5, 0.015), 2650)
    assert abs(abs(g.long_axis @ direction) - 1) < 1e-6
    assert abs(g.short_axis @ direction) < 1e-3
    assert np.all(np.diff(g.principal_moments) >= 0)
    assert abs(np.linalg.det(g.principal_axes) - 1) < 1e-12
    body = g.spheres_body
    np.testing.assert_allclose(np.abs(body.centres[:, 0]), np.abs(np.linspace(-0.04, 0.04, 5)), atol=1e-4)


@pytest.mark.parametrize("axes", [(3.0, 2.0, 1.0), (1.0, 0.75, 0.55), (1.0, 1.0, 0.5), (2.0, 1.0, 1.0)])
def test_from_axes_matches_extents_and_is_deterministic(axes):
    g = Grain.from_axes(*axes, density=1.0, seed=3)
    assert 5 <= g.n_spheres <= 30
    np.testing.assert_allclose(g.axis_lengths, axes, rtol=0.05)
    again = Grain.from_axes(*axes, density=1.0, seed=3)
    np.testing.assert_array_equal(again.centres, g.centres)
    other = Grain.from_axes(*axes, density=1.0, seed=4)
    assert other.centres.shape != g.centres.shape or not np.array_equal(other.centres, g.centres)


@pytest.mark.parametrize(
    ("centres", "radii", "message"),
    [
        (np.zeros((0, 3)), np.zeros(0), "at least one sphere"),
        ([[0, 0, 0]], [0.0], "radii must be > 0"),
        ([[0, 0, 0], [0.01, 0, 0]], [0.01, -0.01], "radii must be > 0"),
        ([[0, 0, np.nan]], [0.01], "finite"),
        ([[0, 0, 0], [0.1, 0, 0]], [0.01, 0.01], "do not touch"),
    ],
)
def test_bad_grains_refused(centres, radii, message):
    with pytest.raises(GrainError, match=message):
        Grain.from_spheres(centres, radii, 2650)


def test_thesis_classes():
    classes = thesis_classes()
    assert [c.name for c in classes] == ["D40", "D50", "D70", "D90", "D120"]
    for c in classes:
        g = c.grain
        assert abs(g.equivalent_diameter / c.nominal_diameter - 1) < 0.01
        assert g.density == 2650.0
        assert 0.6 <= g.corey_shape_factor <= 0.7
        assert g.n_spheres >= 5
        np.testing.assert_allclose(g.centre_of_mass, 0, atol=1e-12)
    rows = describe(classes)
    assert len(rows) == 6 and "Corey" in rows[0]


def test_grains_cli_lists_classes(capsys):
    from coupler.cli import main

    assert main(["grains"]) == 0
    out = capsys.readouterr().out
    assert "D120" in out and "Corey" in out
