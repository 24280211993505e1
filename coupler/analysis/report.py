"""``coupler report RUN_DIR``: the chapter-6 analyses of one run as a self-contained HTML file and ``report.json``.

Every analysis the run supports is included, each with its figure (embedded PNG) and every
number in a table; the analyses it does not support are listed with the reason (for example a
DEM-only run has no fluid snapshots, hence no Eq. (6.1)).
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coupler.analysis import bed_stress, bedload, clusters, force_chains, orientation, surface_size, trajectories
from coupler.analysis import velocity_profile as vprofile
from coupler.analysis.figures import png_bytes, png_data_uri
from coupler.analysis.run import WHOLE_RUN, RunData, Window, open_run

__all__ = ["Report", "build_report", "write_report", "ANALYSES", "depth_slope_stress", "clean_json"]

#: Section order of the report (key, title, thesis figures).
ANALYSES = [
    ("trajectories", "Trajectories of the moving grains by size class", "Figs. 6-25 to 6-39"),
    ("bedload", "Bedload per class and in total", "chapter-6 summary; q* against theta"),
    ("bed_stress", "Fluid force on the grain layer per unit bed area, Eq. (6.1)", "Figs. 6-42, 6-43"),
    ("surface_size", "Surface grain size seen from above", "Figs. 6-42 to 6-44 (lower panels)"),
    ("orientation", "Orientation at the start and the end of motion", "Figs. 6-40, 6-41"),
    ("force_chains", "Force chains", "Figs. 6-45, 6-46"),
    ("clusters", "Clusters of large grains (D >= 90 mm)", "6.3.5, chapter-6 summary"),
    ("velocity_profile", "Near-bed velocity profile and the log law", "chapter-6 summary"),
]


@dataclass
class Report:
    run: str
    window: tuple[float, float]
    numbers: dict = field(default_factory=dict)
    figures: dict[str, list[tuple[str, bytes]]] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {
            "run": self.run,
            "window_s": list(self.window),
            "analyses": self.numbers,
            "skipped": self.skipped,
            "failed": self.failed,
        }


def depth_slope_stress(run: RunData, window: Window, bed_elevation: float) -> tuple[float, dict]:
    """tau = rho g h S (Pa) from the mean depth h and the slope S of the water surface plus the bed tilt.

    S = -dz_s/dx (straight-line fit of the cross-stream and time mean surface over the middle 80 %
    of the flume; zero in a flume periodic in x, whose surface is periodic) + g_x/|g| (a tilted
    gravity is a bed slope).
    """
    x, _y, _z = run.coordinates
    snaps = run.fluid_snapshots(window)
    if len(snaps) == 0:
        snaps = np.array([len(run.fluid_time) - 1])
    surfaces = [bed_stress.surface_of_snapshot(run, int(s)) for s in snaps]
    surf = np.mean([sf.mean(axis=1) for sf, _ in surfaces], axis=0)
    n = len(x)
    sel = slice(int(0.1 * n), max(int(0.1 * n) + 2, int(math.ceil(0.9 * n))))
    slope = -float(np.polyfit(x[sel], surf[sel], 1)[0]) if n >= 2 and run.x_period is None else 0.0
    g = run.gravity
    gnorm = float(np.linalg.norm(g))
    s_total = slope + float(g[0]) / gnorm
    depth = float(np.mean(surf) - bed_elevation)
    tau = run.water[0] * gnorm * depth * s_total
    return tau, {
        "surface_source": surfaces[0][1],
        "depth_m": depth,
        "surface_slope": slope,
        "bed_slope_from_gravity": float(g[0]) / gnorm,
        "tau_Pa": tau,
    }


def _fig(report: Report, key: str, name: str, fig) -> None:
    report.figures.setdefault(key, []).append((name, png_bytes(fig)))


def build_report(run_dir: str | Path, window: Window = WHOLE_RUN) -> Report:
    """Run every supported analysis of a run folder over a time window."""
    with open_run(run_dir) as run:
        return _build(run, window)


def _build(run: RunData, window: Window) -> Report:
    t0, t1 = window.bounds(run.time)
    report = Report(str(run.path), (t0, t1))
    lower, upper = run.domain_bounds
    frames = run.frames(window)
    fluid_ok = run.has_fluid and all(k in run.fluid_fields for k in ("pressure", "velocity", "solid_fraction"))
    results: dict = {}

    def attempt(key: str, reason: str | None, work: Callable[[], None]) -> None:
        if reason:
            report.skipped[key] = reason
            return
        try:
            work()
        except Exception as exc:  # noqa: BLE001 - one failed analysis must not lose the others; reported
            report.failed[key] = f"{type(exc).__name__}: {exc}"

    no_bodies = None if run.has_bodies else "the run has no grains (a fluid-only scene)"
    no_frames = no_bodies or (None if len(frames) else f"no frame in the window {t0:g}-{t1:g} s")

    def do_trajectories() -> None:
        res = trajectories.trajectories_of_run(run, window)
        report.numbers["trajectories"] = res.numbers()
        _fig(report, "trajectories", "plan and side views", trajectories.plot_trajectories(res, lower, upper))

    attempt("trajectories", no_frames, do_trajectories)

    def do_surface() -> None:
        frame = int(frames[-1])
        raster = surface_size.raster_of_run(run, frame)
        edges = np.linspace(lower[0], upper[0], max(2, int(round((upper[0] - lower[0]) / 0.15))) + 1)
        size, bed, cover = surface_size.surface_size_profile(raster, edges)
        results["surface"] = (raster, edges, size, bed)
        report.numbers["surface_size"] = {
            "time_s": raster.time,
            "pixel_m": float(raster.x[1] - raster.x[0]) if len(raster.x) > 1 else None,
            "mean_surface_size_m": raster.mean_size(),
            "covered_fraction": raster.covered_fraction,
            "mean_bed_elevation_m": float(raster.height.mean()),
            "profile": {
                "x_edges_m": edges.tolist(),
                "size_m": [_f(v) for v in size],
                "bed_m": [_f(v) for v in bed],
                "covered_fraction": cover.tolist(),
            },
        }
        _fig(report, "surface_size", "map and profile", surface_size.plot_surface(raster, edges))

    attempt("surface_size", no_frames, do_surface)

    no_fluid = no_bodies or (
        None
        if fluid_ok
        else "no fluid snapshots with pressure, velocity and solid_fraction "
        "(a DEM-only run, or output.fields without them)"
    )

    def do_stress() -> None:
        res = bed_stress.bed_stress_of_run(run, window)
        results["stress"] = res
        nums = res.numbers()
        # the same force from the engine's own per-grain fluid force (its force model), per bed area
        lo_b, hi_b = run.domain_bounds
        area = float((hi_b[0] - lo_b[0]) * (hi_b[1] - lo_b[1]))
        fr = run.frames(window)
        inside = run.inside(fr)
        fx = np.where(inside, run.body("fluid_force")[fr][:, :, 0], 0.0).sum(axis=1)
        vol = np.pi * run.body("diameter") ** 3 / 6.0
        buoyancy_x = -run.water[0] * float(run.gravity[0]) * (inside * vol[None, :]).sum(axis=1)
        nums["tau_from_grain_fluid_forces_Pa"] = float(np.mean(fx) / area) if len(fr) else None
        nums["tau_from_grain_fluid_forces_without_buoyancy_Pa"] = (
            float(np.mean(fx - buoyancy_x) / area) if len(fr) else None
        )
        if not res.has_nu_t:
            nums["note"] = "nu_t not stored (output.fields): the viscous term uses the water's viscosity alone"
        report.numbers["bed_stress"] = nums
        surf = results.get("surface")
        if surf is not None:
            raster, edges, size, bed = surf
            centres = 0.5 * (edges[1:] + edges[:-1])
            bed_x = raster.x
            bed_z = raster.height.mean(axis=1)
            fig = bed_stress.plot_bed_stress(res, bed_x, bed_z, centres, size)
        else:
            fig = bed_stress.plot_bed_stress(res)
        _fig(report, "bed_stress", "profile", fig)

    attempt("bed_stress", no_fluid, do_stress)

    def do_bedload() -> None:
        tau, source = None, ""
        tau_ds = None
        stress = results.get("stress")
        if run.has_fluid and ("alpha_water" in run.fluid_fields or "pressure" in run.fluid_fields):
            surf = results.get("surface")
            bed_z = float(surf[0].height.mean()) if surf else run.floor
            tau_ds, info = depth_slope_stress(run, window, bed_z)
            report.numbers["depth_slope"] = info
        if stress is not None:
            tau, source = stress.mean, "Eq. (6.1) stress"
        elif tau_ds is not None:
            tau, source = tau_ds, "depth-slope product rho g h S"
        res = bedload.bedload_of_run(run, window, tau=tau, tau_source=source)
        nums = res.numbers()
        if tau is None:
            nums["shields_note"] = "no fluid snapshots: theta and q* are not computed"
        if tau_ds is not None and stress is not None:
            # the other estimate beside it: theta and the Wong & Parker ratio from rho g h S
            alt = bedload.bedload_of_run(run, window, tau=tau_ds, tau_source="depth-slope")
            nums["depth_slope_alternative"] = {
                "shields_number": alt.shields,
                "einstein_number": alt.einstein,
                "ratio_to_wong_parker": alt.numbers().get("ratio_to_wong_parker"),
            }
        report.numbers["bedload"] = nums
        _fig(report, "bedload", "transport rate", bedload.plot_bedload(res))
        if res.shields is not None:
            _fig(report, "bedload", "q* against theta", bedload.plot_bedload_dimensionless(res))

    attempt("bedload", no_frames, do_bedload)

    def do_orientation() -> None:
        res = orientation.orientation_of_run(run, window)
        report.numbers["orientation"] = res.numbers()
        _fig(report, "orientation", "histograms", orientation.plot_orientation(res))

    orient_reason = no_frames or (None if len(frames) >= 2 else "fewer than two frames in the window")
    attempt("orientation", orient_reason, do_orientation)

    no_contacts = no_frames or (None if run.has_contacts else "no contacts stored (output.contacts = false)")

    def do_chains() -> None:
        candidates = [int(f) for f in frames]
        best = max(
            candidates, key=lambda f: (len(force_chains.pair_forces(run.contacts(f)[0], run.contacts(f)[1])[0]), f)
        )
        res = force_chains.force_chains_of_run(run, best)
        nums = res.numbers()
        nums["frame_choice"] = "the frame of the window with the most grain pairs in contact (the last of ties)"
        series = []
        for f in candidates:
            pair, force, _ = run.contacts(f)
            r = force_chains.force_chains(
                run.n_bodies, run.body("position")[f], pair, force, float(run.time[f]), period=run.x_period
            )
            series.append((r.time, int(r.chain.sum()), len(r.groups)))
        nums["series"] = {
            "times_s": [s[0] for s in series],
            "chain_links": [s[1] for s in series],
            "chain_groups": [s[2] for s in series],
        }
        report.numbers["force_chains"] = nums
        alive = run.inside(best)
        period = None if run.x_period is None else (float(lower[0]), run.x_period)
        png = force_chains.render_chains(res, run.body("position")[best], run.body("diameter"), alive, period=period)
        report.figures.setdefault("force_chains", []).append(("3-D render (pyvista)", png))

    def chains_reason() -> str | None:
        if no_contacts:
            return no_contacts
        if not any(len(force_chains.pair_forces(run.contacts(int(f))[0], run.contacts(int(f))[1])[0]) for f in frames):
            return "no grain-grain contact in the window"
        return None

    attempt("force_chains", chains_reason(), do_chains)

    def do_clusters() -> None:
        res = clusters.clusters_of_run(run, window)
        report.numbers["clusters"] = res.numbers()
        _fig(report, "clusters", "count and positions", clusters.plot_clusters(res, lower, upper))

    large = no_contacts or (
        None
        if np.sum(run.body("diameter") >= clusters.LARGE_DIAMETER - 1e-9) >= 2
        else "fewer than two grains of D >= 90 mm"
    )
    attempt("clusters", large, do_clusters)

    def do_profile() -> None:
        stress = results["stress"]
        surf = results.get("surface")
        bed_z = float(surf[0].height.mean()) if surf else run.floor
        ds = surf[0].mean_size() if surf else None
        res = vprofile.velocity_profile_of_run(run, window, u_star=stress.friction_velocity, surface_size=ds, bed=bed_z)
        report.numbers["velocity_profile"] = res.numbers()
        _fig(report, "velocity_profile", "profile and log law", vprofile.plot_velocity_profile(res))

    profile_reason = no_fluid or (None if "bed_stress" not in report.failed else "Eq. (6.1) failed, so no u*")
    attempt("velocity_profile", profile_reason, do_profile)
    report.numbers["run"] = {
        "backend": str(run.reader.attrs.get("backend", "")),
        "bodies": run.n_bodies,
        "frames_in_window": int(len(frames)),
        "fluid_snapshots_in_window": int(len(run.fluid_snapshots(window))) if run.has_fluid else 0,
        "summary": {k: v for k, v in run.summary.items() if isinstance(v, int | float | str)},
    }
    return report


def _f(v: float) -> float | None:
    return None if v is None or not np.isfinite(v) else float(v)


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return ", ".join(_fmt(v) for v in value)
    if value is None:
        return "n/a"
    return str(value)


def _rows(prefix: str, value: object) -> list[tuple[str, str]]:
    if isinstance(value, dict):
        rows: list[tuple[str, str]] = []
        for k, v in value.items():
            rows.extend(_rows(f"{prefix}.{k}" if prefix else str(k), v))
        return rows
    if isinstance(value, list) and value and isinstance(value[0], list):
        return [(f"{prefix}[{i}]", _fmt(v)) for i, v in enumerate(value)]
    return [(prefix, _fmt(value))]


def _table(numbers: dict) -> str:
    body = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in _rows("", numbers))
    return f"<table><tr><th>quantity</th><th>value</th></tr>{body}</table>"


STYLE = (
    "body{font-family:sans-serif;max-width:1000px;margin:auto;padding:1em}"
    "table{border-collapse:collapse;font-size:12px;margin:0.5em 0}"
    "td,th{border:1px solid #bbb;padding:2px 6px;text-align:left;vertical-align:top}"
    "td:last-child{max-width:640px;word-break:break-word}img{max-width:100%}"
)


def render_html(report: Report) -> str:
    parts = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>coupler report</title><style>{STYLE}</style>"
        f"</head><body><h1>coupler report: {html.escape(report.run)}</h1>"
        f"<p>window t = {report.window[0]:.6g} to {report.window[1]:.6g} s</p>"
    ]
    for key, title, figs in ANALYSES:
        if key not in report.numbers:
            continue
        parts.append(f"<h2 id='{key}'>{html.escape(title)} <small>({html.escape(figs)})</small></h2>")
        for name, png in report.figures.get(key, []):
            parts.append(
                f"<figure><img alt='{html.escape(key)}: {html.escape(name)}' src='{png_data_uri(png)}'>"
                f"<figcaption>{html.escape(name)}</figcaption></figure>"
            )
        parts.append(_table(report.numbers[key]))
        if key == "bedload" and "depth_slope" in report.numbers:
            parts.append("<h3>depth-slope stress</h3>" + _table(report.numbers["depth_slope"]))
    if report.skipped or report.failed:
        parts.append("<h2 id='skipped'>Not included</h2><table><tr><th>analysis</th><th>why</th></tr>")
        for key, why in {**report.skipped, **{k: "failed: " + v for k, v in report.failed.items()}}.items():
            parts.append(f"<tr><td>{html.escape(key)}</td><td>{html.escape(why)}</td></tr>")
        parts.append("</table>")
    parts.append("<h2 id='run'>Run</h2>" + _table(report.numbers.get("run", {})))
    parts.append("</body></html>")
    return "".join(parts)


def write_report(
    run_dir: str | Path, out: str | Path | None = None, window: Window = WHOLE_RUN
) -> tuple[Path, Path, Report]:
    """Write ``report.html`` (default in the run folder) and ``report.json`` beside it."""
    report = build_report(run_dir, window)
    out_path = Path(out) if out is not None else Path(run_dir) / "report.html"
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(render_html(report), encoding="utf-8")
    json_path = out_path.with_name("report.json")
    json_path.write_text(json.dumps(clean_json(report.to_json()), indent=1, allow_nan=False) + "\n")
    return out_path, json_path, report


def clean_json(obj: object) -> object:
    """Plain JSON values: numpy scalars and arrays converted, NaN and infinities as null."""
    if isinstance(obj, dict):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean_json(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return _f(float(obj))
    return obj
