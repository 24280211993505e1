"""Each chapter-6 analysis against a constructed run with a known answer (written through ResultsWriter)."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.analysis import (
    Window,
    bed_stress,
    bedload,
    clusters,
    force_chains,
    open_run,
    orientation,
    surface_size,
    trajectories,
)
from coupler.analysis import velocity_profile as vp
from tests.unit.analysis_runs import write_run


def _quat_z(angle_deg):
    a = np.radians(angle_deg) / 2
    return np.stack([np.cos(a), np.zeros_like(a), np.zeros_like(a), np.sin(a)], axis=-1)


def _quat_x(angle_deg):
    a = np.radians(angle_deg) / 2
    return np.stack([np.cos(a), np.sin(a), np.zeros_like(a), np.zeros_like(a)], axis=-1)


# --------------------------------------------------------------------------- bedload


def test_grains_leaving_at_a_known_rate_give_that_bedload_per_class(tmp_path):
    # 10 D40 and 4 D90 grains leave through the outlet (x = 1 m) at known times in [0, 1] s; two more
    # D40 grains leave through the open top (x < 1 m) and must not count; one leaves after the window.
    n40, n90 = 10, 4
    d = np.array([0.04] * (n40 + 2) + [0.09] * n90 + [0.04])
    cls = np.array([0] * (n40 + 2) + [1] * n90 + [0])
    n = len(d)
    exit_t = np.concatenate([np.linspace(0.06, 0.96, n40), [0.5, 0.6], np.linspace(0.1, 0.9, n90), [1.5]])
    times = np.linspace(0.0, 2.0, 41)
    pos = np.zeros((len(times), n, 3))
    pos[:, :, 1:] = 0.15
    pos[:, :, 0] = 0.5
    pos[-1, :, 0] = 1.02  # last state beyond the outlet
    pos[-1, n40 : n40 + 2, 0] = 0.7  # the two that left through the top
    run = write_run(
        tmp_path / "run",
        times=times,
        diameter=d,
        class_index=cls,
        class_names=["D40", "D90"],
        series={"position": pos},
        exit_time=exit_t,
    )
    with open_run(run) as r:
        res = bedload.bedload_of_run(r, Window(0.0, 1.0), bin_width=0.25)
    width = 0.3
    v40, v90 = np.pi * 0.04**3 / 6, np.pi * 0.09**3 / 6
    assert res.outlet_count.tolist() == [n40, n90]
    np.testing.assert_allclose(res.outlet_rate, [n40 * v40 / width, n90 * v90 / width], rtol=1e-12, atol=0)
    # per bin of 0.25 s: D40 exits at 0.06 + 0.1 k -> 2, 3, 2, 3 grains per bin (bins [0,.25), [.25,.5), ...)
    np.testing.assert_allclose(res.outlet_series[:, 0], np.array([2, 3, 2, 3]) * v40 / (0.25 * width), rtol=1e-12)
    assert res.mean_diameter == pytest.approx(
        (n40 * v40 * 0.04 + n90 * v90 * 0.09 + 3 * v40 * 0.04) / (n40 * v40 + n90 * v90 + 3 * v40), rel=1e-12
    )


def test_cross_section_counts_net_crossings(tmp_path):
    # three grains move at 1 m/s through x = 0.5; one crosses back upstream later (net zero for it)
    times = np.linspace(0.0, 1.0, 101)
    x0 = np.array([0.1, 0.2, 0.3])
    pos = np.zeros((len(times), 3, 3))
    pos[:, :, 0] = x0 + times[:, None] * 1.0 * np.array([0.6, 0.6, 0.6])
    back = times > 0.8
    pos[back, 2, 0] = 0.4  # grain 2 went over x = 0.5 at t = 1/3 and jumps back at t = 0.81
    run = write_run(
        tmp_path / "run",
        times=times,
        diameter=[0.05] * 3,
        class_index=[0, 0, 0],
        class_names=["D50"],
        series={"position": pos},
    )
    with open_run(run) as r:
        res = bedload.bedload_of_run(r, section_x=0.5)
    v = np.pi * 0.05**3 / 6
    # grains 0 (t = 0.667) and 1 (t = 0.5) cross once downstream, grain 2 twice (net 0): 2 V over 1 s and 0.3 m
    assert res.section_rate[0] == pytest.approx(2 * v / 0.3, rel=1e-12)


def test_periodic_flume_counts_every_lap_and_the_flume_mean_flux(tmp_path):
    # one D50 grain at 1.3 m/s in a periodic flume of 1 m for 3 s (x unwrapped): it passes x = 0.5
    # (and its images 1.5, 2.5, 3.5) at t = 0.3, 1.077, 1.846, 2.615 s; a second grain stands still
    times = np.linspace(0.0, 3.0, 301)
    pos = np.zeros((len(times), 2, 3))
    pos[:, :, 1:] = 0.15
    pos[:, 0, 0] = 0.11 + 1.3 * times
    pos[:, 1, 0] = 0.7
    vel = np.zeros_like(pos)
    vel[:, 0, 0] = 1.3
    run = write_run(
        tmp_path / "run",
        times=times,
        diameter=[0.05, 0.05],
        class_index=[0, 0],
        class_names=["D50"],
        series={"position": pos, "velocity": vel},
        periodic_x=True,
    )
    with open_run(run) as r:
        assert r.x_period == pytest.approx(1.0)
        res = bedload.bedload_of_run(r, section_x=0.5, bin_width=1.0)
    v = np.pi * 0.05**3 / 6
    assert res.section_rate[0] == pytest.approx(4 * v / (3.0 * 0.3), rel=1e-12)
    np.testing.assert_allclose(res.section_series[:, 0], np.array([1, 2, 1]) * v / (1.0 * 0.3), rtol=1e-12)
    assert res.flume_rate[0] == pytest.approx(v * 1.3 / (1.0 * 0.3), rel=1e-12)


def test_transport_curves():
    assert bedload.wong_parker(0.1) == pytest.approx(3.97 * 0.0505**1.5, rel=1e-14)
    assert bedload.meyer_peter_muller(0.1) == pytest.approx(8.0 * 0.053**1.5, rel=1e-14)
    assert bedload.wong_parker(0.04) == 0.0
    assert bedload.shields_number(10.0, 2650.0, 1000.0, 9.81, 0.05) == pytest.approx(10 / (1650 * 9.81 * 0.05))


# --------------------------------------------------------------------------- orientation


def test_orientations_from_a_known_distribution_come_back_as_its_histogram(tmp_path):
    rng = np.random.default_rng(4)
    n = 400
    start_angles = rng.uniform(0.0, 90.0, n)  # long axis to x at the start (rotation about z)
    stop_angles = rng.uniform(0.0, 90.0, n) ** 2 / 90.0  # short axis to z at the stop (rotation about x), skewed
    times = np.arange(5) * 0.1
    speed = np.array([0.0, 0.5, 0.6, 0.1, 0.0])  # starts at frame 1, stops at frame 3
    vel = np.zeros((5, n, 3))
    vel[:, :, 0] = speed[:, None]
    quat = np.zeros((5, n, 4))
    quat[:, :, 0] = 1.0
    quat[1] = _quat_z(start_angles)
    quat[3] = _quat_x(stop_angles)
    run = write_run(
        tmp_path / "run",
        times=times,
        diameter=[0.05] * n,
        class_index=[0] * n,
        class_names=["D50"],
        series={"quaternion": quat, "velocity": vel},
    )
    with open_run(run) as r:
        res = orientation.orientation_of_run(r)
    edges = orientation.ANGLE_EDGES
    assert res.histogram("start", "long").tolist() == np.histogram(start_angles, edges)[0].tolist()
    assert res.histogram("stop", "short").tolist() == np.histogram(stop_angles, edges)[0].tolist()
    # the other axis stays aligned: short axis vertical at the start, long axis along x at the stop
    assert np.max(res.short_angle["start"]) < 1e-5
    assert np.max(res.long_angle["stop"]) < 1e-5
    np.testing.assert_allclose(res.long_angle["start"], start_angles, atol=1e-9)


def test_axis_angles_fold_to_lines():
    # 120 deg about z is the same line as 60 deg from x; a flipped short axis (180 deg about x) is vertical
    la, sa = orientation.axis_angles(np.array([_quat_z(120.0), _quat_x(180.0)]))
    np.testing.assert_allclose(la, [60.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(sa, [0.0, 0.0], atol=1e-6)


# --------------------------------------------------------------------------- contact network


def _network():
    """Six grains; pair forces 10, 10, 1, 1, 12 (mean 6.8) and a wall contact of 100 N."""
    pos = np.array([[0.0, 0, 0.1], [0.1, 0, 0.1], [0.2, 0, 0.2], [0.3, 0, 0.2], [0.4, 0, 0.2], [0.5, 0, 0.3]])
    diam = np.array([0.09, 0.09, 0.09, 0.04, 0.12, 0.12])
    pair = np.array([[0, 1], [1, 0], [1, 2], [3, 2], [3, 4], [4, 5], [0, -1]])
    force = np.array([[5.0, 0, 0], [-5.0, 0, 0], [0, 10.0, 0], [1.0, 0, 0], [0, 0, 1.0], [12.0, 0, 0], [0, 0, 100]])
    return pos, diam, pair, force


def test_known_contact_network_gives_its_chains():
    pos, diam, pair, force = _network()
    res = force_chains.force_chains(len(pos), pos, pair, force)
    assert res.pairs.tolist() == [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]]
    np.testing.assert_allclose(res.magnitude, [10.0, 10.0, 1.0, 1.0, 12.0], rtol=1e-14)  # (0,1) summed, (3,2) flipped
    assert res.mean_force == pytest.approx(6.8)
    assert res.pairs[res.chain].tolist() == [[0, 1], [1, 2], [4, 5]]
    assert sorted(g.tolist() for g in res.groups) == [[0, 1, 2], [4, 5]]
    np.testing.assert_allclose(res.link_angle, [0.0, 45.0, 45.0], atol=1e-9)


def test_known_contact_network_gives_its_clusters(tmp_path):
    pos, diam, pair, force = _network()
    # frame 0: the network; frame 1: only the (4, 5) pair
    run = write_run(
        tmp_path / "run",
        times=[0.0, 0.1],
        diameter=diam,
        class_index=[1, 1, 1, 0, 2, 2],
        class_names=["D40", "D90", "D120"],
        series={"position": np.stack([pos, pos])},
        contacts=[(pair, force, np.zeros((len(pair), 3))), (pair[5:6], force[5:6], np.zeros((1, 3)))],
    )
    with open_run(run) as r:
        res = clusters.clusters_of_run(r)
        chains = force_chains.force_chains_of_run(r, 0)
    assert res.count.tolist() == [2, 1]
    assert res.largest.tolist() == [3, 2]
    assert res.share_in_clusters.tolist() == [1.0, 0.4]
    np.testing.assert_allclose(sorted(res.centres[0][:, 0].tolist()), [0.1, 0.45], atol=1e-12)
    assert int(chains.chain.sum()) == 3


# --------------------------------------------------------------------------- Eq. (6.1)


def _fluid_grid(nx=12, ny=6, nz=10, h=0.01):
    x = h * (np.arange(nx) + 0.5)
    y = h * (np.arange(ny) + 0.5)
    z = h * (np.arange(nz) + 0.5)
    return x, y, z


def test_uniform_force_density_gives_the_eq_6_1_stress_exactly(tmp_path):
    x, y, z = _fluid_grid()
    shape = (len(x), len(y), len(z))
    gradient = 250.0  # Pa/m: P = P0 - G x
    curvature = 3.0  # 1/(m s): u = c z^2, so d/dz (nu du/dz) = 2 c nu uniformly
    nu_t = 2.0e-3
    pressure = np.broadcast_to(1000.0 - gradient * x[:, None, None], shape).copy()
    vel = np.zeros((*shape, 3))
    vel[..., 0] = curvature * z[None, None, :] ** 2
    alpha = np.zeros(shape)
    alpha[:, :, :4] = 0.5
    alpha[:, :, 4] = 0.25
    fluid = {
        "pressure": pressure[None],
        "velocity": vel[None],
        "solid_fraction": alpha[None],
        "alpha_water": np.ones((1, *shape)),
        "nu_t": np.full((1, *shape), nu_t),
    }
    run = write_run(
        tmp_path / "run",
        times=[0.0],
        diameter=[0.05],
        class_index=[0],
        class_names=["D50"],
        series={"position": np.array([[[0.06, 0.03, 0.02]]])},
        fluid=fluid,
        coords=(x, y, z),
        upper=(0.12, 0.06, 0.1),
    )
    with open_run(run) as r:
        res = bed_stress.bed_stress_of_run(r)
        rho_w, nu = r.water
    rho = alpha[0, 0] * 2650.0 + (1 - alpha[0, 0]) * rho_w  # mixture density per z level
    expected = np.sum(alpha[0, 0] * (gradient + rho * (nu + nu_t) * 2 * curvature)) * 0.01
    # velocity and nu_t are stored as float32 (nu_t = 2e-3 is 5e-8 off): 1e-7 relative
    np.testing.assert_allclose(res.tau, expected, rtol=1e-7, atol=0)
    assert res.has_nu_t
    # the pressure part alone (float64 storage, linear in x: central and one-sided differences exact)
    fx = bed_stress.force_density_x(x, y, z, pressure, np.zeros((*shape, 3)), np.ones(shape), np.ones(shape))
    tau_p = bed_stress.bed_stress_profile(y, z, alpha, fx)
    np.testing.assert_allclose(tau_p, gradient * np.sum(alpha[0, 0]) * 0.01, rtol=1e-12, atol=0)


def test_eq_6_1_strip_limits_y(tmp_path):
    x, y, z = _fluid_grid()
    f = np.ones((len(x), len(y), len(z)))
    alpha = np.zeros_like(f)
    alpha[:, :3, :2] = 1.0  # only the first three y cells hold solid
    tau_all = bed_stress.bed_stress_profile(y, z, alpha, f)
    tau_strip = bed_stress.bed_stress_profile(y, z, alpha, f, y_range=(0.0, 0.03))
    np.testing.assert_allclose(tau_all, 0.02 * 3 / 6, rtol=1e-14)
    np.testing.assert_allclose(tau_strip, 0.02, rtol=1e-14)


# --------------------------------------------------------------------------- surface size


def test_surface_size_is_the_area_weighted_diameter_seen_from_above(tmp_path):
    # three grains side by side on the floor (no overlap in plan) and a small one hidden under the large one
    d = np.array([0.04, 0.08, 0.12, 0.02])
    pos = np.array([[0.1, 0.15, 0.02], [0.3, 0.15, 0.04], [0.6, 0.15, 0.06], [0.6, 0.15, 0.01]])
    run = write_run(
        tmp_path / "run",
        times=[0.0],
        diameter=d,
        class_index=[0, 1, 2, 3],
        class_names=["D40", "D80", "D120", "D20"],
        series={"position": pos[None]},
    )
    with open_run(run) as r:
        raster = surface_size.raster_of_run(r, 0, pixel=0.0005)
    seen = d[:3]
    expected = np.sum(seen * seen**2) / np.sum(seen**2)
    assert raster.mean_size() == pytest.approx(expected, rel=0.01)  # pixel / R <= 0.025 area error
    assert not np.any(raster.body == 3)  # hidden
    assert raster.height.max() == pytest.approx(0.12, abs=1e-3)
    size, _bed, _cover = surface_size.surface_size_profile(raster, np.array([0.0, 0.2, 0.45, 1.0]))
    np.testing.assert_allclose(size, [0.04, 0.08, 0.12], rtol=1e-12)


# --------------------------------------------------------------------------- trajectories


def test_trajectories_keep_the_moving_frames_by_class(tmp_path):
    times = np.arange(8) * 0.1
    vel = np.zeros((8, 2, 3))
    vel[2:6, 0, 0] = 0.5  # grain 0 moves in frames 2-5
    vel[:, 1, 0] = 0.2  # grain 1 never exceeds 0.3 m/s
    pos = np.zeros((8, 2, 3))
    pos[:, 0, 0] = np.cumsum(vel[:, 0, 0]) * 0.1
    pos[:, :, 2] = [0.05, 0.1]
    run = write_run(
        tmp_path / "run",
        times=times,
        diameter=[0.04, 0.09],
        class_index=[0, 1],
        class_names=["D40", "D90"],
        series={"position": pos, "velocity": vel},
    )
    with open_run(run) as r:
        res = trajectories.trajectories_of_run(r)
        floor = r.floor
    assert len(res.segments) == 1 and res.segments[0][0] == 0 and len(res.segments[0][2]) == 4
    assert res.moving_count.tolist() == [1, 0]
    assert res.mean_height[0] == pytest.approx(0.05 - floor)
    assert np.isnan(res.mean_height[1])


# --------------------------------------------------------------------------- velocity profile


def test_log_law_field_gives_back_kappa_and_ks(tmp_path):
    kappa, k_s, d0, u_star = 0.41, 0.03, 0.012, 0.08
    h = 0.004
    x = h * (np.arange(6) + 0.5)
    y = h * (np.arange(4) + 0.5)
    z = h * (np.arange(75) + 0.5)
    shape = (len(x), len(y), len(z))
    u = np.where(z > d0 + 1e-3, vp.log_law(np.maximum(z, d0 + 1e-3), u_star, k_s, d0, kappa), 0.0)
    vel = np.zeros((*shape, 3))
    vel[..., 0] = u
    water = np.broadcast_to((z < 0.25).astype(float), shape)
    fluid = {"velocity": vel[None], "alpha_water": water[None], "solid_fraction": np.zeros((1, *shape))}
    run = write_run(
        tmp_path / "run",
        times=[0.0],
        diameter=[0.03],
        class_index=[0],
        class_names=["D30"],
        series={"position": np.array([[[0.01, 0.01, 0.01]]])},
        fluid=fluid,
        coords=(x, y, z),
        upper=(0.024, 0.016, 0.3),
    )
    with open_run(run) as r:
        res = vp.velocity_profile_of_run(r, u_star=u_star, surface_size=k_s, bed=0.02)
    assert res.free is not None and res.free.points >= 10
    assert res.free.kappa == pytest.approx(kappa, rel=0.02)
    assert res.free.k_s == pytest.approx(k_s, rel=0.02)
    assert res.free.d == pytest.approx(d0, abs=0.02 * d0)
    assert res.law.rms_relative_error < 1e-3  # kappa 0.41 and k_s = D_s are the truth here
    # a wrong roughness shows as a log-layer error
    with open_run(run) as r:
        wrong = vp.velocity_profile_of_run(r, u_star=u_star, surface_size=3 * k_s, bed=0.02)
    assert wrong.law.rms_relative_error > 0.02


def test_periodic_flume_links_and_clusters_use_the_nearest_image(tmp_path):
    # two D90 grains in contact across the ends of a 1 m periodic flume; the second has lapped once
    # (1.95 is 0.95 folded: 0.07 m behind and 0.07 m above); a D40 grain touches grain 0 lightly
    pos = np.array([[[0.02, 0.15, 0.10], [1.95, 0.15, 0.10 + 0.07], [0.08, 0.15, 0.08]]])
    pair = np.array([[0, 1], [0, 1], [2, 0]])
    force = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    run = write_run(
        tmp_path / "run",
        times=[0.0],
        diameter=[0.09, 0.09, 0.04],
        class_index=[0, 0, 1],
        class_names=["D90", "D40"],
        series={"position": pos},
        contacts=[(pair, force, np.zeros((3, 3)))],
        periodic_x=True,
    )
    with open_run(run) as r:
        chains = force_chains.force_chains_of_run(r, 0)
        groups = clusters.clusters_of_run(r)
    # link vector: (0.95 - 1.02, 0, 0.07) -> 45 deg to the bed, not the 1.93 m of the unwrapped positions
    np.testing.assert_allclose(chains.link_angle, [45.0], atol=1e-9)
    assert groups.count.tolist() == [1]
    np.testing.assert_allclose(groups.centres[0][0], [0.985, 0.15, 0.135], atol=1e-12)


def test_water_surface_from_alpha_and_from_a_hydrostatic_pressure():
    z = 0.01 * (np.arange(30) + 0.5)
    h = 0.2137
    p = np.clip(998.2 * 9.81 * (h - z), 0.0, None)[None, None, :] * np.ones((3, 2, 1))
    np.testing.assert_allclose(bed_stress.hydrostatic_surface(z, p, 998.2, 9.81), h, rtol=1e-12)
    alpha = np.clip((h - (z - 0.005)) / 0.01, 0.0, 1.0)[None, None, :] * np.ones((3, 2, 1))
    np.testing.assert_allclose(bed_stress.water_surface(z, alpha, 0.0), h, rtol=1e-12)
    # a pressure spike cannot put the surface above the box
    p[0, 0, -1] = 1e7
    assert bed_stress.hydrostatic_surface(z, p, 998.2, 9.81).max() <= 0.30 + 1e-12
