"""DEM-only runs on LIGGGHTS (``backend = "external"`` without a fluid) and a throughput probe.

:func:`run_liggghts` is what ``coupler run CASE`` calls for an external DEM-only scene:
it writes the LIGGGHTS input, starts the worker, advances frame by frame and writes
``results.h5`` in the same layout as the native path (through :mod:`coupler.results`),
plus a VTK series of the spheres. :func:`run_liggghts_steps` times the stepping alone
(for ``benchmarks/dem_throughput.py``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.case import FACES, Case
from coupler.errors import CaseError
from coupler.liggghts.session import _rotation
from coupler.liggghts.worker import LiggghtsWorker
from coupler.liggghts.writer import LiggghtsInput, write_input
from coupler.placement import InitialBodies, fixed_bed_spheres, initial_bodies

__all__ = [
    "OVERLAP_TOLERANCE",
    "check_initial_state",
    "open_session",
    "run_liggghts",
    "run_liggghts_steps",
    "settled_height",
    "sphere_centres",
]

FloatArray = npt.NDArray[np.float64]


#: Largest initial overlap accepted, as a fraction of the smaller radius (the native DEM's).
OVERLAP_TOLERANCE = 0.01


def check_initial_state(case: Case, bodies: InitialBodies, tolerance: float = OVERLAP_TOLERANCE) -> None:
    """Refuse the bodies the native DEM refuses: overlaps and wall penetrations above ``tolerance``.

    The native DEM's own check (:class:`coupler.native.dem.model.DemModel` built on the same
    bodies, walls and fixed bed), so a scene is accepted or refused the same way on both
    paths; it runs before LIGGGHTS starts.

    Parameters
    ----------
    case : Case
        The scene (walls, bed, contact law).
    bodies : InitialBodies
        The bodies to insert.
    tolerance : float
        Largest overlap, as a fraction of the smaller radius of the two spheres (-).

    Raises
    ------
    CaseError
        ``file: grains: bodies overlap at start beyond 0.01 of a radius (deepest ...)``, or
        bodies inside a wall or outside the domain.
    """
    if bodies.count == 0:
        return
    from coupler.native.dem.contact import ContactLaw
    from coupler.native.dem.model import Clump, DemModel
    from coupler.native.dem.walls import walls_from_case

    fixed_c, fixed_r = fixed_bed_spheres(case)
    DemModel([Clump.from_grain(g) for g in bodies.templates], bodies.class_index, bodies.position, bodies.quaternion,
             bodies.velocity, bodies.omega, ContactLaw.from_case(case.contact), walls=walls_from_case(case),
             gravity=case.domain.gravity, domain_lower=case.domain.lower, domain_upper=case.domain.upper,
             fixed_centres=fixed_c, fixed_radii=fixed_r, overlap_tolerance=tolerance, source=case.source_path,
             threads=1)


def open_session(
    case: Case,
    work_dir: str | Path,
    bodies: InitialBodies | None = None,
    dt: float | None = None,
    mass_properties: str = "exact",
    thermo_every: int = 1000,
    contacts: bool = False,
    timeout: float | None = None,
    check_overlaps: bool = True,
    data_interface: bool = True,
) -> tuple[LiggghtsWorker, LiggghtsInput]:
    """Write the input into ``work_dir`` and start a worker with the scene's bodies inserted.

    Parameters
    ----------
    case : Case
        The scene.
    work_dir : str or Path
        Folder of the input, the sphere files, the log and the screen file.
    bodies : InitialBodies, optional
        The bodies (default :func:`coupler.placement.initial_bodies` of the case).
    dt : float, optional
        DEM step (s), see :func:`coupler.liggghts.writer.write_input`.
    mass_properties, thermo_every, contacts
        As :func:`coupler.liggghts.writer.write_input`.
    timeout : float, optional
        Longest wait for one answer of the worker (s); None: sized from the step time
        (:func:`coupler.liggghts.worker.call_timeout`).
    check_overlaps : bool
        Refuse overlaps above 1 % of the smaller radius first (:func:`check_initial_state`);
        off only to re-insert bodies of a running scene.
    data_interface : bool
        DEM-only cases: define the coupling fixes for the per-body data interface
        (:func:`coupler.liggghts.writer.write_input`); off, one rank only, and only the bodies'
        motion can be read (the views).

    Returns
    -------
    (LiggghtsWorker, LiggghtsInput)
        The worker (call ``advance``, ``state``, ``set_fluid_loads``, ``close``) and the input.
    """
    work = Path(work_dir)
    if bodies is None:
        bodies = initial_bodies(case)
    if check_overlaps:
        check_initial_state(case, bodies)
    inp = write_input(case, work, bodies=bodies, dt=dt, mass_properties=mass_properties, thermo_every=thermo_every,
                      contacts=contacts, data_interface=data_interface)
    b = inp.bodies
    moments = np.array([g.principal_moments for g in b.templates])[b.class_index] if b.count else np.zeros((0, 3))
    worker = LiggghtsWorker(
        str(inp.script),
        log_path=str(work / "log.liggghts"),
        screen_path=str(work / "screen.liggghts"),
        position=b.position,
        velocity=b.velocity,
        omega=b.omega,
        quaternion=b.quaternion,
        principal_moments=moments,
        n_fixed_bodies=inp.n_fixed_bodies,
        dt=inp.dt,
        wall_planes=inp.wall_planes if contacts else (),
        timeout=timeout,
        cwd=str(work.resolve()),
        ranks=case.coupling.dem_ranks,
        periodic_lengths=tuple(
            float(case.domain.upper[a] - case.domain.lower[a])
            if case.boundaries.face(f"{'xyz'[a]}_min").type == "periodic" else 0.0 for a in range(3)),
    )
    return worker, inp


def sphere_centres(
    bodies: InitialBodies, position: FloatArray, quaternion: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """World centres (M, 3) and radii (M,) of every sphere, rebuilt from the body poses.

    Notes
    -----
    r_i = r_G + R(q) r_i* (thesis Eqs. (A.3.193)-(A.3.194)).
    """
    if bodies.count == 0:
        return np.zeros((0, 3)), np.zeros(0)
    rot = _rotation(np.asarray(quaternion, dtype=np.float64))
    centres, radii = [], []
    for i, c in enumerate(bodies.class_index):
        body = bodies.templates[int(c)].spheres_body
        centres.append(position[i] + body.centres @ rot[i].T)
        radii.append(body.radii)
    return np.vstack(centres), np.concatenate(radii)


def settled_height(position: npt.ArrayLike, fraction: float = 0.1) -> float:
    """Mean z (m) of the highest ``fraction`` of the bodies' centres (the settled bed height)."""
    z = np.sort(np.asarray(position, dtype=np.float64)[:, 2])
    k = max(1, int(round(fraction * len(z))))
    return float(z[-k:].mean())


def _open_faces(case: Case) -> list[tuple[int, int, float]]:
    """(axis, side, value) of faces that grains leave through (outflow, atmosphere)."""
    out = []
    for face in FACES:
        boundary = case.boundaries.face(face)
        if boundary.type in ("outflow", "atmosphere"):
            axis = "xyz".index(face[0])
            side = -1 if face.endswith("min") else 1
            value = case.domain.lower[axis] if side < 0 else case.domain.upper[axis]
            out.append((axis, side, value))
    return out


def run_liggghts(case: Case, out_dir: str | Path) -> dict[str, Any]:
    """Run an external DEM-only scene on LIGGGHTS through the one loop.

    :class:`coupler.simulation.Simulation` with :class:`coupler.liggghts.participant.LiggghtsParticipant`:
    ``results.h5`` (poses, velocities, angular velocities, contact forces, exit times, contacts),
    ``vtk/grains.pvd``, and LIGGGHTS's input, log and screen files in ``out_dir/liggghts``.

    Raises
    ------
    CaseError
        A scene with a fluid or without grains.
    ExternalCodeError
        LIGGGHTS failed (its own error line).
    """
    if case.fluid is not None:
        raise CaseError(f"{case.source_path}: fluid: run_liggghts runs DEM-only scenes (the coupled loop runs fluids)")
    if case.grains is None:
        raise CaseError(f"{case.source_path}: grains: a DEM-only scene needs [grains]")
    from coupler.simulation import run

    return run(case, out_dir)


def run_liggghts_steps(case: Case, n_steps: int, work_dir: str | Path | None = None) -> dict[str, float]:
    """Time ``n_steps`` LIGGGHTS steps of a scene (setup and insertion not counted).

    Parameters
    ----------
    case : Case
        A scene with grains (the fluid, if any, is ignored).
    n_steps : int
        DEM steps to time.
    work_dir : str or Path, optional
        Where to keep the input and log (default: a temporary folder, removed after).

    Returns
    -------
    dict
        ``sphere_steps_per_s``, ``steps_per_s``, ``n_spheres``, ``n_bodies``, ``wall_s``, ``dt_s``.
    """
    if case.grains is None:
        raise CaseError(f"{case.source_path}: grains: nothing to step")

    def measure(folder: Path) -> dict[str, float]:
        lean = case.model_copy(update={"fluid": None})
        # no coupling fix on one rank (the views place and read the bodies)
        worker, inp = open_session(lean, folder, thermo_every=max(1, n_steps),
                                   data_interface=lean.coupling.dem_ranks > 1)
        try:
            worker.call("advance", 1, steps=1)
            t0 = time.perf_counter()
            worker.call("advance", int(n_steps), steps=int(n_steps))
            wall = time.perf_counter() - t0
        finally:
            worker.close()
        n_spheres = sum(len(inp.bodies.templates[int(c)].radii) for c in inp.bodies.class_index)
        return {
            "sphere_steps_per_s": n_spheres * n_steps / wall,
            "steps_per_s": n_steps / wall,
            "n_spheres": float(n_spheres),
            "n_bodies": float(inp.bodies.count),
            "wall_s": wall,
            "dt_s": inp.dt,
        }

    if work_dir is not None:
        return measure(Path(work_dir))
    with tempfile.TemporaryDirectory(prefix="liggghts_steps_") as tmp:
        return measure(Path(tmp))
