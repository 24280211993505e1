"""The sparse, parallel solid fraction on a Lattice against today's dense kernel and brute force.

Today's kernel is :func:`coupler.native.solid_kernels.union_solid_fraction` (serial, dense); the
new one must give the same floats (compared with ``np.array_equal``: bit for bit). The brute
force is every sub-sample of every control volume against every sphere, in numpy.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from coupler.case import load_case
from coupler.coupling.participant import Lattice
from coupler.native.grid import Grid
from coupler.native.solid import (
    LOCATIONS,
    SparseSolid,
    _lattice_arrays,
    _location_lattice,
    _sorted_spheres,
    fixed_bed_solid,
    grid_lattices,
    lattice_solid_fraction,
    merge_bed,
    solid_fraction,
    sparse_solid_fraction,
)
from coupler.native.solid_kernels import union_solid_fraction


def brute_force_fraction(lattice: Lattice, centres, radii, body, n_bodies, n_sub):
    """alpha, owner (lowest body on a tie) and the per-body fractions, every sample tested."""
    origin, spacing, counts, wrap, period = _lattice_arrays(lattice)
    axes = []
    for a in range(3):
        n_distinct = wrap[a] if wrap[a] > 0 else counts[a]
        base = origin[a] + np.arange(n_distinct) * spacing[a]
        offs = ((np.arange(n_sub) + 0.5) / n_sub - 0.5) * spacing[a]
        axes.append((base[:, None] + offs[None, :]).reshape(-1))
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    shape = tuple(len(ax) // n_sub for ax in axes)
    per_body = np.zeros((n_bodies, *shape))
    for b in range(n_bodies):
        inside = np.zeros(pts.shape[:-1], dtype=bool)
        for c, r in zip(centres[body == b], radii[body == b], strict=True):
            d = pts - c
            for a in range(3):
                if period[a] > 0:
                    d[..., a] -= period[a] * np.floor(d[..., a] / period[a] + 0.5)
            inside |= (d**2).sum(axis=-1) <= r * r
        per_body[b] = inside.reshape(shape[0], n_sub, shape[1], n_sub, shape[2], n_sub).mean(axis=(1, 3, 5))
    alpha = np.minimum(per_body.sum(axis=0), 1.0)
    owner = np.where(alpha > 0, per_body.argmax(axis=0), -1)
    # the duplicate last face of a periodic staggered axis
    for a in range(3):
        if wrap[a] > 0 and counts[a] > wrap[a]:
            alpha = np.concatenate([alpha, np.take(alpha, [0], axis=a)], axis=a)
            owner = np.concatenate([owner, np.take(owner, [0], axis=a)], axis=a)
            per_body = np.concatenate([per_body, np.take(per_body, [0], axis=a + 1)], axis=a + 1)
    return alpha, owner, per_body


def todays_fraction(lattice: Lattice, centres, radii, body, n_bodies, n_sub):
    """The dense serial kernel of today's ``solid_fraction``, with its periodic slab copy."""
    pos, rad, start = _sorted_spheres("test", centres, radii, body, n_bodies, n_sub)
    origin, spacing, counts, wrap, _ = _lattice_arrays(lattice)
    alpha, owner = union_solid_fraction(origin, spacing, counts, wrap, pos, rad, start, n_sub)
    for ax in range(3):
        if wrap[ax] > 0 and counts[ax] > wrap[ax]:
            first = [slice(None)] * 3
            last = [slice(None)] * 3
            first[ax], last[ax] = 0, -1
            alpha[tuple(last)] = alpha[tuple(first)]
            owner[tuple(last)] = owner[tuple(first)]
    return alpha, owner


def scene(seed: int, n_bodies: int = 7, box=(0.1, 0.096, 0.099)):
    """Clumps of 1-4 overlapping spheres, some touching a wall or crossing a face."""
    rng = np.random.default_rng(seed)
    centres, radii, body = [], [], []
    for b in range(n_bodies):
        centre = rng.uniform(0.0, 1.0, 3) * np.array(box)
        for _ in range(rng.integers(1, 5)):
            centres.append(centre + rng.normal(0.0, 0.006, 3))
            radii.append(rng.uniform(0.006, 0.016))
            body.append(b)
    return np.array(centres), np.array(radii), np.array(body, dtype=np.int64)


GRID_WALLS = Grid((0.0, 0.0, 0.0), (10, 8, 9), (0.01, 0.012, 0.011))
GRID_PERIODIC = Grid((0.0, 0.0, 0.0), (10, 8, 9), (0.01, 0.012, 0.011), (True, False, True))


@pytest.mark.parametrize("grid", [GRID_WALLS, GRID_PERIODIC], ids=["walls", "periodic"])
@pytest.mark.parametrize("n_sub", [1, 2, 3, 4])
def test_sparse_fraction_equals_todays_kernel_bit_for_bit(grid, n_sub):
    for seed in (1, 2, 3):
        centres, radii, body = scene(seed)
        for loc, lattice in grid_lattices(grid).items():
            alpha_old, owner_old = todays_fraction(lattice, centres, radii, body, 7, n_sub)
            alpha, owner = lattice_solid_fraction(lattice, centres, radii, body, 7, n_sub)
            assert np.array_equal(alpha, alpha_old), (loc, seed)
            assert np.array_equal(owner, owner_old), (loc, seed)
            sparse = sparse_solid_fraction(lattice, centres, radii, body, 7, n_sub)
            assert np.all(np.diff(sparse.index) > 0)
            assert np.array_equal(sparse.index, np.flatnonzero(alpha_old > 0.0))


@pytest.mark.parametrize("grid", [GRID_WALLS, GRID_PERIODIC], ids=["walls", "periodic"])
def test_sparse_fraction_matches_brute_force(grid):
    centres, radii, body = scene(4)
    for loc, lattice in grid_lattices(grid).items():
        alpha_ref, owner_ref, per_body = brute_force_fraction(lattice, centres, radii, body, 7, 3)
        alpha, owner = lattice_solid_fraction(lattice, centres, radii, body, 7, 3)
        np.testing.assert_allclose(alpha, alpha_ref, rtol=0.0, atol=1e-14)
        top2 = np.sort(per_body, axis=0)[-2:]
        unique = (alpha_ref > 0) & (top2[1] - top2[0] > 1e-9)
        assert np.array_equal(owner[unique], owner_ref[unique]), loc
        assert np.array_equal(owner >= 0, alpha_ref > 0)


def test_collocated_cell_lattice_with_periodic_axis():
    """OpenFOAM's cell centres: a collocated lattice, every periodic axis has shape locations."""
    lattice = Lattice(
        origin=np.array([0.005, -0.004, 0.0055]),
        spacing=np.array([0.01, 0.008, 0.011]),
        shape=(10, 12, 9),
        periodic=(False, True, False),
    )
    centres, radii, body = scene(5, box=(0.1, 0.096, 0.099))
    alpha_ref, owner_ref, _ = brute_force_fraction(lattice, centres, radii, body, 7, 4)
    alpha, owner = lattice_solid_fraction(lattice, centres, radii, body, 7, 4)
    np.testing.assert_allclose(alpha, alpha_ref, rtol=0.0, atol=1e-14)
    old = todays_fraction(lattice, centres, radii, body, 7, 4)
    assert np.array_equal(alpha, old[0]) and np.array_equal(owner, old[1])


def test_solid_fraction_keeps_its_results_and_thread_count_does_not_matter():
    centres, radii, body = scene(6, n_bodies=12)
    before = numba.get_num_threads()
    try:
        results = []
        for threads in sorted({1, before}):
            numba.set_num_threads(threads)
            results.append(solid_fraction(GRID_PERIODIC, centres, radii, body, 12, n_sub=4))
    finally:
        numba.set_num_threads(before)
    for loc in LOCATIONS:
        lattice = grid_lattices(GRID_PERIODIC)[loc]
        # the lattice of a grid location is the one today's solid_fraction used
        origin, spacing, counts, _ = _location_lattice(GRID_PERIODIC, loc)
        assert np.array_equal(lattice.origin, origin) and tuple(counts) == lattice.shape
        alpha_old, owner_old = todays_fraction(lattice, centres, radii, body, 12, 4)
        for solid in results:
            assert np.array_equal(solid.alpha[loc], alpha_old)
            assert np.array_equal(solid.owner[loc], owner_old)


def test_sparse_dense_round_trip():
    centres, radii, body = scene(7)
    lattice = grid_lattices(GRID_PERIODIC)["fcc"]
    sparse = sparse_solid_fraction(lattice, centres, radii, body, 7, 4)
    alpha, owner = sparse.dense()
    again = SparseSolid.from_dense(lattice, alpha, owner, 7)
    assert np.array_equal(again.index, sparse.index)
    assert np.array_equal(again.alpha, sparse.alpha)
    assert np.array_equal(again.owner, sparse.owner)
    assert sparse.size == int((alpha > 0).sum())


def test_empty_bodies_and_no_spheres():
    lattice = grid_lattices(GRID_WALLS)["ccc"]
    sparse = sparse_solid_fraction(lattice, np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64), 3, 4)
    assert sparse.size == 0
    centres = np.array([[0.05, 0.05, 0.05], [5.0, 5.0, 5.0]])  # the second body is outside the grid
    alpha, owner = lattice_solid_fraction(lattice, centres, np.array([0.02, 0.02]), np.array([0, 2]), 3, 4)
    assert set(np.unique(owner)) == {-1, 0}
    assert alpha.max() == 1.0


def test_merge_bed_is_the_rule_of_coupled_model():
    centres, radii, body = scene(8)
    bed_c = np.array([[0.03, 0.03, 0.0], [0.07, 0.05, 0.0]])
    bed_r = np.array([0.03, 0.035])
    for lattice in grid_lattices(GRID_PERIODIC).values():
        grains = sparse_solid_fraction(lattice, centres, radii, body, 7, 4)
        bed = sparse_solid_fraction(lattice, bed_c, bed_r, np.zeros(2, np.int64), 1, 4)
        merged = merge_bed(grains, bed, 7)
        a_g, o_g = grains.dense()
        a_b, _ = bed.dense()
        owner = o_g.copy()
        owner[(a_b > 0.0) & (a_b > a_g)] = 7
        alpha = np.minimum(1.0, a_g + a_b)
        got_alpha, got_owner = merged.dense()
        assert np.array_equal(got_alpha, alpha)
        assert np.array_equal(got_owner, owner)


@pytest.mark.parametrize("overrides", [[], ['bed.type="flat"', "bed.elevation=0.045"]], ids=["grains", "flat"])
def test_fixed_bed_solid_matches_the_coupling_bed(overrides):
    """The sparse fixed bed against the bed the coupled step maps (coupler.coupling.solid_map)."""
    from coupler.coupling.solid_map import SolidMap, bed_from_case, native_lattices

    case = load_case("cases/gravel_flume.toml", overrides=["domain.cell_size=0.02", *overrides])
    grid = Grid.from_case(case)
    lattices = native_lattices(grid.lower, grid.shape, grid.spacing, grid.periodic)
    old = SolidMap(lattices, np.zeros(0), np.zeros(0, np.int64), np.zeros(0), bed=bed_from_case(case), n_sub=4)
    new = fixed_bed_solid(case, grid_lattices(grid), n_sub=4)
    assert new is not None
    for loc in LOCATIONS:
        alpha, owner = new[loc].dense()
        np.testing.assert_allclose(alpha, old._bed_alpha[loc], rtol=0.0, atol=1e-14)
        assert np.array_equal(owner >= 0, old._bed_alpha[loc] > 0.0)
        assert alpha.sum() > 0.0


def test_solid_map_lays_the_grains_over_the_bed_by_the_merge_rule():
    """SolidMap.update with a fixed bed: grains touching the bed, against the grains and the bed
    mapped apart and merged by the rule (sum capped at 1; the bed owns where its share is larger)."""
    from coupler.coupling.solid_map import SolidMap, bed_from_case, native_lattices

    case = load_case("cases/gravel_flume.toml", overrides=["domain.cell_size=0.02"])
    grid = Grid.from_case(case)
    lattices = native_lattices(grid.lower, grid.shape, grid.spacing, grid.periodic)
    bed = bed_from_case(case)
    rng = np.random.default_rng(3)
    n = 12
    top = float(np.max(bed.centres[:, 2] + bed.radii))
    centres = np.column_stack([rng.uniform(0.1, 1.0, n), rng.uniform(0.05, 0.25, n), rng.uniform(top - 0.03, top, n)])
    radii = rng.uniform(0.015, 0.03, n)
    body = np.arange(n, dtype=np.int64)
    density = np.full(n, 2650.0)
    with_bed = SolidMap(lattices, radii, body, density, bed=bed, n_sub=4)
    alone = SolidMap(lattices, radii, body, density, n_sub=4)
    with_bed.update(centres)
    alone.update(centres)
    shared = 0
    for name in lattices:
        a_g, o_g = alone.alpha[name], alone.owner[name]
        a_b = with_bed._bed_alpha[name]
        owner = o_g.copy()
        owner[(a_b > 0.0) & (a_b > a_g)] = n
        assert np.array_equal(with_bed.alpha[name], np.minimum(1.0, a_g + a_b)), name
        assert np.array_equal(with_bed.owner[name], owner), name
        shared += int(np.sum((a_g > 0.0) & (a_b > 0.0)))
    assert shared > 0  # the grains do overlap the bed's locations
