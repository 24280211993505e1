"""Validation scenes built in code, with their analytic references.

The periodic settling array: one sphere of diameter D in a triply periodic box of side L,
a simple cubic array at solid fraction c = pi D^3 / (6 L^3). Its Stokes drag is
F = 3 pi mu D U / K(c) (Hasimoto 1959, J. Fluid Mech. 5, 317; Sangani & Acrivos 1982,
Int. J. Multiphase Flow 8, 343, Eq. (3.1)). The box's weight is balanced by a uniform body
force on the fluid equal to g plus the spheres' excess weight spread over the box.
"""

from __future__ import annotations

import math

from coupler.case import Case, loads_case

__all__ = ["hasimoto_factor", "periodic_settling_case"]


def hasimoto_factor(c: float) -> float:
    """U / U_Stokes of a simple cubic array at solid fraction ``c`` (Sangani & Acrivos 1982, Eq. (3.1))."""
    return 1 - 1.7601 * c ** (1 / 3) + c - 1.5593 * c**2 + 3.9799 * c ** (8 / 3) - 3.0734 * c ** (10 / 3)


def periodic_settling_case(
    diameter: float,
    cells_per_d: int,
    box_over_d: float,
    nu: float,
    rho_s: float,
    rho_f: float,
    cfl: float,
    gravity: float = 9.81,
) -> tuple[Case, float]:
    """The periodic settling scene and its solid fraction c.

    Parameters
    ----------
    diameter : float
        Sphere diameter D (m).
    cells_per_d : int
        D / dx.
    box_over_d : float
        L / D.
    nu : float
        Kinematic viscosity (m2/s).
    rho_s, rho_f : float
        Sphere and fluid densities (kg/m3).
    cfl : float
        Target Courant number.
    gravity : float
        |g| (m/s2), acting along -z.
    """
    side = box_over_d * diameter
    c = math.pi * diameter**3 / 6.0 / side**3
    drive = gravity * (1.0 + (rho_s - rho_f) / rho_f * c)
    periodic = "\n".join(f'{a}_{s} = {{ type = "periodic" }}' for a in "xyz" for s in ("min", "max"))
    text = f"""
name = "periodic_settling"
[domain]
upper = [{side}, {side}, {side}]
cell_size = {diameter / cells_per_d}
gravity = [0.0, 0.0, {-gravity}]
[fluids.water]
density = {rho_f}
viscosity = {nu}
[fluid]
driving_acceleration = [0.0, 0.0, {drive}]
advection = "central"
[boundaries]
{periodic}
[grains]
density = {rho_s}
placement = "explicit"
[[grains.classes]]
name = "sphere"
diameter = {diameter}
shape = "sphere"
[[grains.bodies]]
class = "sphere"
position = [{side / 2}, {side / 2}, {side / 2}]
[time]
end = 1.0
cfl = {cfl}
"""
    return loads_case(text), c
