"""A picture of a run: the grains coloured by speed and the water surface, from a fixed camera.

``python -m coupler.render RUN_DIR [--frame N] [--out PNG]`` renders a frame of ``results.h5``
offscreen with pyvista (VTK): every sphere of every grain (the clumps rebuilt from the run's own
case, posed by the frame's centre and quaternion, A.3.193-A.3.194) coloured by its grain's speed,
the fixed bed in grey, and the water surface (the ``alpha_water = 1/2`` contour of the frame's fluid
snapshot) translucent blue. The camera looks at the flume from downstream, above the side wall, so
pictures of different frames and runs line up. It also prints the bedload of the run: grains that
left through the outlet, their mass and the mean transport rate.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["bedload_counts", "flow_over_bed", "main", "render_frame"]

FloatArray = npt.NDArray[np.float64]


def _rotation(q: FloatArray) -> FloatArray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def bedload_counts(run_dir: str | Path) -> dict[str, Any]:
    """The bedload of a run.

    Grains that left through the outlet (``x`` beyond the domain's end): count, mass (kg), rate
    (kg/s), q_s (m2/s); grains moving along the bed (speed above the thesis's 0.3 m/s, while inside):
    in the last frame and the mean over the frames; the net grain volume per unit width and time
    through the mid-length section (frame-to-frame crossings of the centres, downstream positive).
    """
    from coupler.analysis.run import MOVING_SPEED
    from coupler.case import loads_case
    from coupler.results import ResultsReader

    with ResultsReader(Path(run_dir) / "results.h5") as r:
        case = loads_case(str(r.attrs["case_toml"]))
        if not r.has_bodies or r.n_frames == 0:
            return {"exited": 0, "mass_kg": 0.0, "rate_kg_per_s": 0.0, "time_s": 0.0, "q_s_m2_per_s": 0.0,
                    "moving_last": 0, "moving_mean": 0.0, "grains": 0, "section_x": 0.0,
                    "section_q_s_m2_per_s": 0.0}
        exit_time = r.bodies("exit_time")
        pos = r.bodies("position")
        vel = r.bodies("velocity")
        mass = r.bodies("mass")
        r_class = r.bodies("class")
        t = r.time
    out = np.isfinite(exit_time)
    downstream = np.zeros_like(out)
    if out.any():
        frame = np.minimum(np.searchsorted(t, exit_time[out]), len(t) - 1)
        downstream[np.flatnonzero(out)] = pos[frame, np.flatnonzero(out), 0] >= case.domain.upper[0] - 1e-9
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    mass_out = float(mass[downstream].sum())
    from coupler.grains import grain_templates

    templates = grain_templates(case)
    cls = np.asarray(r_class, dtype=np.int64)
    volume = np.array([templates[int(c)].grain.volume for c in cls])
    volume_out = float(volume[downstream].sum())
    width = float(case.domain.upper[1] - case.domain.lower[1])
    # bedload along the bed: grains faster than the thesis's 0.3 m/s (frames where they are inside)
    # and the net grain volume through the mid-length section (crossings, downstream positive)
    inside = ~(np.isfinite(exit_time)[None, :] & (exit_time[None, :] <= t[:, None]))
    speed = np.linalg.norm(vel, axis=2)
    moving = np.sum((speed > MOVING_SPEED) & inside, axis=1)
    section_x = 0.5 * (case.domain.lower[0] + case.domain.upper[0])
    side = pos[:, :, 0] >= section_x
    crossings = side[1:].astype(np.int64) - side[:-1].astype(np.int64)
    net = float(np.sum(crossings * volume[None, :])) if len(t) > 1 else 0.0
    return {"exited": int(downstream.sum()), "mass_kg": mass_out,
            "rate_kg_per_s": mass_out / span if span > 0 else 0.0, "time_s": span,
            "q_s_m2_per_s": volume_out / span / width if span > 0 else 0.0,
            "moving_last": int(moving[-1]), "moving_mean": float(moving.mean()), "grains": int(len(cls)),
            "section_x": section_x, "section_q_s_m2_per_s": net / span / width if span > 0 else 0.0}


def flow_over_bed(run_dir: str | Path, snapshot: int = -1) -> dict[str, float] | None:
    """Froude number of the last fluid snapshot over the grains (:mod:`coupler.analysis.froude`).

    Columns count as over the bed where the bed top lies above the fixed rough base; returns the
    minimum and mean Froude number and depth there, or None without a free-surface snapshot.
    """
    from coupler.analysis.froude import froude_profile
    from coupler.case import loads_case
    from coupler.results import ResultsReader

    with ResultsReader(Path(run_dir) / "results.h5") as r:
        case = loads_case(str(r.attrs["case_toml"]))
        if not {"alpha_water", "velocity"} <= set(r.fluid_fields) or len(r.fluid_time) == 0:
            return None
        k = snapshot if snapshot >= 0 else len(r.fluid_time) + snapshot
        x, _, z = r.fluid_coordinates
        solid = r.fluid("solid_fraction", k) if "solid_fraction" in r.fluid_fields else None
        g = np.asarray(case.domain.gravity, dtype=np.float64)
        p = froude_profile(x, z, r.fluid("alpha_water", k), r.fluid("velocity", k), solid,
                           z_lower=case.domain.lower[2], g_normal=float(-g[2]))
        t = float(r.fluid_time[k])
    base = case.domain.lower[2]
    if case.bed is not None and case.bed.type == "grains":
        base += case.bed.grain_diameter * case.bed.layers
    over = p.bed > base + 0.5 * float(z[1] - z[0])
    if not over.any():
        over = np.ones_like(over)
    return {"time_s": t, "froude_min": float(p.froude[over].min()), "froude_mean": float(p.froude[over].mean()),
            "depth_mean_m": float(p.h[over].mean()), "surface_max_m": float(p.eta.max()),
            "froude_inlet": float(p.froude[0])}


def render_frame(run_dir: str | Path, png: str | Path | None = None, frame: int = -1,
                 size: tuple[int, int] = (1200, 600)) -> Path:
    """Render ``frame`` of a run to a PNG (default ``RUN_DIR/picture.png``); returns its path."""
    import pyvista as pv

    from coupler.case import loads_case
    from coupler.grains import grain_templates
    from coupler.placement import fixed_bed_spheres
    from coupler.results import ResultsReader

    run = Path(run_dir)
    png = run / "picture.png" if png is None else Path(png)
    pv.OFF_SCREEN = True
    with ResultsReader(run / "results.h5") as r:
        case = loads_case(str(r.attrs["case_toml"]))
        k = frame if frame >= 0 else r.n_frames + frame
        t = float(r.time[k])
        pos = r.bodies("position")[k] if r.has_bodies else np.zeros((0, 3))
        quat = r.bodies("quaternion")[k] if r.has_bodies else np.zeros((0, 4))
        vel = r.bodies("velocity")[k] if r.has_bodies else np.zeros((0, 3))
        cls = r.bodies("class") if r.has_bodies else np.zeros(0, np.int64)
        exit_time = r.bodies("exit_time") if r.has_bodies else np.zeros(0)
        recirculated = r.has_exits
        surface = None
        if "alpha_water" in r.fluid_fields:
            fluid_t = r.fluid_time
            j = int(np.argmin(np.abs(fluid_t - t)))
            alpha = np.asarray(r.fluid("alpha_water", j), dtype=np.float64)
            x, y, z = r.fluid_coordinates
            surface = (x, y, z, alpha)
    templates = grain_templates(case)
    inside = ~(np.isfinite(exit_time) & (exit_time <= t))
    if recirculated:  # grains.feed.recirculate: a grain that left comes back, in the box is where it is
        inside = np.all((pos >= np.asarray(case.domain.lower)) & (pos <= np.asarray(case.domain.upper)), axis=1)
    inside &= pos[:, 0] >= case.domain.lower[0]  # fed grains wait upstream of the box (grains.feed)
    centres, radii, speed = [], [], []
    for b in np.flatnonzero(inside):
        spheres = templates[int(cls[b])].grain.spheres_body
        centres.append(pos[b] + spheres.centres @ _rotation(quat[b]).T)
        radii.append(spheres.radii)
        speed.append(np.full(len(spheres.radii), float(np.linalg.norm(vel[b]))))
    plotter = pv.Plotter(off_screen=True, window_size=size)
    plotter.set_background("white")
    lo, hi = np.asarray(case.domain.lower), np.asarray(case.domain.upper)
    if centres:
        cloud = pv.PolyData(np.concatenate(centres))
        cloud["radius"] = np.concatenate(radii)
        cloud["speed (m/s)"] = np.concatenate(speed)
        glyphs = cloud.glyph(scale="radius", geom=pv.Sphere(radius=1.0, theta_resolution=16, phi_resolution=12),
                             orient=False)
        plotter.add_mesh(glyphs, scalars="speed (m/s)", cmap="viridis", clim=(0.0, max(0.5, float(max(
            np.concatenate(speed))))), smooth_shading=True, scalar_bar_args={"title": "grain speed (m/s)"})
    if case.bed is not None and case.bed.type == "grains":
        bed_c, bed_r = fixed_bed_spheres(case)
        if len(bed_r):
            bed = pv.PolyData(np.asarray(bed_c))
            bed["radius"] = np.asarray(bed_r)
            plotter.add_mesh(bed.glyph(scale="radius", geom=pv.Sphere(radius=1.0, theta_resolution=8,
                                                                      phi_resolution=6), orient=False),
                             color="lightgrey")
    if surface is not None:
        x, y, z, alpha = surface
        grid = pv.RectilinearGrid(x, y, z)
        grid.point_data["alpha_water"] = alpha.ravel(order="F")
        iso = grid.contour([0.5], scalars="alpha_water")
        if iso.n_points:
            plotter.add_mesh(iso, color="#3b7dd8", opacity=0.35, smooth_shading=True)
    plotter.add_mesh(pv.Box(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])), style="wireframe", color="black")
    length = float(np.max(hi - lo))
    centre = 0.5 * (lo + hi)
    plotter.camera_position = [
        (hi[0] + 0.35 * length, lo[1] - 0.9 * length, hi[2] + 0.45 * length),
        (centre[0], centre[1], lo[2] + 0.25 * (hi[2] - lo[2])),
        (0.0, 0.0, 1.0),
    ]
    plotter.add_text(f"{case.name}  t = {t:.3f} s", font_size=12, color="black")
    png.parent.mkdir(parents=True, exist_ok=True)
    plotter.screenshot(str(png))
    plotter.close()
    return png


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m coupler.render", description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--frame", type=int, default=-1)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    png = render_frame(args.run_dir, args.out, args.frame)
    counts = bedload_counts(args.run_dir)
    rate = counts["rate_kg_per_s"]
    print(f"picture:    {png}")
    print(f"results:    {args.run_dir / 'results.h5'}")
    print(f"ParaView:   {args.run_dir / 'vtk'}/*.pvd (grains: Glyph -> Sphere, scale by radius)")
    print(f"bedload:    {counts['exited']} grains left through the outlet in {counts['time_s']:.3g} s: "
          f"{counts['mass_kg']:.3g} kg, {rate:.3g} kg/s, q_s = {counts['q_s_m2_per_s'] * 1e4:.3g} cm2/s "
          "(grain volume per unit width)")
    flow = flow_over_bed(args.run_dir)
    if flow is not None:
        print(f"flow:       Froude {flow['froude_inlet']:.2f} at the inlet; over the bed at t = {flow['time_s']:.3g} s "
              f"mean {flow['froude_mean']:.2f}, min {flow['froude_min']:.2f} (mean depth {flow['depth_mean_m']:.3f} m, "
              f"highest surface {flow['surface_max_m']:.3f} m)")
    print(f"moving:     {counts['moving_last']} of {counts['grains']} grains faster than 0.3 m/s in the last frame "
          f"({counts['moving_mean']:.3g} on average over the frames); net bedload through x = "
          f"{counts['section_x']:.3g} m: q_s = {counts['section_q_s_m2_per_s'] * 1e4:.3g} cm2/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
