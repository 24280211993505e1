"""LIGGGHTS on 2 MPI ranks (``coupling.dem_ranks = 2``): a clump crossing the process border,
the small bed pour on 1 and 2 ranks, and a coupled native/liggghts run.

Every test runs the real ``libliggghts.so.3`` under ``mpirun -np 2`` (Open MPI, loopback only);
under CI=true a missing LIGGGHTS fails them.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import CASES, require_liggghts

from coupler.case import load_case, loads_case
from coupler.liggghts.run import open_session, settled_height
from coupler.results import ResultsReader
from coupler.runner import run_case

pytestmark = pytest.mark.liggghts

G = 9.81

#: One clump in a box long in x: LIGGGHTS's grid of 2 ranks (``processors * * *``) cuts it at
#: x = 0.45 m; the clump starts at x = 0.35 m moving at 1 m/s in +x.
CROSSING = f"""
name = "crossing"
[domain]
upper = [0.9, 0.3, 0.3]
cell_size = 0.05
gravity = [0.0, 0.0, -{G}]
[coupling]
dem_ranks = 2
[grains]
placement = "explicit"
[[grains.classes]]
name = "D50"
diameter = 0.05
[[grains.bodies]]
class = "D50"
position = [0.35, 0.15, 0.15]
quaternion = [0.9233805168766387, 0.10259783520851541, 0.3077935056255462, -0.20519567041703082]
velocity = [1.0, 0.0, 0.0]
[time]
end = 0.2
dem_dt = 4.0e-5
"""


def test_clump_crossing_the_process_border_keeps_mass_momentum_and_loads(tmp_path):
    """A constant fluid force F and torque T on a free clump that moves from rank 0's box into rank
    1's: its momentum grows by (F + m g) t and its angular momentum by T t, exactly (velocity Verlet
    is exact for a constant force; the world-frame angular momentum of a free body changes by the
    torque alone), and LIGGGHTS's total force on it at the end is still F + m g.

    References are analytic (Newton's second law with the template's mass), not the code's. The
    tolerance 1e-9 is rounding over 5000 steps; a load left behind on the rank the clump left
    (``fix multisphere`` does not move ``dragforce_cm`` with a body) changes the momentum by a
    fraction of F t, 8 orders of magnitude above it.
    """
    require_liggghts()
    case = loads_case(CROSSING)
    dem, inp = open_session(case, tmp_path)
    try:
        start = dem.call("state")
        mass = float(start["mass"][0])
        assert abs(mass / inp.bodies.templates[0].mass - 1.0) < 1e-14
        force = np.array([[2.0 * mass, 0.0, mass * G + 0.5 * mass]])
        torque = np.array([[3e-5, -2e-5, 1e-5]])
        dem.call("set_fluid_loads", force, torque)
        n_steps = 5000
        t = n_steps * inp.dt
        half = dem.call("advance", n_steps // 2)
        middle = dem.call("state")
        dem.call("advance", n_steps - n_steps // 2)
        end = dem.call("state")
        total = dem.call("total_force")
    finally:
        dem.close()
    grid = (tmp_path / "log.liggghts").read_text()
    assert "2 by 1 by 1 MPI processor grid" in grid
    x0, v0 = start["position"][0], start["velocity"][0]
    accel = force[0] / mass + np.array([0.0, 0.0, -G])
    # it crossed x = 0.45 m (the middle of the box, the ranks' border) during the run
    assert x0[0] < 0.45 < end["position"][0, 0] and half == pytest.approx(0.5 * t)
    print(f"crossing clump: x {x0[0]:.3f} -> {middle['position'][0, 0]:.3f} -> {end['position'][0, 0]:.3f} m")
    expected_v = v0 + accel * t
    expected_x = x0 + v0 * t + 0.5 * accel * t * t
    expected_l = start["angular_momentum"][0] + torque[0] * t
    dv = np.abs(end["velocity"][0] - expected_v).max() / np.abs(accel * t).max()
    dx = np.abs(end["position"][0] - expected_x).max()
    dl = np.abs(end["angular_momentum"][0] - expected_l).max() / np.abs(torque[0] * t).max()
    print(f"  momentum error {dv:.2e} of F t, position error {dx:.2e} m, angular momentum error {dl:.2e} of T t")
    assert dv < 1e-9 and dx < 1e-9 and dl < 1e-9
    # after the crossing LIGGGHTS still applies F (no contact: total force = F + m g) and the mass
    assert np.abs(total[0] - (force[0] + mass * np.array([0.0, 0.0, -G]))).max() < 1e-9 * mass * G
    assert end["mass"][0] == mass


#: The small pour of tests/integration/test_liggghts_paths.py (80 grains of two classes).
SMALL_POUR = [
    "coupling.backend=external",
    "grains.count=80",
    "domain.upper=[0.3, 0.3, 0.8]",
    "grains.region.upper=[0.3, 0.3, 0.8]",
    'grains.classes=[{name = "D40", diameter = 0.04}, {name = "D50", diameter = 0.05}]',
    "contact.normal_stiffness=1e5",
    "time.end=1.4",  # seed 8 still rocks at 1.1 s (0.027 m/s), at rest from 1.35 s
    "output.interval=0.05",
    "output.vtk=false",
]


def _pour(tmp_path, seed: int, ranks: int) -> tuple[float, float, int]:
    case = load_case(CASES / "bed_pour.toml", overrides=[*SMALL_POUR, f"grains.seed={seed}",
                                                          f"coupling.dem_ranks={ranks}"])
    out = tmp_path / f"seed{seed}-ranks{ranks}"
    summary = run_case(case, out)
    assert summary["bodies"] == 80 and summary["exited"] == 0
    with ResultsReader(out / "results.h5") as r:
        p = r.bodies("position")[-1]
        v = r.bodies("velocity")[-1]
        pairs = r.contacts(r.n_frames - 1)[0]
    return settled_height(p), float(np.linalg.norm(v, axis=1).max()), len(pairs)


def test_small_bed_pour_same_on_1_and_2_ranks(tmp_path):
    """The small bed pour on 1 and 2 ranks: the mean settled height over three seeds within 5 %, the
    tolerance of tests/integration/test_liggghts_paths.py's pour comparison and for the same reason:
    the pours are chaotic, and 2 ranks sum LIGGGHTS's forces in another order, so the two trajectories
    part after the first contacts (one seed's height moves by about 4 %); the mean of three has about
    2.3 % of that spread, 5 % is twice it. Both settle (largest speed below 1e-2 m/s) and the
    2-rank contact lists, gathered from both ranks, are as long as the serial ones within the same
    spread. Measured (seeds 7, 8, 9, 1.4 s): 0.0780 / 0.0780, 0.0826 / 0.0826, 0.0832 / 0.0832 m,
    largest speeds 5e-5 to 1.4e-4 m/s; about 45 s for the six pours on the shared 2-core machine."""
    require_liggghts()
    rows = {(seed, ranks): _pour(tmp_path, seed, ranks) for seed in (7, 8, 9) for ranks in (1, 2)}
    for seed in (7, 8, 9):
        (h1, s1, c1), (h2, s2, c2) = rows[(seed, 1)], rows[(seed, 2)]
        print(f"small pour seed {seed}: height 1 rank {h1:.4f} m, 2 ranks {h2:.4f} m; largest speed "
              f"{s1:.1e} / {s2:.1e} m/s; contacts {c1} / {c2}")
        assert s1 < 1e-2 and s2 < 1e-2
    mean1 = float(np.mean([rows[(s, 1)][0] for s in (7, 8, 9)]))
    mean2 = float(np.mean([rows[(s, 2)][0] for s in (7, 8, 9)]))
    contacts1 = float(np.mean([rows[(s, 1)][2] for s in (7, 8, 9)]))
    contacts2 = float(np.mean([rows[(s, 2)][2] for s in (7, 8, 9)]))
    assert abs(mean2 / mean1 - 1.0) < 0.05, (mean1, mean2)
    assert abs(contacts2 / contacts1 - 1.0) < 0.1, (contacts1, contacts2)


#: The shipped settling sphere on native/liggghts, coarse and short (one body, no contact: the
#: two runs differ only by the order of LIGGGHTS's sums over the ranks).
SETTLING = (
    'coupling.fluid="native"', 'coupling.dem="liggghts"',
    "domain.upper=[0.04, 0.04, 0.1]", "domain.cell_size=0.0025",
    "grains.bodies[0].position=[0.02, 0.02, 0.08]",
    "time.end=0.03", "output.interval=0.005", "output.vtk=false", "output.contacts=false",
    'output.fields=["velocity"]',
)


def test_coupled_native_liggghts_on_2_ranks_matches_1_rank(tmp_path):
    """native/liggghts with LIGGGHTS on 2 ranks follows the 1-rank run: positions within 1e-9 m
    (rounding; a fluid load doubled by the ranks' sum or lost would move the sphere by millimetres
    in 0.03 s) and the sphere falls."""
    require_liggghts()
    paths = {}
    for ranks in (1, 2):
        case = load_case(CASES / "settling_sphere.toml", (*SETTLING, f"coupling.dem_ranks={ranks}"))
        run_case(case, tmp_path / f"ranks{ranks}")
        with ResultsReader(tmp_path / f"ranks{ranks}" / "results.h5") as r:
            paths[ranks] = (r.time, r.bodies("position")[:, 0], r.bodies("velocity")[:, 0])
    (t1, p1, v1), (t2, p2, v2) = paths[1], paths[2]
    assert np.array_equal(t1, t2)
    gap = float(np.abs(p2 - p1).max())
    print(f"native/liggghts 1 vs 2 ranks: fall {p1[0, 2] - p1[-1, 2]:.3e} m, largest gap {gap:.2e} m, "
          f"end speed {v1[-1, 2]:.5f} / {v2[-1, 2]:.5f} m/s")
    assert p1[0, 2] - p1[-1, 2] > 1e-3
    assert gap < 1e-9


def test_liggghts_error_on_2_ranks_is_one_line_and_leaves_no_rank(tmp_path):
    """A LIGGGHTS error under mpirun: the worker raises LIGGGHTS's own line (mpirun's banner goes to
    mpirun.log), and no rank is left running."""
    require_liggghts()
    from coupler.errors import ExternalCodeError
    from coupler.liggghts.worker import LiggghtsWorker

    (tmp_path / "in.bad").write_text("bogus_command 1 2\n")
    with pytest.raises(ExternalCodeError, match=r"^LIGGGHTS: ERROR: Unknown command: bogus_command") as info:
        LiggghtsWorker(str(tmp_path / "in.bad"), log_path=str(tmp_path / "log"), screen_path=str(tmp_path / "screen"),
                       position=[[0.0, 0.0, 0.0]], velocity=[[0.0, 0.0, 0.0]], omega=[[0.0, 0.0, 0.0]],
                       quaternion=[[1.0, 0.0, 0.0, 0.0]], principal_moments=[[1.0, 1.0, 1.0]], n_fixed_bodies=0,
                       dt=1e-5, ranks=2, cwd=str(tmp_path))
    assert "\n" not in str(info.value)
    assert (tmp_path / "mpirun.log").exists()
    # the ranks work in tmp_path: none is left there
    left = []
    for proc in Path("/proc").iterdir():
        with contextlib.suppress(OSError):
            if proc.name.isdigit() and os.readlink(proc / "cwd") == str(tmp_path):
                left.append(proc.name)
    assert not left
