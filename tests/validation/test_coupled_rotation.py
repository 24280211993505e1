"""Rotation of grains by the fluid torque (A.3.56): spin in shear, turning of an elongated clump."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupler.case import loads_case
from coupler.native.fluid import FluidModel
from coupler.native.simulation import CoupledModel, RigidBodies, _rotation


def _case(text: str):
    return loads_case(text)


@pytest.mark.slow
def test_free_sphere_in_simple_shear_spins_at_half_the_shear_rate():
    """A torque-free sphere in Stokes shear u = gamma z rotates at omega_y = gamma / 2.

    Reference: the vorticity of simple shear is gamma; a neutrally rotating sphere at Re -> 0
    spins with half of it (Jeffery 1922, Proc. R. Soc. A 102, 161). The shear is held by resetting
    two cell layers at the top and bottom to the linear profile every step (moving-wall stand-in).
    """
    d, gamma, nu = 0.01, 1.0, 1.0e-3
    dx = d / 8
    lx, lz = 4 * d, 5 * d
    text = f"""
name = "shear_spin"
[domain]
upper = [{lx}, {lx}, {lz}]
cell_size = {dx}
[fluids.water]
density = 1000.0
viscosity = {nu}
[fluid]
advection = "central"
[boundaries]
x_min = {{ type = "periodic" }}
x_max = {{ type = "periodic" }}
y_min = {{ type = "periodic" }}
y_max = {{ type = "periodic" }}
z_min = {{ type = "free_slip" }}
z_max = {{ type = "free_slip" }}
[grains]
density = 2650.0
placement = "explicit"
[[grains.classes]]
name = "sphere"
diameter = {d}
shape = "sphere"
[[grains.bodies]]
class = "sphere"
position = [{lx / 2}, {lx / 2}, {lz / 2}]
[time]
end = 1.0
cfl = 0.5
"""
    case = _case(text)
    fluid = FluidModel.from_case(case)
    _, _, zf = model_z = fluid.grid.face_mesh(0)
    del model_z
    profile = gamma * (zf - lz / 2)
    fluid.u_fcc[...] = profile
    bodies = RigidBodies.from_case(case, motion="spin")
    model = CoupledModel(case, fluid, bodies)
    dt = fluid.stable_dt()
    layers = 2
    while model.time < 0.6 * d * d / nu:
        model.step(dt)
        fluid.u_fcc[:, :, :layers] = profile[:, :, :layers]
        fluid.u_fcc[:, :, -layers:] = profile[:, :, -layers:]
    reynolds = gamma * d * d / nu
    assert reynolds <= 0.1
    omega = bodies.omega[0]
    assert abs(omega[1] / (0.5 * gamma) - 1.0) <= 0.05, omega[1] / (0.5 * gamma)
    assert abs(omega[0]) <= 0.01 * gamma and abs(omega[2]) <= 0.01 * gamma


def test_elongated_clump_in_uniform_flow_is_turned_across_the_flow():
    """A 2 : 1 : 1 clump held at 45 degrees to a uniform flow (Re = 50) is torqued broadside-on.

    The thesis (6.3.6) observes long axes of moving gravel turning across the flow; the classical
    cause is the pressure torque on an inclined elongated body at finite Reynolds number.
    """
    d, u0, nu = 0.04, 0.05, 4.0e-5
    dx = d / 8
    angle = math.radians(45.0)
    q = (math.cos(-angle / 2), 0.0, math.sin(-angle / 2), 0.0)
    text = f"""
name = "clump_turning"
[domain]
upper = [{6 * d}, {3 * d}, {3 * d}]
cell_size = {dx}
[fluids.water]
density = 1000.0
viscosity = {nu}
[fluid]
initial_velocity = [{u0}, 0.0, 0.0]
[boundaries]
x_min = {{ type = "periodic" }}
x_max = {{ type = "periodic" }}
y_min = {{ type = "free_slip" }}
y_max = {{ type = "free_slip" }}
z_min = {{ type = "free_slip" }}
z_max = {{ type = "free_slip" }}
[grains]
density = 2650.0
placement = "explicit"
[[grains.classes]]
name = "rod"
diameter = {d}
shape = "axes"
axes = [2.0, 1.0, 1.0]
[[grains.bodies]]
class = "rod"
position = [{2 * d}, {1.5 * d}, {1.5 * d}]
quaternion = [{q[0]}, {q[1]}, {q[2]}, {q[3]}]
[time]
end = 1.0
cfl = 0.5
"""
    case = _case(text)
    fluid = FluidModel.from_case(case)
    bodies = RigidBodies.from_case(case, motion="fixed")
    model = CoupledModel(case, fluid, bodies)
    dt = fluid.stable_dt()
    torques = []
    while model.time < 3.0 * d / u0:
        model.step(dt)
        torques.append(model.fluid_torque[0].copy())
    torque = np.mean(torques[len(torques) // 2 :], axis=0)
    long_axis = _rotation(bodies.quaternion[0])[:, 0]
    assert abs(abs(long_axis[0]) - math.cos(angle)) <= 1e-9
    flow = np.array([1.0, 0.0, 0.0])
    # rate of change of cos^2(angle to the flow) under a rotation along the torque: must be < 0
    turning = 2.0 * (long_axis @ flow) * (np.cross(torque, long_axis) @ flow)
    scale = 0.5 * 1000.0 * u0**2 * d**3
    assert turning < -0.05 * scale, (torque, turning / scale)
