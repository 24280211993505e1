"""The same scenes on LIGGGHTS and on the native DEM: collision_pair and a small bed pour.

LIGGGHTS runs through ``coupler.runner.run_case`` (``coupling.backend = "external"``), so
these tests also check the DEM-only external run and its ``results.h5`` layout. The
native side runs through the same runner; while the native DEM engine is not importable
its comparisons skip (and fail under CI=true), the analytic checks still run.
"""

from __future__ import annotations

import importlib.util
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import CASES, REPO, require, require_liggghts

from coupler.case import load_case
from coupler.liggghts.run import settled_height
from coupler.placement import initial_bodies
from coupler.results import ResultsReader
from coupler.runner import run_case

pytestmark = pytest.mark.liggghts

#: Small version of cases/bed_pour.toml for the tests (80 grains of the two smallest classes,
#: softer contacts).
SMALL_POUR = [
    "grains.count=80",
    "domain.upper=[0.3, 0.3, 0.8]",
    "grains.region.upper=[0.3, 0.3, 0.8]",
    'grains.classes=[{name = "D40", diameter = 0.04}, {name = "D50", diameter = 0.05}]',
    "contact.normal_stiffness=1e5",  # t_c = 2.2 ms: 10^4 steps, affordable on both paths
    "time.end=1.1",
    "output.interval=0.05",
    "output.vtk=false",
]

#: The native side of a both-path comparison runs the LIGGGHTS 3.8 tangential law
#: (Coulomb cap on the spring alone); the LIGGGHTS writer ignores the key.
LIGGGHTS_LAW = ['contact.tangential_cap="spring"']


def _velocities(out):
    with ResultsReader(out / "results.h5") as r:
        return r.time, r.bodies("velocity"), r.bodies("position")


def _velocities_last_position(pour):
    return pour[2][2][-1]


def _restitution(v):
    return (v[-1, 1, 0] - v[-1, 0, 0]) / (v[0, 0, 0] - v[0, 1, 0])


def _require_native():
    found = importlib.util.find_spec("coupler.native.dem.run") is not None
    require(found, "the native DEM engine (coupler.native.dem.run)")


def test_cli_external_dem_run_writes_the_results_layout(tmp_path):
    require_liggghts()
    out = tmp_path / "run"
    # a relative --out, as users type it (the LIGGGHTS worker runs in a folder of its own)
    result = subprocess.run(
        [sys.executable, "-m", "coupler", "run", str(CASES / "collision_pair.toml"), "--out", "run",
         "--set", "coupling.backend=external", "--set", "output.interval=0.002"],
        capture_output=True, text=True, cwd=tmp_path, timeout=120, env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    assert result.returncode == 0, result.stderr
    with ResultsReader(out / "results.h5") as r:
        assert r.attrs["backend"] == "liggghts"
        assert r.n_frames == 21
        assert np.abs(np.diff(r.time) - 0.002).max() < 1e-12
        for name, width in (("position", 3), ("quaternion", 4), ("velocity", 3), ("omega", 3),
                            ("contact_force", 3), ("fluid_force", 3)):
            assert r.bodies(name).shape == (21, 2, width)
        assert r.bodies("diameter").shape == (2,)
        assert np.all(np.isnan(r.bodies("exit_time")))
        assert r.class_names == ["D50"]
        # output.contacts (default on): a contact list per frame; the pair is apart at the end
        pair, force, point = r.contacts(r.n_frames - 1)
        assert pair.shape == (0, 2) and force.shape == (0, 3) and point.shape == (0, 3)
    assert (out / "liggghts" / "log.liggghts").is_file()
    assert (out / "vtk" / "grains.pvd").is_file()


@pytest.mark.parametrize(("model", "fraction"), [("hooke", 0.002), ("hertz", 0.01)])
def test_collision_pair_restitution_against_analytic(tmp_path, model, fraction):
    """At a fine step the spring-dashpot laws give the case's e to well under 1%.

    Hooke needs t_c/500: at t_c/20 the phase of the first overlap against the step
    changes e by up to 2.5% (measured 0.502-0.513 for t_c/20-t_c/30).
    """
    require_liggghts()
    case = load_case(CASES / "collision_pair.toml", overrides=[
        "coupling.backend=external", f"contact.model={model}", f"time.dem_dt_fraction={fraction}",
        "output.interval=0.001", "output.vtk=false"])
    run_case(case, tmp_path / "run")
    _, v, _ = _velocities(tmp_path / "run")
    e = _restitution(v)
    print(f"collision_pair on LIGGGHTS ({model}): e = {e:.5f} (case 0.5), "
          f"post velocities {v[-1, 0, 0]:.5f} {v[-1, 1, 0]:.5f}")
    assert abs(e / 0.5 - 1.0) < 0.01
    # equal masses, head-on: each comes back with e times its speed, momentum stays zero
    assert abs(v[-1, 0, 0] / -0.5 - 1.0) < 0.01 and abs(v[-1, 1, 0] / 0.5 - 1.0) < 0.01
    assert abs(v[-1, 0, 0] + v[-1, 1, 0]) < 1e-9
    assert np.abs(v[-1, :, 1:]).max() < 1e-12


def test_collision_pair_same_on_both_paths(tmp_path):
    require_liggghts()
    _require_native()
    results = {}
    for backend in ("external", "native"):
        # the same explicit step on both paths (t_c/474); the contact is over by 0.027 s. The
        # native normal law is the mean over the step (e = 0.50002 at t_c/92, issue 14 item 5);
        # LIGGGHTS samples it and depends on where the onset falls in the step (0.49439 at t_c/92,
        # 0.50099 at t_c/500), so the two are compared where LIGGGHTS's own error is small.
        case = load_case(CASES / "collision_pair.toml", overrides=[
            f"coupling.backend={backend}", "time.dem_dt=2e-6", "time.end=0.03", "output.interval=0.001",
            "output.vtk=false", *LIGGGHTS_LAW])
        run_case(case, tmp_path / backend)
        results[backend] = _velocities(tmp_path / backend)[1]
    e_l, e_n = (_restitution(results[b]) for b in ("external", "native"))
    print(f"collision_pair: e LIGGGHTS {e_l:.5f}, native {e_n:.5f}")
    assert abs(e_l / e_n - 1.0) < 0.01
    for body in (0, 1):
        v_l, v_n = results["external"][-1, body, 0], results["native"][-1, body, 0]
        assert abs(v_l / v_n - 1.0) < 0.01


@pytest.fixture(scope="module")
def small_pour(tmp_path_factory):
    require_liggghts()
    out = tmp_path_factory.mktemp("pour") / "liggghts"
    # The force-balance check below assumes the thesis law: with LIGGGHTS's rolling friction
    # (cdt) on, the per-body contact force and the listed pair forces do not close (floor share
    # down to -0.05 N measured), so this fixture turns rolling friction off.
    # 1.4 s: with LIGGGHTS's step consistent after the loop shortens it (a setup run after
    # ``timestep``), some pours still rock at 1.1 s (seed 8: 0.027 m/s; at rest from 1.35 s)
    overrides = ["coupling.backend=external", *SMALL_POUR, "contact.rolling_friction=0.0", "time.end=1.4"]
    case = load_case(CASES / "bed_pour.toml", overrides=overrides)
    summary = run_case(case, out)
    with ResultsReader(out / "results.h5") as r:
        last = r.n_frames - 1
        contacts = r.contacts(last)
        contact_force = r.bodies("contact_force")[last]
    return case, summary, _velocities(out), contacts, contact_force


def test_small_bed_pour_conserves_bodies_and_settles(small_pour):
    case, summary, (t, v, p), _, _ = small_pour
    n = case.grains.count
    assert summary["bodies"] == n and summary["exited"] == 0
    assert p.shape == (len(t), n, 3) and np.all(np.isfinite(p))
    lo, hi = np.array(case.domain.lower), np.array(case.domain.upper)
    assert np.all(p[-1] > lo) and np.all(p[-1] < hi)
    speed = np.linalg.norm(v[-1], axis=1)
    height = settled_height(p[-1])
    # 80 grains of mean volume about 4.5e-5 m3 on 0.09 m2 are 0.04 m of solid, about 0.07 m
    # of bed at porosity 0.4; the top 10% of centres lie a little above that
    print(f"small pour on LIGGGHTS: settled height {height:.4f} m, largest speed {speed.max():.2e} m/s")
    assert speed.max() < 1e-2
    assert 0.03 < height < 0.15


def test_settled_pour_contacts_balance_the_body_forces(small_pour):
    """At rest, contact_force of each body = the sum of its listed contacts, walls included.

    The pair rows come from ``compute pair/gran/local``, the wall rows (body, -1) from the
    wall fixes' stored forces; every contact point lies on the body's side of the wall.
    """
    case, _, _, (pair, force, point), contact_force = small_pour
    n = case.grains.count
    assert len(pair) > n / 2
    assert pair[:, 0].min() >= 0 and pair.max() < n and np.all(pair[:, 0] != pair[:, 1])
    walls = pair[:, 1] == -1
    assert walls.sum() >= 10  # the floor carries the bottom layer
    lo, hi = np.array(case.domain.lower), np.array(case.domain.upper)
    # a wall row's point is the middle of the overlap: half an overlap (< 1 mm) outside
    assert np.all(point > lo - 1e-3) and np.all(point < hi + 1e-3)
    # every wall row lies on a wall plane (within an overlap); the floor rows push up
    near = np.minimum(np.abs(point - lo), np.abs(point - hi)).min(axis=1)
    assert np.all(near[walls] < 1e-3)
    floor = walls & (np.abs(point[:, 2] - lo[2]) < 1e-3)
    assert floor.sum() >= 10 and np.all(force[floor, 2] > 0)
    listed = np.zeros((n, 3))
    np.add.at(listed, pair[:, 0], force)
    np.add.at(listed, pair[~walls, 1], -force[~walls])
    bodies = initial_bodies(case)
    weight = 9.81 * min(g.mass for g in bodies.templates)
    gap = np.abs(contact_force - listed).max()
    print(f"{int(walls.sum())} wall rows, {int((~walls).sum())} pair rows: largest |contact_force - listed| "
          f"{gap / weight:.2e} weights")
    # the listed forces are re-evaluated at the frame's velocities (speeds below 1e-2 m/s
    # here, 1.6e-5 of a weight measured): their dashpot part differs from the step's by c v
    assert gap <= 1e-3 * weight


def test_rolling_friction_pour_contacts_balance_in_total(tmp_path):
    """With LIGGGHTS's rolling friction (cdt) the bodies chatter: per body the listed contacts
    (re-evaluated at the frame) differ from the step's contact force (measured: 0.42 mean
    weights after 1.1 s here; 0.024 of a weight for 20 grains after 2.5 s, when the step's
    own contact force changes by 6 % of a weight from one step to the next), but over all
    bodies they balance exactly: internal forces cancel, floor and walls carry the weight."""
    require_liggghts()
    overrides = ["coupling.backend=external", *SMALL_POUR, "grains.count=30", "contact.rolling_friction=0.05"]
    case = load_case(CASES / "bed_pour.toml", overrides=overrides)
    run_case(case, tmp_path / "run")
    with ResultsReader(tmp_path / "run" / "results.h5") as r:
        last = r.n_frames - 1
        pair, force, _ = r.contacts(last)
        contact_force = r.bodies("contact_force")[last]
    n = case.grains.count
    listed = np.zeros((n, 3))
    np.add.at(listed, pair[:, 0], force)
    inner = pair[:, 1] >= 0
    np.add.at(listed, pair[inner, 1], -force[inner])
    bodies = initial_bodies(case)
    weight = 9.81 * sum(bodies.templates[int(c)].mass for c in bodies.class_index)
    per_body = np.abs(contact_force - listed).max()
    total = np.abs(contact_force.sum(axis=0) - listed.sum(axis=0)).max()
    print(f"rolling friction: per body {per_body / weight * n:.2e} mean weights, total {total / weight:.2e} of the "
          f"weight; floor and walls carry {listed[:, 2].sum() / weight:.4f} of it")
    assert total <= 1e-9 * weight
    assert abs(listed[:, 2].sum() / weight - 1.0) < 0.02  # 0.9916: still settling at 1.1 s


def _pour_heights(tmp_path, extra):
    heights = {}
    for backend in ("external", "native"):
        case = load_case(CASES / "bed_pour.toml", overrides=[f"coupling.backend={backend}", *SMALL_POUR, *LIGGGHTS_LAW,
                                                                 *extra])
        run_case(case, tmp_path / backend)
        _, _, p = _velocities(tmp_path / backend)
        assert p.shape[1] == case.grains.count
        heights[backend] = settled_height(p[-1])
    return heights["external"], heights["native"]


def test_small_frictionless_pour_same_on_both_paths(tmp_path):
    """Without friction (sliding and rolling) the two contact laws are the same spring-dashpot: the
    mean settled height over three seeds agrees within 5 % (the pours are chaotic: one seed's height
    moves by a few % with any change of the trajectory; measured earlier 0.0568 / 0.0569 m for seed 7
    and 0.0613 / 0.0603 m for seed 8). The native law integrates the force exactly over the part of a
    step in contact at onset and separation (coupler.native.dem, restitution within 1 % of e), which
    LIGGGHTS does not."""
    require_liggghts()
    _require_native()
    extra = ["contact.friction=0.0", "contact.rolling_friction=0.0"]
    pairs = [_pour_heights(tmp_path / f"seed{seed}", [*extra, f"grains.seed={seed}"]) for seed in (7, 8, 9)]
    for seed, (h_l, h_n) in zip((7, 8, 9), pairs, strict=True):
        print(f"frictionless small pour seed {seed}: settled height LIGGGHTS {h_l:.4f} m, native {h_n:.4f} m")
    mean_l = float(np.mean([p[0] for p in pairs]))
    mean_n = float(np.mean([p[1] for p in pairs]))
    assert abs(mean_l / mean_n - 1.0) < 0.05, (mean_l, mean_n)


def test_small_bed_pour_same_on_both_paths(tmp_path):
    """With the LIGGGHTS tangential law on the native side the frictional pours agree: the mean settled
    height over three seeds within 5 %.

    LIGGGHTS 3.8 ``tangential history`` compares only the spring force with mu |Fn| and
    adds the dashpot uncapped while sticking (``contact.tangential_cap = "spring"``).
    A single pour is chaotic: measured settled heights LIGGGHTS / native (seeds 7-11) with the
    spring cap 0.0771/0.0790, 0.0815/0.0777, 0.0788/0.0791, 0.0811/0.0787, 0.0764/0.0801 m
    (-2.4 %, +4.9 %, -0.4 %, +3.0 %, -4.6 %: a spread of about 4 % per seed), so one seed may
    differ by 5 % without any difference of the laws; the mean of three has about 4 % / sqrt(3) =
    2.3 % of that spread, and 5 % is twice it. The native default (``"total"``, cap on spring +
    dashpot) gives 0.0731, 0.0757, 0.0766, 0.0723, 0.0781 m (LIGGGHTS +5.4 %, +7.7 %, +2.8 %,
    +12.2 %, -2.2 %).
    """
    require_liggghts()
    _require_native()
    pairs = [_pour_heights(tmp_path / f"seed{seed}", [f"grains.seed={seed}"]) for seed in (7, 8, 9)]
    for seed, (h_l, h_n) in zip((7, 8, 9), pairs, strict=True):
        print(f"small pour seed {seed}: settled height LIGGGHTS {h_l:.4f} m, native {h_n:.4f} m")
    mean_l = float(np.mean([p[0] for p in pairs]))
    mean_n = float(np.mean([p[1] for p in pairs]))
    assert math.isfinite(mean_l)
    assert abs(mean_l / mean_n - 1.0) < 0.05, (mean_l, mean_n)


def test_rough_bed_holds_grains_and_outflow_records_exits(tmp_path):
    """A fixed bed of spheres (one immovable LIGGGHTS body) and an outflow face."""
    require_liggghts()
    overrides = [
        "coupling.backend=external", "grains.count=30", "domain.upper=[0.3, 0.3, 0.6]",
        "grains.region.lower=[0.0, 0.0, 0.12]", "grains.region.upper=[0.3, 0.3, 0.6]",
        'grains.classes=[{name = "D40", diameter = 0.04}]',
        'bed={type = "grains", grain_diameter = 0.03, layers = 1, arrangement = "hexagonal"}',
        "boundaries.x_max.type=outflow", "time.end=0.8", "output.interval=0.05", "output.vtk=false",
    ]
    case = load_case(CASES / "bed_pour.toml", overrides=overrides)
    summary = run_case(case, tmp_path / "run")
    with ResultsReader(tmp_path / "run" / "results.h5") as r:
        p = r.bodies("position")
        exit_time = r.bodies("exit_time")
        t = r.time
    inside = np.isnan(exit_time)
    print(f"rough bed: {int((~inside).sum())} of 30 left through x_max, lowest centre {p[-1, inside, 2].min():.4f} m")
    assert summary["exited"] == int((~inside).sum())
    # the bed spheres (d = 30 mm, centres at 15 mm) hold every grain above their tops
    assert p[-1, inside, 2].min() > 0.03
    assert np.all(p[-1, inside, 0] < 0.3)
    for body in np.flatnonzero(~inside):
        k = int(np.argmin(np.abs(t - exit_time[body])))
        assert p[k, body, 0] > 0.3 and np.array_equal(p[-1, body], p[k, body])
