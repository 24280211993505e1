"""The shipped flume starts from a settled bed: cases/beds/gravel_flume_bed.h5, the last frame of
cases/flume_bed.toml (a DEM-only pour onto the flume's rough base)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coupler.case import load_case
from coupler.native.dem.model import DemModel
from coupler.placement import initial_bodies, rotation_matrix

CASES = Path(__file__).resolve().parents[2] / "cases"


def test_the_flume_starts_at_rest_without_overlaps():
    case = load_case(CASES / "gravel_flume.toml")
    init = initial_bodies(case)
    assert init.count > 150
    g = float(np.linalg.norm(case.domain.gravity))
    potential = float(np.sum(init.mass * g * (init.position[:, 2] - case.domain.lower[2])))
    moments = np.array([init.templates[k].principal_moments for k in init.class_index])
    body_omega = np.array([rotation_matrix(q).T @ w for q, w in zip(init.quaternion, init.omega, strict=True)])
    kinetic = 0.5 * float(np.sum(init.mass * np.sum(init.velocity**2, axis=1)) + np.sum(moments * body_omega**2))
    # "at rest": kinetic energy at most 1e-6 of the bed's potential energy (issue 12's criterion)
    assert kinetic <= 1e-6 * potential, kinetic / potential
    # no overlap above 1 % of a radius: the native DEM refuses more at start (grain pairs and walls)
    model = DemModel.from_case(case)
    assert model.n_bodies == init.count
    # the bed lies under the water: the tops of at least nine grains in ten
    top = init.position[:, 2] + np.array([init.templates[k].bounding_radius for k in init.class_index])
    assert float(np.percentile(top, 90)) < case.fluid.water_depth
