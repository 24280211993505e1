"""The LIGGGHTS exchange kernels against their numpy references; shared blocks; timeout sizing."""

from __future__ import annotations

import os

import numpy as np
import pytest

from coupler.liggghts.exchange_kernels import (
    load_change_kick,
    omega_from_axes,
    quaternions_from_axes,
    spheres_from_axes,
    third_axis,
)
from coupler.liggghts.library import omega_from_angular_momentum, quaternion_from_axes
from coupler.liggghts.session import _rotation
from coupler.liggghts.shared import BLOCKS, SharedBodies
from coupler.liggghts.worker import TIMEOUT_FLOOR, TIMEOUT_MARGIN, call_timeout
from coupler.placement import random_quaternions


def _frames(n: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    q = random_quaternions(rng, n)
    # the four Shepperd branches: near-identity and half turns about x, y, z
    q[:4] = [[1.0, 1e-9, 0, 0], [1e-9, 1.0, 0, 0], [0, 1e-9, 1.0, 0], [0, 0, 1e-9, 1.0]]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    rot = _rotation(q)
    return q, [np.ascontiguousarray(rot[:, :, a]) for a in range(3)], rng


def test_quaternion_kernel_matches_the_numpy_reference_and_the_input():
    q, (ex, ey, ez), _ = _frames(500)
    out = np.empty((500, 4))
    quaternions_from_axes(ex, ey, ez, out)
    reference = quaternion_from_axes(ex, ey, ez)
    # both are Shepperd's method: same branch, same operations up to rounding (1e-15)
    assert np.abs(out - reference).max() < 1e-15
    # and they invert R(q), q and -q being one rotation (w >= 0 picks one): rounding of R, 1e-14
    assert np.abs(out - q).max() < 1e-14
    assert np.all(out[:, 0] >= 0.0)


def test_omega_kernel_matches_the_numpy_reference():
    _, (ex, ey, ez), rng = _frames(300)
    angmom = rng.normal(size=(300, 3))
    inertia = rng.uniform(1e-6, 1e-3, size=(300, 3))
    inertia[0, 2] = 0.0  # a zero moment gives a zero component in both
    out = np.empty((300, 3))
    omega_from_axes(angmom, ex, ey, ez, inertia, out)
    reference = omega_from_angular_momentum(angmom, ex, ey, ez, inertia)
    assert np.abs(out - reference).max() <= 1e-13 * np.abs(reference).max()


def test_sphere_kernel_is_r_g_plus_r_of_q_times_offset_wrapped_on_periodic_axes():
    q, (ex, ey, ez), rng = _frames(50)
    xcm = rng.uniform(0.0, 1.0, size=(50, 3))
    body = np.repeat(np.arange(50), 3)
    offset = rng.normal(scale=0.05, size=(150, 3))
    lower, length = np.zeros(3), np.array([1.0, 1.0, 1.0])
    periodic = np.array([True, False, False])
    out = np.empty((150, 3))
    spheres_from_axes(xcm, ex, ey, ez, body, offset, lower, length, periodic, out)
    rot = _rotation(q)
    reference = xcm[body] + np.einsum("sij,sj->si", rot[body], offset)
    reference[:, 0] = np.mod(reference[:, 0], 1.0)
    assert np.abs(out - reference).max() < 1e-15
    assert np.all((out[:, 0] >= 0.0) & (out[:, 0] < 1.0))
    # y and z are not wrapped (the first sphere reaches beyond y = 1)
    assert out[:, 1].max() > 1.0 and np.abs(out[:, 1:] - reference[:, 1:]).max() < 1e-15


def test_third_axis_kernel_is_the_cross_product_and_completes_the_frame():
    _, (ex, ey, ez), _ = _frames(400)
    out = np.full((400, 3), np.nan)
    third_axis(ex, ey, out)
    # the same floats as numpy's cross product (one difference of two products each)
    assert np.array_equal(out, np.cross(ex, ey))
    # and the rotation's own third column, up to the rounding of R(q) (1e-15)
    assert np.abs(out - ez).max() < 1e-15


def test_load_change_kick_is_half_a_step_of_the_change_over_the_mass():
    rng = np.random.default_rng(7)
    n, dt = 200, 1e-5
    force, torque, held_f, held_t, vcm, angmom = (rng.normal(size=(n, 3)) for _ in range(6))
    mass = rng.uniform(0.01, 1.0, n)
    expect_v = 0.5 * dt * (force - held_f) / mass[:, None]
    expect_l = 0.5 * dt * (torque - held_t)
    v0, l0 = vcm.copy(), angmom.copy()
    kick_v, kick_l = np.empty((n, 3)), np.empty((n, 3))
    load_change_kick(force, torque, held_f, held_t, mass, 0.5 * dt, vcm, angmom, kick_v, kick_l)
    # the numpy form of LiggghtsLibrary.set_fluid_loads before the kernel, float for float
    assert np.array_equal(kick_v, expect_v) and np.array_equal(kick_l, expect_l)
    assert np.array_equal(vcm, v0 + expect_v) and np.array_equal(angmom, l0 + expect_l)
    # the held load is now the new one: a second call with the same load kicks nothing
    assert np.array_equal(held_f, force) and np.array_equal(held_t, torque)
    load_change_kick(force, torque, held_f, held_t, mass, 0.5 * dt, vcm, angmom, kick_v, kick_l)
    assert not kick_v.any() and not kick_l.any()


def test_shared_blocks_are_seen_by_a_second_mapping_and_the_file_goes_at_unlink():
    first = SharedBodies(7)
    path = first.path
    assert path is not None and os.path.exists(path)
    second = SharedBodies(7, path)
    first.unlink()
    assert not os.path.exists(path)
    for k, name in enumerate(BLOCKS):
        first[name][...] = k + np.arange(21.0).reshape(7, 3)
    for k, name in enumerate(BLOCKS):
        assert np.array_equal(second[name], k + np.arange(21.0).reshape(7, 3))
    second.close()
    first.close()


@pytest.mark.parametrize(("steps", "per_step", "expected"), [
    (0, 1.0, TIMEOUT_FLOOR),
    (10, 1e-3, TIMEOUT_FLOOR),
    (10_000, 1e-3, TIMEOUT_MARGIN * 10.0),
])
def test_automatic_timeout_is_a_margin_over_the_measured_step_time_with_a_floor(steps, per_step, expected):
    assert call_timeout(steps, per_step) == pytest.approx(expected, rel=1e-12)
