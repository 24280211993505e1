"""Bedload: the grain volume transported per unit time and width, per class and in total.

Two measuring stations (thesis 6.3, chapter-6 summary: "the number and volume of grains leaving
the downstream end per unit time, by size class"):

- the **outlet**: every grain whose ``exit_time`` lies in the window and that left through the
  downstream face (x at or beyond the box end) counts its volume once; in a run with a recirculating
  feed (``grains.feed.recirculate``: a grain that leaves enters again at the inlet) every exit of the
  run's exit log (``/exits``) counts, so a grain counts once per pass;
- a **cross-section** x = x_c: each crossing of a grain's centre of mass between two frames counts
  +V downstream and -V upstream (net flux; positions are unwrapped along periodic axes, and in a
  periodic flume every image x_c + k L of the section counts; a recirculated grain is a lap on,
  :meth:`coupler.analysis.run.RunData.recirculated_x`);
- the **flume mean** (no station): q_s = sum_i V_i u_x,i / (L W), the volume flux of all the grains
  over the bed area, averaged over the frames of the window; the same rate as the section's in
  steady uniform transport, with much less counting noise.

The rate is q_s = sum V / (T W) (m2/s), W the flume width, T the window length; the time series
uses bins of ``bin_width`` s. Its dimensionless form is the Einstein number
q* = q_s / sqrt((s - 1) g D^3), s = rho_s / rho, against the Shields number
theta = tau_b / ((rho_s - rho) g D), with D the volume-weighted mean grain diameter D_m of the
grains in the run. The reference curves are Meyer-Peter & Müller (1948),
q* = 8 (theta - 0.047)^1.5, and Wong & Parker (2006), q* = 3.97 (theta - 0.0495)^1.5.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from coupler.analysis.run import WHOLE_RUN, RunData, Window

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "Bedload",
    "outlet_transport",
    "section_crossings",
    "flume_mean_flux",
    "bedload_of_run",
    "meyer_peter_muller",
    "wong_parker",
    "einstein_number",
    "shields_number",
    "plot_bedload",
    "plot_bedload_dimensionless",
]

FloatArray = npt.NDArray[np.float64]


def meyer_peter_muller(theta: npt.ArrayLike) -> FloatArray:
    """q* = 8 (theta - 0.047)^1.5 (Meyer-Peter & Müller 1948; 0 below the threshold)."""
    t = np.asarray(theta, dtype=np.float64)
    return 8.0 * np.clip(t - 0.047, 0.0, None) ** 1.5


def wong_parker(theta: npt.ArrayLike) -> FloatArray:
    """q* = 3.97 (theta - 0.0495)^1.5 (Wong & Parker 2006, the corrected MPM; 0 below the threshold)."""
    t = np.asarray(theta, dtype=np.float64)
    return 3.97 * np.clip(t - 0.0495, 0.0, None) ** 1.5


def einstein_number(q_s: float, density_ratio: float, g: float, diameter: float) -> float:
    """q* = q_s / sqrt((s - 1) g D^3)."""
    return float(q_s / np.sqrt((density_ratio - 1.0) * g * diameter**3))


def shields_number(tau: float, rho_s: float, rho: float, g: float, diameter: float) -> float:
    """theta = tau / ((rho_s - rho) g D)."""
    return float(tau / ((rho_s - rho) * g * diameter))


@dataclass
class Bedload:
    """Transport rates of one window.

    Attributes
    ----------
    class_names : list of str
    outlet_rate : (C,) float
        m2/s, q_s per class through the outlet (volume per time per width).
    section_rate : (C,) float
        m2/s, net q_s per class through the cross-section x = ``section_x``.
    outlet_count : (C,) int
        Grains of each class out through the outlet in the window.
    bin_edges : (B + 1,) float
        s, edges of the time-series bins.
    outlet_series, section_series : (B, C) float
        m2/s per bin.
    """

    class_names: list[str]
    outlet_rate: FloatArray
    section_rate: FloatArray
    outlet_count: npt.NDArray[np.int64]
    section_x: float
    width: float
    window: tuple[float, float]
    bin_edges: FloatArray
    outlet_series: FloatArray
    section_series: FloatArray
    mean_diameter: float
    flume_rate: FloatArray | None = None
    shields: float | None = None
    shields_source: str = ""
    einstein: float | None = None
    einstein_rate: str = ""
    density_ratio: float = 2.65

    @property
    def outlet_total(self) -> float:
        return float(self.outlet_rate.sum())

    @property
    def section_total(self) -> float:
        return float(self.section_rate.sum())

    def numbers(self) -> dict:
        out = {
            "window_s": list(self.window),
            "width_m": self.width,
            "section_x_m": self.section_x,
            "mean_diameter_m": self.mean_diameter,
            "outlet_rate_total_m2_per_s": self.outlet_total,
            "section_rate_total_m2_per_s": self.section_total,
            "flume_mean_rate_total_m2_per_s": None if self.flume_rate is None else float(self.flume_rate.sum()),
            "per_class": {
                name: {
                    "outlet_rate_m2_per_s": float(self.outlet_rate[k]),
                    "outlet_count": int(self.outlet_count[k]),
                    "section_rate_m2_per_s": float(self.section_rate[k]),
                    "flume_mean_rate_m2_per_s": None if self.flume_rate is None else float(self.flume_rate[k]),
                }
                for k, name in enumerate(self.class_names)
            },
            "series": {
                "bin_edges_s": self.bin_edges.tolist(),
                "outlet_total_m2_per_s": self.outlet_series.sum(axis=1).tolist(),
                "section_total_m2_per_s": self.section_series.sum(axis=1).tolist(),
            },
        }
        if self.shields is not None:
            out.update(
                shields_number=self.shields,
                shields_source=self.shields_source,
                einstein_number=self.einstein,
                einstein_number_from=self.einstein_rate,
                meyer_peter_muller=float(meyer_peter_muller(self.shields)),
                wong_parker=float(wong_parker(self.shields)),
                ratio_to_wong_parker=_ratio(self.einstein, float(wong_parker(self.shields))),
            )
        return out


def _ratio(a: float | None, b: float) -> float | None:
    if a is None or not b > 0:
        return None
    return float(a / b)


def outlet_transport(
    exit_time: FloatArray,
    exit_x: FloatArray,
    volume: FloatArray,
    class_index: npt.ArrayLike,
    n_classes: int,
    *,
    outlet_x: float,
    width: float,
    bin_edges: FloatArray,
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Outlet bedload per bin and class, (B, C) m2/s, and the counts (C,).

    A grain counts when its exit time falls in a bin and its last centre lies at or beyond
    ``outlet_x`` minus its diameter-scale slack (it left downstream, not through the open top).
    """
    cls = np.asarray(class_index, dtype=np.int64)
    left = np.isfinite(exit_time) & (exit_x >= outlet_x - 1e-9)
    rates = np.zeros((len(bin_edges) - 1, n_classes))
    counts = np.zeros(n_classes, dtype=np.int64)
    dt = np.diff(bin_edges)
    for b in np.flatnonzero(left):
        k = np.searchsorted(bin_edges, exit_time[b], side="right") - 1
        if 0 <= k < len(dt) or (k == len(dt) and np.isclose(exit_time[b], bin_edges[-1])):
            k = min(k, len(dt) - 1)
            rates[k, cls[b]] += volume[b] / (dt[k] * width)
            counts[cls[b]] += 1
    return rates, counts


def section_crossings(
    times: FloatArray,
    x: FloatArray,
    volume: FloatArray,
    class_index: npt.ArrayLike,
    n_classes: int,
    *,
    section_x: float,
    width: float,
    bin_edges: FloatArray,
    period: float | None = None,
) -> FloatArray:
    """Net bedload through x = ``section_x`` per bin and class, (B, C) m2/s.

    ``x`` is (T, N): the centre-of-mass x of every body at every frame (unwrapped). A crossing
    between frames k and k + 1 is dated by linear interpolation and counts +V (downstream) or -V;
    with ``period`` L (m) the images x_c + k L count too, so a grain that laps the flume counts
    once per lap.
    """
    cls = np.asarray(class_index, dtype=np.int64)
    rates = np.zeros((len(bin_edges) - 1, n_classes))
    if period is None:
        side = (x >= section_x).astype(np.int64)
    else:
        side = np.floor((x - section_x) / period).astype(np.int64)
    jumps = side[1:] - side[:-1]
    dt = np.diff(bin_edges)
    for k, body in zip(*np.nonzero(jumps), strict=True):
        x0, x1 = x[k, body], x[k + 1, body]
        n = int(jumps[k, body])
        for m in range(abs(n)):
            # the image crossed: the m-th one past the start, in the direction of motion
            image = section_x + (0.0 if period is None else period * (side[k, body] + (m + 1 if n > 0 else -m)))
            frac = (image - x0) / (x1 - x0) if x1 != x0 else 0.5
            t_cross = times[k] + frac * (times[k + 1] - times[k])
            j = np.searchsorted(bin_edges, t_cross, side="right") - 1
            if 0 <= j < len(dt):
                rates[j, cls[body]] += np.sign(n) * volume[body] / (dt[j] * width)
    return rates


def flume_mean_flux(
    velocity_x: FloatArray, volume: FloatArray, class_index: npt.ArrayLike, n_classes: int, *, area: float
) -> FloatArray:
    """Per frame and class, sum_i V_i u_x,i / (L W) (m2/s): (T, C) from velocities (T, N)."""
    cls = np.asarray(class_index, dtype=np.int64)
    out = np.zeros((velocity_x.shape[0], n_classes))
    for k in range(n_classes):
        sel = cls == k
        out[:, k] = (velocity_x[:, sel] * volume[sel]).sum(axis=1) / area
    return out


def _bins(t0: float, t1: float, bin_width: float | None) -> FloatArray:
    if not t1 > t0:
        return np.array([t0, t0 + 1e-12])
    n = 10 if bin_width is None else max(1, int(round((t1 - t0) / bin_width)))
    return np.linspace(t0, t1, n + 1)


def bedload_of_run(
    run: RunData,
    window: Window = WHOLE_RUN,
    *,
    section_x: float | None = None,
    bin_width: float | None = None,
    tau: float | None = None,
    tau_source: str = "",
) -> Bedload:
    """Bedload of a run in a window (see the module docstring); ``tau`` (Pa) gives theta and q*."""
    lower, upper = run.domain_bounds
    width = float(upper[1] - lower[1])
    times = run.time
    frames = run.frames(window)
    t0, t1 = window.bounds(times)
    edges = _bins(t0, t1, bin_width)
    d = run.body("diameter")
    volume = np.pi * d**3 / 6.0
    cls = run.body("class")
    names = run.class_names
    pos = run.body("position")
    exit_time = run.body("exit_time")
    exits = run.exits
    if exits is None:
        outlet, counts = outlet_transport(
            exit_time, pos[-1, :, 0], volume, cls, len(names), outlet_x=float(upper[0]), width=width, bin_edges=edges
        )
    else:  # every pass of a recirculated grain
        body, when, where = exits
        outlet, counts = outlet_transport(
            when, where[:, 0], volume[body], cls[body], len(names), outlet_x=float(upper[0]), width=width,
            bin_edges=edges
        )
    period = run.x_period if exits is None else float(upper[0] - lower[0])
    x_all = pos[:, :, 0] if exits is None else run.recirculated_x()
    sx = float(0.5 * (lower[0] + upper[0])) if section_x is None else float(section_x)
    section = section_crossings(
        times[frames],
        x_all[frames],
        volume,
        cls,
        len(names),
        section_x=sx,
        width=width,
        bin_edges=edges,
        period=period,
    )
    if exits is None:
        inside = ~(np.isfinite(exit_time)[None, :] & (exit_time[None, :] <= times[frames][:, None] + 1e-12))
    else:  # a recirculated grain is out only while it waits past the exit face
        x_f = pos[frames][:, :, 0]
        inside = (x_f >= float(lower[0])) & (x_f <= float(upper[0]))
    u_x = np.where(inside, run.body("velocity")[frames][:, :, 0], 0.0)
    area = float((upper[0] - lower[0]) * width)
    flume = flume_mean_flux(u_x, volume, cls, len(names), area=area).mean(axis=0) if len(frames) else None
    span = edges[-1] - edges[0]
    frac = np.diff(edges)[:, None] / span
    result = Bedload(
        class_names=names,
        outlet_rate=(outlet * frac).sum(axis=0),
        section_rate=(section * frac).sum(axis=0),
        outlet_count=counts,
        section_x=sx,
        width=width,
        window=(t0, t1),
        bin_edges=edges,
        outlet_series=outlet,
        section_series=section,
        mean_diameter=float(np.sum(volume * d) / np.sum(volume)),
        flume_rate=flume,
    )
    rho_s = float(np.sum(run.grain_density * volume) / np.sum(volume))
    rho = run.water[0]
    result.density_ratio = rho_s / rho
    if tau is not None and np.isfinite(tau):
        g = float(np.linalg.norm(run.gravity))
        result.shields = shields_number(tau, rho_s, rho, g, result.mean_diameter)
        result.shields_source = tau_source
        rate = result.outlet_total if run.x_period is None else result.section_total
        result.einstein = einstein_number(rate, rho_s / rho, g, result.mean_diameter)
        result.einstein_rate = "outlet" if run.x_period is None else "cross-section (periodic flume: no outlet)"
    return result


def plot_bedload(result: Bedload) -> Figure:
    """Outlet and cross-section transport rate per class against time (stacked bars of the bins)."""
    from coupler.analysis.figures import class_colours, new_figure

    fig, (ax_out, ax_sec) = new_figure(2, 1, size=(8.0, 5.5))
    colours = class_colours(len(result.class_names))
    centres = 0.5 * (result.bin_edges[1:] + result.bin_edges[:-1])
    widths = 0.9 * np.diff(result.bin_edges)
    for ax, series, title in (
        (ax_out, result.outlet_series, "outlet (exit_time)"),
        (ax_sec, result.section_series, f"cross-section x = {result.section_x:.3g} m (net)"),
    ):
        bottom = np.zeros(len(centres))
        for k, name in enumerate(result.class_names):
            ax.bar(centres, series[:, k], widths, bottom=bottom, color=colours[k], label=name)
            bottom = bottom + series[:, k]
        ax.axhline(0.0, color="0.4", lw=0.8)
        ax.set(ylabel="q_s (m2/s)", title=f"bedload, {title}")
    ax_sec.set_xlabel("t (s)")
    ax_out.legend(fontsize=7, ncol=min(5, len(result.class_names)))
    return fig


def plot_bedload_dimensionless(result: Bedload) -> Figure:
    """q* against theta with the Meyer-Peter & Müller and Wong & Parker curves."""
    from coupler.analysis.figures import new_figure

    fig, ax = new_figure(1, 1, size=(6.0, 4.5))
    theta_max = max(0.3, 1.5 * (result.shields or 0.0))
    theta = np.linspace(0.0, theta_max, 300)
    ax.plot(theta, meyer_peter_muller(theta), "k-", label="Meyer-Peter & Müller (1948)")
    ax.plot(theta, wong_parker(theta), "k--", label="Wong & Parker (2006)")
    if result.shields is not None:
        ax.plot([result.shields], [result.einstein], "o", color="tab:red", ms=8, label=f"run ({result.shields_source})")
    ax.set(xlabel="Shields number theta", ylabel="q* = q_s / sqrt((s-1) g D^3)", title="dimensionless bedload")
    ax.legend(fontsize=8)
    return fig
