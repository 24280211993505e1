"""A small pour of thesis-class clumps into the bed_pour box settles (the shipped case pours ~1000)."""

from pathlib import Path

import numpy as np

from coupler.case import load_case
from coupler.native.dem import DemModel

CASES = Path(__file__).resolve().parents[2] / "cases"


def test_small_pour_settles():
    case = load_case(CASES / "bed_pour.toml", ["grains.count=30", "grains.region.upper=[1.0, 0.5, 0.45]"])
    # Rolling resistance 0.05: without it (the thesis model) a clump sphere wedged between
    # the floor and a wall keeps spinning about the axis through its two contacts (no
    # contact slips), and the kinetic energy stalls near 1e-4 of the potential energy.
    model = DemModel.from_case(case, rolling_friction=0.05)
    n0 = model.n_bodies
    pe0 = model.potential_energy()
    dt = model.stable_dt()
    chunk = int(round(0.05 / dt))
    ratio = np.inf
    while model.time < 3.0:
        model.step(dt, chunk)
        ratio = model.kinetic_energy() / pe0
        if model.time > 0.5 and ratio < 1e-7:
            break
    assert ratio < 1e-6, (model.time, ratio)
    # body count conserved, nobody left through the open top
    assert model.n_bodies == n0 == 30
    assert bool(np.all(model.active))
    # no sphere inside a wall by more than 1% of its radius
    c = np.asarray(model.sphere_position)
    r = np.asarray(model.sphere_radius)
    depth = r[:, None] - ((c[:, None, :] - model.walls.point[None]) * model.walls.normal[None]).sum(axis=2)
    assert (depth / r[:, None]).max() < 0.01
    # and the heap lies on the floor
    assert model.position[:, 2].min() < 0.1
