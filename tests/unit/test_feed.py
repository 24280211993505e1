"""The gravel feed (``grains.feed``): the fed mass follows the set rate per class, grains enter
without overlaps, bad feeds are refused in one line naming the file and the key."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.case import loads_case
from coupler.errors import CaseError
from coupler.feed import check_feed
from coupler.native.dem.model import DemModel
from coupler.results import ResultsReader
from coupler.runner import run_case

RATE = 2.0  # kg/s
BOX = f"""name = "feed_box"
[domain]
lower = [0.0, 0.0, 0.0]
upper = [0.6, 0.3, 0.4]
cell_size = 0.05
[boundaries]
x_max = {{ type = "outflow" }}
[bed]
type = "grains"
grain_diameter = 0.03
layers = 1
[grains]
density = 2650.0
count = 5
seed = 3
feed = {{ rate = {RATE}, classes = ["D40", "D50"] }}
[[grains.classes]]
name = "D40"
diameter = 0.040
fraction = 0.25
[[grains.classes]]
name = "D50"
diameter = 0.050
fraction = 0.75
[[grains.classes]]
name = "D90"
diameter = 0.090
fraction = 1.0
[contact]
model = "hooke"
normal_stiffness = 2.0e4
[time]
end = 1.0
[output]
interval = 0.1
vtk = false
"""


def test_fed_mass_follows_the_set_rate_per_class(tmp_path):
    """A DEM-only run: per class, the mass that has entered by each frame is w_c R t to within half
    of one of its grains (the feed's discreteness) plus one DEM step of the rate (an entry waits for
    the next DEM step)."""
    case = loads_case(BOX, source="feed_box.toml")
    h = DemModel.from_case(case).case_time_step(case)
    run_case(case, tmp_path / "run")
    with ResultsReader(tmp_path / "run" / "results.h5") as r:
        x = r.bodies("position")[..., 0]
        cls = np.asarray(r.bodies("class"))
        mass = np.asarray(r.bodies("mass"))
        times = np.asarray(r.time)
    n0 = 5
    fed = np.arange(len(mass)) >= n0
    shares = {0: 0.25, 1: 0.75}  # the fed classes' mass fractions, renormalised over D40 + D50
    worst = 0.0
    for f, t in enumerate(times):
        inside = fed & (x[f] > case.domain.lower[0])  # parked grains wait 1 m upstream of the box
        for c, w in shares.items():
            m_c = float(mass[cls == c][0])
            got = float(mass[inside & (cls == c)].sum())
            gap = got - w * RATE * t
            worst = max(worst, abs(gap) / m_c)
            bound = 0.5 * m_c + w * RATE * h
            assert -bound - 1e-12 <= gap <= bound + 1e-12, (t, c, got)
        assert not np.any(fed & (x[f] > case.domain.lower[0]) & (cls == 2))  # D90 is not fed
    total = float(mass[fed & (x[-1] > case.domain.lower[0])].sum())
    print(f"fed {total:.3f} kg in {times[-1]:.2f} s at {RATE} kg/s; worst class gap {worst:.2f} grains")
    assert total / times[-1] == pytest.approx(RATE, abs=0.5 * float(mass[cls == 0][0] + mass[cls == 1][0]) / times[-1])


def test_fed_grains_enter_without_overlap():
    case = loads_case(BOX, source="feed_box.toml", overrides=["grains.feed.rate=6.0"])
    model = DemModel.from_case(case)
    dt = model.case_time_step(case)
    s = model.n_spheres
    entered = 0
    for _ in range(60):
        before = np.isnan(np.asarray(model.entry_time)).copy()
        model.enter_due(model.time + dt)
        new = np.flatnonzero(before & ~np.isnan(np.asarray(model.entry_time)))
        body = np.asarray(model.sphere_body)
        centres = np.concatenate([np.asarray(model.sphere_position), np.asarray(model.fixed_position)])
        radii = np.concatenate([np.asarray(model.sphere_radius), np.asarray(model.fixed_radius)])
        owner = np.concatenate([body, np.full(len(radii) - s, -1)])
        live = np.concatenate([np.asarray(model.active)[body], np.ones(len(radii) - s, dtype=bool)])
        for b in new:
            mine = owner == b
            others = live & ~mine
            gap = (np.linalg.norm(centres[mine][:, None] - centres[others][None], axis=2)
                   - radii[mine][:, None] - radii[others][None])
            assert gap.min() >= 0.0
            assert np.all(centres[mine] - radii[mine][:, None] >= np.asarray(case.domain.lower) - 1e-12)
            assert np.all(centres[mine] + radii[mine][:, None] <= np.asarray(case.domain.upper) + 1e-12)
        entered += len(new)
        model._step(dt, 200)  # the kernel alone: the entries are the ones checked above
    print(f"{entered} grains entered")
    assert entered >= 10


@pytest.mark.parametrize(("override", "needle"), [
    ('grains.feed={rate=1.0,classes=["D120"]}', "feed.classes: ['D120'] are not among the classes"),
    ("grains.feed={rate=-1.0}", "grains.feed.rate: must be > 0"),
    ("grains.feed={rate=1.0,start=2.0}", "grains.feed.start: 2 s is not before time.end"),
    ('coupling.dem="liggghts"', "grains.feed: the feed runs on the native DEM only"),
    ("grains.feed={rate=1.0,region={lower=[0,0,0.1],upper=[0.03,0.3,0.4]}}",
     "grains.feed.region: [0.0, 0.0, 0.1]..[0.03, 0.3, 0.4] m is smaller than a grain of class D40"),
    ("grains.feed={rate=1.0e5}", "grains.feed.rate: 100000 kg/s over 1 s feeds"),
    ("grains.feed={rate=1.0,region={lower=[0,0,0.1],upper=[0.9,0.3,0.4]}}", "grains.feed.region: x range"),
])
def test_bad_feeds_are_refused_in_one_line(override, needle):
    with pytest.raises(CaseError) as err:
        check_feed(loads_case(BOX, source="feed_box.toml", overrides=[override]))
    message = str(err.value)
    assert "feed_box.toml" in message and needle in message and "\n" not in message


RECIRCULATE = ["grains.feed={recirculate=true, velocity=[1.0, 0.0, 0.0]}", "grains.count=8",
               "domain.gravity=[5.0, 0.0, -8.5]", "grains.initial_velocity=[2.0, 0.0, 0.0]"]


def _gaps(model, b):
    """Smallest gap (m) between body b's spheres and every other live sphere (moving and fixed bed)."""
    s = model.n_spheres
    body = np.asarray(model.sphere_body)
    centres = np.concatenate([np.asarray(model.sphere_position), np.asarray(model.fixed_position)])
    radii = np.concatenate([np.asarray(model.sphere_radius), np.asarray(model.fixed_radius)])
    owner = np.concatenate([body, np.full(len(radii) - s, -1)])
    live = np.concatenate([np.asarray(model.active)[body], np.ones(len(radii) - s, dtype=bool)])
    mine, others = owner == b, live & (owner != b)
    return float((np.linalg.norm(centres[mine][:, None] - centres[others][None], axis=2)
                  - radii[mine][:, None] - radii[others][None]).min())


def test_recirculated_grains_come_back_without_overlap_and_the_box_keeps_its_count():
    """grains.feed.recirculate on a tilted DEM box with an outflow: every grain that left is back in the
    box after the next call's re-entry (the count in the box is conserved), keeps its class and shape, and
    touches nothing where it enters; every exit is logged."""
    case = loads_case(BOX, source="feed_box.toml", overrides=RECIRCULATE)
    model = DemModel.from_case(case)
    dt = model.case_time_step(case)
    n = model.n_bodies
    lower, upper = np.asarray(case.domain.lower), np.asarray(case.domain.upper)
    classes = np.asarray(model.class_index).copy()
    exits = 0
    for _ in range(120):
        out = np.flatnonzero(~np.asarray(model.active))
        exits += len(out)
        assert model.recirculate(model.time) == len(out)
        assert np.all(np.asarray(model.active)) and model.waiting() == 0
        pos = np.asarray(model.position)
        assert np.all((pos >= lower) & (pos <= upper))  # all n bodies in the box
        for b in out:
            assert _gaps(model, b) >= 0.0
            np.testing.assert_allclose(model.velocity[b], model.feed.velocity)
        model._step(dt, 40)  # the kernel alone: the re-entries are the ones checked above
    np.testing.assert_array_equal(model.class_index, classes)
    bodies, times, where = model.exit_events()
    exits += model.waiting()
    print(f"{n} bodies, {exits} exits, {model.reentries} re-entries in {model.time:.2f} s")
    assert len(bodies) == exits > n  # some grain left twice
    assert np.all(np.diff(times) >= 0.0) and np.all(where[:, 0] > upper[0])
    assert model.reentries == exits - model.waiting()


def test_recirculating_run_logs_every_pass_and_the_bedload_counts_them(tmp_path):
    """A DEM-only run: results.h5 /exits holds every exit; the outlet bedload counts each pass (not
    each body once), and the grains in the box plus those waiting past the outlet stay n."""
    from coupler.analysis import Window, bedload, open_run

    case = loads_case(BOX, source="feed_box.toml", overrides=[*RECIRCULATE, "time.end=0.8"])
    run_case(case, tmp_path / "run")
    with open_run(tmp_path / "run") as run:
        body, when, where = run.exits
        pos = run.body("position")
        upper = np.asarray(case.domain.upper)
        n = run.n_bodies
        inside = run.inside(np.arange(len(run.time)))
        waiting = pos[:, :, 0] > upper[0]
        assert np.all(inside.sum(axis=1) + waiting.sum(axis=1) == n)
        assert len(body) > n  # some grain left twice
        load = bedload.bedload_of_run(run, Window(0.0, 0.8))
        vol = np.pi * run.body("diameter") ** 3 / 6.0
        expected = vol[body].sum() / (0.8 * (upper[1] - case.domain.lower[1]))
        assert int(load.outlet_count.sum()) == len(body)
        assert load.outlet_total == pytest.approx(expected, rel=1e-12)
        print(f"{len(body)} exits of {n} bodies, outlet q_s {load.outlet_total:.4g} m2/s, "
              f"mid-section {load.section_total:.4g} m2/s")
