"""Validation scenes built in code, with their analytic references.

Closed-box settling at finite Reynolds number (ten Cate et al. 2002, Phys. Fluids 14, 4012):
a sphere released from rest in a closed box of viscous liquid; its terminal velocity against the
drag law of Schiller & Naumann (1933), ``C_D = 24/Re (1 + 0.15 Re^0.687)``, solved for the
velocity at which drag balances the submerged weight, times the wall factor of Di Felice (1996,
Int. J. Multiphase Flow 22, 527) for a sphere in a tube,
``u/u_inf = ((1 - lambda) / (1 - 0.33 lambda))^a``, ``a = (3.3 + 0.085 Re) / (1 + 0.1 Re)``.

The periodic settling array: one sphere of diameter D in a triply periodic box of side L,
a simple cubic array at solid fraction c = pi D^3 / (6 L^3). Its Stokes drag is
F = 3 pi mu D U / K(c) (Hasimoto 1959, J. Fluid Mech. 5, 317; Sangani & Acrivos 1982,
Int. J. Multiphase Flow 8, 343, Eq. (3.1)). The box's weight is balanced by a uniform body
force on the fluid equal to g plus the spheres' excess weight spread over the box.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Iterable
from typing import Any

import numpy as np

from coupler.case import Case, loads_case

__all__ = [
    "TEN_CATE",
    "TEN_CATE_SPHERE",
    "closed_box_settling_case",
    "di_felice_wall_factor",
    "equivalent_tube_ratio",
    "hasimoto_factor",
    "periodic_settling_case",
    "schiller_naumann_terminal_velocity",
    "ten_cate_fall",
]

#: ten Cate et al. (2002): sphere d = 15 mm, rho_s = 1120 kg/m3, box 100 x 100 x 160 mm; per case
#: the silicone oil's density (kg/m3), dynamic viscosity (Pa s) and the terminal velocity u_inf of
#: the sphere in an unbounded oil (m/s) that the paper derives from a drag correlation (values as
#: the Palabos "sedimentingSphere" example lists them from the paper; its abstract gives Re 1.5-31.9).
TEN_CATE = {
    "E1": {"rho_f": 970.0, "mu": 0.373, "u_inf": 0.038},
    "E2": {"rho_f": 965.0, "mu": 0.212, "u_inf": 0.060},
    "E3": {"rho_f": 962.0, "mu": 0.113, "u_inf": 0.091},
    "E4": {"rho_f": 960.0, "mu": 0.058, "u_inf": 0.128},
}
TEN_CATE_SPHERE = {"d": 0.015, "rho_s": 1120.0, "box": (0.10, 0.10, 0.16)}


def schiller_naumann_terminal_velocity(
    diameter: float, rho_s: float, rho_f: float, mu: float, gravity: float = 9.81
) -> tuple[float, float]:
    """Terminal velocity (m/s) and Reynolds number of a sphere in an unbounded liquid, Schiller-Naumann drag.

    Solves ``(rho_s - rho_f) g pi d^3 / 6 = C_D(Re) rho_f u^2 pi d^2 / 8`` with
    ``C_D = 24/Re (1 + 0.15 Re^0.687)`` (valid for Re < 800).

    Parameters
    ----------
    diameter : float
        d (m).
    rho_s, rho_f : float
        Sphere and liquid densities (kg/m3).
    mu : float
        Dynamic viscosity (Pa s).
    gravity : float
        |g| (m/s2).
    """
    from scipy.optimize import brentq

    weight = (rho_s - rho_f) * gravity * math.pi * diameter**3 / 6.0

    def excess(u: float) -> float:
        re = rho_f * u * diameter / mu
        drag = 3.0 * math.pi * mu * diameter * u * (1.0 + 0.15 * re**0.687)
        return drag - weight

    u_stokes = weight / (3.0 * math.pi * mu * diameter)
    u = brentq(excess, 1e-12 * u_stokes, u_stokes, xtol=1e-14, rtol=1e-12)
    return u, rho_f * u * diameter / mu


def di_felice_wall_factor(ratio: float, reynolds: float) -> float:
    """u / u_inf of a sphere settling on the axis of a tube, Di Felice (1996), Eq. (8).

    Parameters
    ----------
    ratio : float
        lambda = d / D_tube.
    reynolds : float
        Terminal Reynolds number in the unbounded liquid.
    """
    a = (3.3 + 0.085 * reynolds) / (1.0 + 0.1 * reynolds)
    return ((1.0 - ratio) / (1.0 - 0.33 * ratio)) ** a


def equivalent_tube_ratio(diameter: float, width: float, depth: float) -> float:
    """lambda = d / D_eq of a rectangular box, D_eq the diameter of the circle of equal cross-section area."""
    return diameter / (2.0 * math.sqrt(width * depth / math.pi))


def closed_box_settling_case(
    diameter: float,
    cells_per_d: int,
    box: tuple[float, float, float],
    rho_s: float,
    rho_f: float,
    mu: float,
    release_height: float,
    cfl: float = 0.5,
    end: float = 1.0,
    gravity: float = 9.81,
    overrides: Iterable[str] = (),
) -> Case:
    """One sphere at rest on the vertical axis of a closed box of liquid (no-slip walls everywhere).

    Parameters
    ----------
    diameter : float
        d (m).
    cells_per_d : int
        d / dx; the box sides are rounded to whole cells.
    box : (3,) tuple of float
        Width, depth, height (m).
    rho_s, rho_f : float
        Sphere and liquid densities (kg/m3).
    mu : float
        Dynamic viscosity of the liquid (Pa s).
    release_height : float
        Height of the sphere's centre above the floor (m).
    cfl : float
        Target Courant number (the viscous limit binds in these scenes).
    end : float
        time.end (s).
    gravity : float
        |g| (m/s2), along -z.
    overrides : iterable of str
        ``key=value`` settings applied on top (as ``--set``).
    """
    dx = diameter / cells_per_d
    n = [max(1, round(side / dx)) for side in box]
    upper = [k * dx for k in n]
    text = f"""
name = "closed_box_settling"
[domain]
upper = [{upper[0]}, {upper[1]}, {upper[2]}]
cell_size = {dx}
gravity = [0.0, 0.0, {-gravity}]
[fluids.water]
density = {rho_f}
viscosity = {mu / rho_f}
[fluid]
advection = "central"
[grains]
density = {rho_s}
placement = "explicit"
[[grains.classes]]
name = "sphere"
diameter = {diameter}
shape = "sphere"
[[grains.bodies]]
class = "sphere"
position = [{upper[0] / 2}, {upper[1] / 2}, {release_height}]
[time]
end = {end}
cfl = {cfl}
"""
    return loads_case(text, overrides=tuple(overrides))


def ten_cate_fall(
    name: str, cells_per_d: int, end: float, reset: str = "auto", stop_height: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any]:
    """Release ten Cate's sphere in its closed box and follow the fall, every step.

    The sphere's centre starts 127.5 mm above the floor (2.2 d below the lid). The run goes through
    the one simulation loop (:class:`coupler.simulation.Simulation`): each step is the fluid's
    stable step, capped so that the sphere moves at most ``time.cfl`` cells; the sphere is a free
    rigid body (no contacts). Its density ratio 1.16 is below what ``coupler run`` accepts with the
    explicit coupling, so the loop's density check is off here; the validation that calls this
    shows the fall bounded (``tests/validation/test_coupled_settling_re.py``).

    Parameters
    ----------
    name : {"E1", "E2", "E3", "E4"}
        The oil of :data:`TEN_CATE`.
    cells_per_d : int
        Cells per sphere diameter.
    end : float
        Longest simulated time (s).
    reset : str
        ``coupling.reset`` (:data:`coupler.coupling.step.RESETS`).
    stop_height : float
        Stop once the centre is below this height above the floor (m); 0 runs to ``end``.

    Returns
    -------
    times, heights, velocities : arrays
        Time (s), centre height (m) and vertical velocity (m/s) at the start and after every step.
    simulation : coupler.simulation.Simulation
        The run at the end (``steps``; ``coupling.velocity`` for the lateral velocity).
    """
    from coupler.native.participants import NativeDem
    from coupler.native.simulation import RigidBodies
    from coupler.simulation import Simulation

    d, rho_s, box = TEN_CATE_SPHERE["d"], TEN_CATE_SPHERE["rho_s"], TEN_CATE_SPHERE["box"]
    oil = TEN_CATE[name]
    release = 0.1275
    settings = (f'coupling.reset="{reset}"', f"output.interval={end}", "output.vtk=false",
                "output.contacts=false", 'output.fields=["velocity"]')
    case = closed_box_settling_case(d, cells_per_d, box, rho_s, oil["rho_f"], oil["mu"], release, cfl=0.5, end=end,
                                    overrides=settings)
    times, heights, speeds = [0.0], [release], [0.0]

    def record(sim: Simulation) -> None:
        times.append(sim.time)
        heights.append(float(sim.coupling.position[0, 2]))
        speeds.append(float(sim.coupling.velocity[0, 2]))

    with tempfile.TemporaryDirectory(prefix="coupler-ten-cate-") as folder:
        sim = Simulation(case, folder, dem=NativeDem(RigidBodies.from_case(case, motion="free")), progress=False,
                         callbacks=[record], stop=lambda _: heights[-1] <= stop_height, checkpoint_interval=math.inf,
                         check_density=False)
        sim.run()
    return np.array(times), np.array(heights), np.array(speeds), sim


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
