"""``coupler compare RUN_A RUN_B [...]``: runs against a reference run (the first) and against measurements.

For each run B against the reference A:

- **bodies** (same number of bodies): B's positions and velocities linearly interpolated to A's
  frame times over the common time span; per frame the RMS over bodies of |x_A - x_B| and of
  |v_A - v_B|; reported as the RMS over frames, the maximum, and the first time the RMS exceeds
  the tolerance (when they grow). Relative measures: position over the volume-weighted mean grain
  diameter D_m, velocity over the RMS grain speed of A;
- **forces**: the totals over the bodies of the fluid and contact force, overlaid; the relative
  L2 difference of each series (over the RMS magnitude of A's);
- **fluid fields** at matching snapshot times (|t_A - t_B| under 1e-9 s, else the nearest snapshot
  of B within half of A's snapshot interval): ||a - b||_2 / ||a||_2 of velocity, alpha_water and
  pressure on A's grid (B trilinearly interpolated onto A's cell centres inside the common box
  when the grids differ);
- **bedload, bed height, surface size**: outlet q_s, the mean bed elevation and the surface mean
  grain size of the last frame, side by side, relative differences;
- **cost**: wall seconds per simulated second of each run (``summary.json``), reported only.

A difference is flagged when its relative value exceeds ``tolerance``. A measurement CSV has the
columns ``t`` (s), ``quantity``, ``value`` and optionally ``uncertainty``; quantities are
``body<N>.<x|y|z|vx|vy|vz|speed>``, ``front`` (dam-break front: the downstream face of the last
cell of the bottom layer whose alpha_water, averaged across y, exceeds 0.5), ``bedload_volume`` (m2: outlet volume per
width up to t) and ``bedload_rate`` (m2/s: its slope over one frame interval either side of t).
Each point gets its model value (linear in time), the error and the relative error; a point is
flagged when the relative error exceeds the tolerance and, where an uncertainty is given, the
error also exceeds it.
"""

from __future__ import annotations

import csv
import html
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from coupler.analysis.figures import new_figure, png_bytes, png_data_uri
from coupler.analysis.run import RunData, open_run
from coupler.errors import CouplerError

__all__ = ["Difference", "Comparison", "compare_runs", "read_measurements", "measurement_value", "write_comparison"]

FloatArray = npt.NDArray[np.float64]
FIELDS = ("velocity", "alpha_water", "pressure")


@dataclass
class Difference:
    """One compared quantity of one run against the reference."""

    run: str
    name: str
    value: float
    relative: float
    flagged: bool
    detail: str = ""

    def row(self) -> dict:
        return {
            "run": self.run,
            "quantity": self.name,
            "value": _num(self.value),
            "relative": _num(self.relative),
            "flagged": self.flagged,
            "detail": self.detail,
        }


def _num(v: float) -> float | None:
    return None if v is None or not np.isfinite(v) else float(v)


@dataclass
class Comparison:
    runs: list[str]
    tolerance: float
    differences: list[Difference] = field(default_factory=list)
    side_by_side: dict = field(default_factory=dict)
    cost: dict = field(default_factory=dict)
    measurements: list[dict] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    figures: list[tuple[str, bytes]] = field(default_factory=list)

    @property
    def flagged(self) -> list[Difference]:
        return [d for d in self.differences if d.flagged]

    @property
    def any_flagged(self) -> bool:
        return bool(self.flagged) or any(m["flagged"] for m in self.measurements)

    def to_json(self) -> dict:
        return {
            "runs": self.runs,
            "tolerance": self.tolerance,
            "any_flagged": self.any_flagged,
            "differences": [d.row() for d in self.differences],
            "side_by_side": self.side_by_side,
            "cost_wall_s_per_simulated_s": self.cost,
            "measurements": self.measurements,
            "skipped": self.skipped,
        }


# --------------------------------------------------------------------------- helpers


def _interp_series(t_src: FloatArray, values: FloatArray, t_dst: FloatArray) -> FloatArray:
    """Linear interpolation along axis 0 of (T, ...) values."""
    flat = values.reshape(len(t_src), -1)
    out = np.empty((len(t_dst), flat.shape[1]))
    for k in range(flat.shape[1]):
        out[:, k] = np.interp(t_dst, t_src, flat[:, k])
    return out.reshape((len(t_dst), *values.shape[1:]))


def _rel(value: float, scale: float) -> float:
    if scale > 0:
        return value / scale
    return 0.0 if value == 0 else math.inf


def _mean_diameter(run: RunData) -> float:
    d = run.body("diameter")
    v = d**3
    return float(np.sum(v * d) / np.sum(v))


def _label(run: RunData) -> str:
    return run.label or str(run.path)


# --------------------------------------------------------------------------- parts


def _compare_bodies(a: RunData, b: RunData, cmp: Comparison) -> None:
    name = _label(b)
    if not (a.has_bodies and b.has_bodies):
        cmp.skipped.append(f"{name}: bodies: one of the runs has no grains")
        return
    if a.n_bodies != b.n_bodies:
        cmp.skipped.append(f"{name}: bodies: {a.n_bodies} against {b.n_bodies} bodies, no per-body difference")
        return
    ta, tb = a.time, b.time
    keep = (ta >= tb[0] - 1e-12) & (ta <= tb[-1] + 1e-12)
    t = ta[keep]
    if len(t) == 0:
        cmp.skipped.append(f"{name}: bodies: no common time span")
        return
    tol = cmp.tolerance
    dm = _mean_diameter(a)
    for series, scale_name in (("position", "D_m"), ("velocity", "RMS speed of the reference")):
        va = a.body(series)[keep]
        vb = _interp_series(tb, b.body(series), t) if not np.array_equal(ta, tb) else b.body(series)[keep]
        dist = np.linalg.norm(va - vb, axis=2)
        rms_t = np.sqrt(np.mean(dist**2, axis=1))
        rms = float(np.sqrt(np.mean(dist**2)))
        peak = float(dist.max())
        scale = dm if series == "position" else float(np.sqrt(np.mean(np.sum(a.body("velocity")[keep] ** 2, axis=2))))
        grows = np.flatnonzero(rms_t > tol * scale)
        when = f"RMS above the tolerance from t = {t[grows[0]]:.6g} s" if len(grows) else "RMS within the tolerance"
        cmp.differences.append(
            Difference(
                name,
                f"{series} RMS (m{'/s' if series == 'velocity' else ''})",
                rms,
                _rel(rms, scale),
                _rel(rms, scale) > tol,
                f"over {scale_name}; {when}",
            )
        )
        cmp.differences.append(
            Difference(
                name,
                f"{series} max",
                peak,
                _rel(peak, scale),
                False,
                f"body {int(np.unravel_index(np.argmax(dist), dist.shape)[1])}",
            )
        )


def _force_totals(run: RunData) -> dict[str, FloatArray]:
    return {k: run.body(k).sum(axis=1) for k in ("fluid_force", "contact_force")}


def _compare_forces(runs: list[RunData], cmp: Comparison) -> None:
    if not all(r.has_bodies for r in runs):
        return
    fig, axes = new_figure(2, 1, size=(8.0, 5.5))
    ref = _force_totals(runs[0])
    for k, run in enumerate(runs):
        tot = _force_totals(run)
        for ax, key in zip(axes, ("fluid_force", "contact_force"), strict=True):
            for comp, style in ((0, "-"), (2, "--")):
                ax.plot(
                    run.time,
                    tot[key][:, comp],
                    style,
                    color=f"C{k}",
                    label=f"{Path(_label(run)).name} {'xz'[comp // 2]}",
                )
        if k == 0:
            continue
        t = runs[0].time
        keep = (t >= run.time[0] - 1e-12) & (t <= run.time[-1] + 1e-12)
        for key in ("fluid_force", "contact_force"):
            fa = ref[key][keep]
            fb = _interp_series(run.time, tot[key], t[keep])
            diff = float(np.sqrt(np.mean(np.sum((fa - fb) ** 2, axis=1))))
            scale = float(np.sqrt(np.mean(np.sum(fa**2, axis=1))))
            cmp.differences.append(
                Difference(
                    _label(run),
                    f"total {key} L2 (N)",
                    diff,
                    _rel(diff, scale),
                    _rel(diff, scale) > cmp.tolerance,
                    "over the RMS total of the reference",
                )
            )
    for ax, key in zip(axes, ("fluid_force", "contact_force"), strict=True):
        ax.set(
            xlabel="t (s)", ylabel="N", title=f"sum over the grains of the {key.replace('_', ' ')} (x solid, z dashed)"
        )
        ax.legend(fontsize=6, ncol=2)
    cmp.figures.append(("force time series", png_bytes(fig)))


def _cell_edges_box(c: FloatArray) -> tuple[float, float]:
    h = c[1] - c[0] if len(c) > 1 else 0.0
    return float(c[0] - h / 2), float(c[-1] + h / 2)


def _compare_fluid(a: RunData, b: RunData, cmp: Comparison) -> None:
    name = _label(b)
    if not (a.has_fluid and b.has_fluid):
        if a.has_fluid or b.has_fluid:
            cmp.skipped.append(f"{name}: fluid: only one of the runs has fluid snapshots")
        return
    ca, cb = a.coordinates, b.coordinates
    same = all(len(p) == len(q) and np.allclose(p, q, rtol=0, atol=1e-12) for p, q in zip(ca, cb, strict=True))
    ta, tb = a.fluid_time, b.fluid_time
    half = 0.5 * float(np.min(np.diff(ta))) if len(ta) > 1 else math.inf
    for name_f in FIELDS:
        if name_f not in a.fluid_fields or name_f not in b.fluid_fields:
            cmp.skipped.append(f"{name}: fluid {name_f}: not stored in both runs")
            continue
        num = den = 0.0
        matched = 0
        for i, t in enumerate(ta):
            j = int(np.argmin(np.abs(tb - t)))
            if abs(tb[j] - t) > 1e-9 and abs(tb[j] - t) > half:
                continue
            fa = a.fluid(name_f, i)
            fb = b.fluid(name_f, j)
            if not same:
                fb, mask = _resample(cb, fb, ca)
                fa = np.where(mask if fa.ndim == 3 else mask[..., None], fa, 0.0)
            num += float(np.sum((fa - fb) ** 2))
            den += float(np.sum(fa**2))
            matched += 1
        if not matched:
            cmp.skipped.append(f"{name}: fluid {name_f}: no matching snapshot times")
            continue
        l2 = math.sqrt(num)
        rel = _rel(l2, math.sqrt(den))
        grid = "same grid" if same else "B interpolated onto A's grid"
        cmp.differences.append(
            Difference(name, f"fluid {name_f} L2", l2, rel, rel > cmp.tolerance, f"{matched} matched snapshots, {grid}")
        )


def _resample(src: tuple, values: FloatArray, dst: tuple) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Trilinear interpolation of cell values from the ``src`` centres onto the ``dst`` centres (inside only)."""
    from scipy.interpolate import RegularGridInterpolator

    pts = np.stack(np.meshgrid(*dst, indexing="ij"), axis=-1)
    inside = np.ones(pts.shape[:3], bool)
    for k in range(3):
        inside &= (pts[..., k] >= src[k][0] - 1e-12) & (pts[..., k] <= src[k][-1] + 1e-12)
    axes = [s if len(s) > 1 else np.array([s[0] - 0.5, s[0] + 0.5]) for s in src]
    vals = values
    for k, s in enumerate(src):
        if len(s) == 1:
            vals = np.concatenate([vals, vals], axis=k)
    interp = RegularGridInterpolator(axes, vals, bounds_error=False, fill_value=None)
    out = interp(pts.reshape(-1, 3)).reshape((*pts.shape[:3], *values.shape[3:]))
    out = np.where(inside if out.ndim == 3 else inside[..., None], out, 0.0)
    return out, inside


def _bed_numbers(run: RunData) -> dict:
    from coupler.analysis import bedload, surface_size

    if not run.has_bodies:
        return {}
    load = bedload.bedload_of_run(run)
    raster = surface_size.raster_of_run(run, run.reader.n_frames - 1)
    return {
        "outlet_bedload_m2_per_s": load.outlet_total,
        "bed_elevation_m": float(raster.height.mean()),
        "surface_size_m": raster.mean_size(),
    }


def _side_by_side(runs: list[RunData], cmp: Comparison) -> None:
    values = {_label(r): _bed_numbers(r) for r in runs}
    cmp.side_by_side = {k: {q: _num(v) for q, v in d.items()} for k, d in values.items()}
    ref = values[_label(runs[0])]
    for run in runs[1:]:
        other = values[_label(run)]
        for q, va in ref.items():
            vb = other.get(q)
            if vb is None or not (np.isfinite(va) and np.isfinite(vb)):
                continue
            diff = abs(vb - va)
            scale = abs(va) if q != "bed_elevation_m" else max(abs(va - run.floor), _mean_diameter(runs[0]))
            rel = _rel(diff, scale)
            cmp.differences.append(
                Difference(_label(run), q, diff, rel, rel > cmp.tolerance, f"reference {va:.6g}, this run {vb:.6g}")
            )


def _cost(run: RunData) -> float | None:
    wall = run.summary.get("wall_time_s", run.summary.get("wall_s"))
    simulated = float(run.time[-1] - run.time[0]) if run.reader.n_frames > 1 else 0.0
    if wall is None or simulated <= 0:
        return None
    return float(wall) / simulated


# --------------------------------------------------------------------------- measurements

_BODY = re.compile(r"^body(\d+)\.(x|y|z|vx|vy|vz|speed)$")


def read_measurements(path: str | Path) -> list[dict]:
    """Rows of a measurement CSV: ``t``, ``quantity``, ``value``, optional ``uncertainty``."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            missing = {"t", "quantity", "value"} - set(reader.fieldnames or [])
            if missing:
                raise CouplerError(
                    f"{path}: measurement CSV lacks the column(s) {sorted(missing)} "
                    "(need t, quantity, value[, uncertainty])"
                )
            rows = []
            for line, row in enumerate(reader, start=2):
                try:
                    unc = row.get("uncertainty")
                    rows.append(
                        {
                            "t": float(row["t"]),
                            "quantity": row["quantity"].strip(),
                            "value": float(row["value"]),
                            "uncertainty": float(unc) if unc not in (None, "") else None,
                        }
                    )
                except (TypeError, ValueError) as exc:
                    raise CouplerError(f"{path}:{line}: {exc}") from exc
    except OSError as exc:
        raise CouplerError(f"{path}: {exc.strerror}") from exc
    return rows


def _front(run: RunData) -> tuple[FloatArray, FloatArray]:
    x, _y, _z = run.coordinates
    fronts = []
    for s in range(len(run.fluid_time)):
        bottom = run.fluid("alpha_water", s)[:, :, 0].mean(axis=1)
        wet = np.flatnonzero(bottom > 0.5)
        half = 0.5 * float(x[1] - x[0]) if len(x) > 1 else 0.0
        fronts.append(float(x[wet[-1]] + half) if len(wet) else float(x[0] - half))
    return run.fluid_time, np.array(fronts)


def _cumulative_outlet(run: RunData) -> tuple[FloatArray, FloatArray]:
    lower, upper = run.domain_bounds
    d = run.body("diameter")
    vol = np.pi * d**3 / 6.0
    t = run.time
    width = float(upper[1] - lower[1])
    if run.exits is not None:  # a recirculating feed: every pass counts
        body, when, where = run.exits
        down = where[:, 0] >= upper[0] - 1e-9
        cum = np.array([np.sum(vol[body[down & (when <= tk + 1e-12)]]) for tk in t]) / width
        return t, cum
    exit_time = run.body("exit_time")
    out = np.isfinite(exit_time) & (run.body("position")[-1, :, 0] >= upper[0] - 1e-9)
    cum = np.array([np.sum(vol[out & (exit_time <= tk + 1e-12)]) for tk in t]) / width
    return t, cum


def measurement_value(run: RunData, quantity: str, t: float) -> float:
    """The run's value of a measurement quantity at time t (see the module docstring)."""
    m = _BODY.match(quantity)
    if m:
        body, comp = int(m.group(1)), m.group(2)
        if not run.has_bodies or body >= run.n_bodies:
            raise CouplerError(f"measurement {quantity}: the run has {run.n_bodies} bodies")
        if comp == "speed":
            series = np.linalg.norm(run.body("velocity")[:, body], axis=1)
        else:
            series = run.body("velocity" if comp.startswith("v") else "position")[:, body, "xyz".index(comp[-1])]
        return float(np.interp(t, run.time, series))
    if quantity == "front":
        if not run.has_fluid or "alpha_water" not in run.fluid_fields:
            raise CouplerError("measurement front: the run stores no alpha_water")
        ft, fx = _front(run)
        return float(np.interp(t, ft, fx))
    if quantity in ("bedload_volume", "bedload_rate"):
        if not run.has_bodies:
            raise CouplerError(f"measurement {quantity}: the run has no grains")
        bt, cum = _cumulative_outlet(run)
        if quantity == "bedload_volume":
            return float(np.interp(t, bt, cum))
        dt = float(np.median(np.diff(bt))) if len(bt) > 1 else 1.0
        lo, hi = max(bt[0], t - dt), min(bt[-1], t + dt)
        return float((np.interp(hi, bt, cum) - np.interp(lo, bt, cum)) / (hi - lo)) if hi > lo else 0.0
    raise CouplerError(
        f"measurement quantity '{quantity}' unknown (valid: body<N>.<x|y|z|vx|vy|vz|speed>, front, "
        "bedload_volume, bedload_rate)"
    )


def _compare_measurements(runs: list[RunData], rows: list[dict], cmp: Comparison) -> None:
    for run in runs:
        for row in rows:
            model = measurement_value(run, row["quantity"], row["t"])
            err = model - row["value"]
            rel = _rel(abs(err), abs(row["value"]))
            unc = row["uncertainty"]
            flagged = rel > cmp.tolerance and (unc is None or abs(err) > unc)
            cmp.measurements.append(
                {
                    "run": _label(run),
                    "t": row["t"],
                    "quantity": row["quantity"],
                    "measured": row["value"],
                    "uncertainty": unc,
                    "model": model,
                    "error": err,
                    "relative_error": _num(rel),
                    "flagged": flagged,
                }
            )
    quantities = sorted({r["quantity"] for r in rows})
    fig, axes = new_figure(len(quantities), 1, size=(7.0, 2.8 * len(quantities)))
    axes = axes if isinstance(axes, list) else [axes]
    for ax, q in zip(axes, quantities, strict=True):
        pts = [r for r in rows if r["quantity"] == q]
        t = np.array([r["t"] for r in pts])
        v = np.array([r["value"] for r in pts])
        unc = np.array([r["uncertainty"] or 0.0 for r in pts])
        ax.errorbar(t, v, yerr=unc, fmt="ks", ms=4, label="measured")
        for k, run in enumerate(runs):
            lo, hi = float(t.min()), float(t.max())
            tt = np.linspace(min(lo, run.time[0]), max(hi, run.time[-1]), 200)
            tt = tt[(tt >= run.time[0]) & (tt <= run.time[-1])]
            ax.plot(tt, [measurement_value(run, q, x) for x in tt], color=f"C{k}", label=Path(_label(run)).name)
        ax.set(xlabel="t (s)", ylabel=q, title=f"{q}: runs against measurements")
        ax.legend(fontsize=7)
    cmp.figures.append(("measurements", png_bytes(fig)))


# --------------------------------------------------------------------------- driver


def compare_runs(
    run_dirs: list[str | Path], *, measurements: str | Path | None = None, tolerance: float = 0.05
) -> Comparison:
    """Compare runs against the first (and, with ``measurements``, every run against the CSV)."""
    if not run_dirs:
        raise CouplerError("compare: give at least one run folder")
    if len(run_dirs) < 2 and measurements is None:
        raise CouplerError("compare: give two or more run folders, or one run and --measurements FILE.csv")
    if not tolerance >= 0:
        raise CouplerError(f"compare: --tolerance must be >= 0 (got {tolerance})")
    runs = [open_run(p) for p in run_dirs]
    seen: dict[str, int] = {}
    for r in runs:
        base = str(r.path)
        seen[base] = seen.get(base, 0) + 1
        r.label = base if seen[base] == 1 else f"{base} (#{seen[base]})"
    try:
        cmp = Comparison([_label(r) for r in runs], tolerance)
        for r in runs:
            cmp.cost[_label(r)] = _cost(r)
        for b in runs[1:]:
            _compare_bodies(runs[0], b, cmp)
            _compare_fluid(runs[0], b, cmp)
        if len(runs) > 1:
            _compare_forces(runs, cmp)
            _side_by_side(runs, cmp)
        if measurements is not None:
            _compare_measurements(runs, read_measurements(measurements), cmp)
        return cmp
    finally:
        for r in runs:
            r.close()


def render_html(cmp: Comparison) -> str:
    def table(rows: list[dict]) -> str:
        if not rows:
            return "<p>none</p>"
        keys = list(rows[0])
        head = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
        body = "".join(
            "<tr"
            + (" style='background:#fdd'" if r.get("flagged") else "")
            + ">"
            + "".join(f"<td>{html.escape(_fmt(r[k]))}</td>" for k in keys)
            + "</tr>"
            for r in rows
        )
        return f"<table><tr>{head}</tr>{body}</table>"

    from coupler.analysis.report import STYLE

    parts = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>coupler compare</title><style>{STYLE}</style>"
        f"</head><body><h1>coupler compare</h1><p>reference: {html.escape(cmp.runs[0])}; tolerance "
        f"{cmp.tolerance:g} (relative); {'FLAGGED' if cmp.any_flagged else 'nothing flagged'}</p>",
        "<h2>Differences</h2>",
        table([d.row() for d in cmp.differences]),
    ]
    for name, png in cmp.figures:
        parts.append(
            f"<figure><img alt='{html.escape(name)}' src='{png_data_uri(png)}'>"
            f"<figcaption>{html.escape(name)}</figcaption></figure>"
        )
    parts.append("<h2>Bedload, bed height, surface size</h2>")
    parts.append(table([{"run": k, **v} for k, v in cmp.side_by_side.items()]))
    parts.append("<h2>Cost (wall s per simulated s)</h2>")
    parts.append(table([{"run": k, "cost": v} for k, v in cmp.cost.items()]))
    if cmp.measurements:
        parts.append("<h2>Measurements</h2>" + table(cmp.measurements))
    if cmp.skipped:
        parts.append("<h2>Not compared</h2><ul>" + "".join(f"<li>{html.escape(s)}</li>" for s in cmp.skipped) + "</ul>")
    parts.append("</body></html>")
    return "".join(parts)


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return "n/a" if v is None else str(v)


def write_comparison(cmp: Comparison, out: str | Path) -> tuple[Path, Path]:
    """Write the HTML and the JSON (``compare.json`` beside it)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_html(cmp), encoding="utf-8")
    js = out.with_name(out.stem + ".json")
    from coupler.analysis.report import clean_json

    js.write_text(json.dumps(clean_json(cmp.to_json()), indent=1, allow_nan=False) + "\n")
    return out, js
