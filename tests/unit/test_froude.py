"""coupler.analysis.froude: depth over the bed, speed above it and Fr on a constructed snapshot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupler.analysis.froude import froude_profile


def test_a_uniform_stream_over_a_solid_layer_gives_its_froude_number() -> None:
    nx, ny, nz, dz = 4, 3, 30, 0.01
    z = (np.arange(nz) + 0.5) * dz
    alpha = (z < 0.25).astype(float)[None, None, :].repeat(nx, 0).repeat(ny, 1)
    solid = (z < 0.05).astype(float)[None, None, :].repeat(nx, 0).repeat(ny, 1)
    velocity = np.zeros((nx, ny, nz, 3))
    velocity[..., 0] = np.where(z >= 0.05, 2.0, 0.0)[None, None, :]
    velocity[:, :, 28, 0] = 50.0  # air above the water does not count
    p = froude_profile(np.arange(nx) * 0.1, z, alpha, velocity, solid, z_lower=0.0, g_normal=9.81)
    # surface 0.25 m (the bed's pores hold water), bed top 0.05 m: 0.2 m of water at 2 m/s
    assert np.allclose(p.eta, 0.25) and np.allclose(p.bed, 0.05) and np.allclose(p.h, 0.2)
    assert np.allclose(p.U, 2.0)
    assert p.froude == pytest.approx(np.full(nx, 2.0 / math.sqrt(9.81 * 0.2)), rel=1e-12)


def test_a_grain_carried_up_into_the_water_is_not_the_bed() -> None:
    nx, ny, nz, dz = 2, 3, 30, 0.01
    z = (np.arange(nz) + 0.5) * dz
    alpha = (z < 0.25).astype(float)[None, None, :].repeat(nx, 0).repeat(ny, 1)
    solid = (z < 0.05).astype(float)[None, None, :].repeat(nx, 0).repeat(ny, 1)
    solid[0, :, 15:18] = 1.0  # a grain at z = 0.15-0.18 m, 10 cells above the bed
    solid[1, :, 6:8] = 1.0  # a grain resting on the bed (one empty cell between): part of the bed
    velocity = np.zeros((nx, ny, nz, 3))
    velocity[..., 0] = 2.0
    p = froude_profile(np.arange(nx) * 0.1, z, alpha, velocity, solid, z_lower=0.0, g_normal=9.81)
    assert p.bed == pytest.approx([0.05, 0.08], abs=1e-12)
