"""Clusters of large grains (大礫集団, thesis 6.3.5 and the chapter-6 summary).

A cluster is a connected group of two or more grains with D >= 90 mm (the thesis's large
classes, 90 and 120 mm) joined by grain-grain contacts. Per frame we give their number, their
sizes (grains per cluster) and their positions (mean centre of mass of the members); over a run
the time series of the count, of the mean size and of the share of large grains in clusters.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from coupler.analysis.force_chains import connected_groups, pair_forces
from coupler.analysis.run import WHOLE_RUN, RunData, Window

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["LARGE_DIAMETER", "Clusters", "clusters_of_frame", "clusters_of_run", "plot_clusters"]

FloatArray = npt.NDArray[np.float64]

#: m, the smallest diameter of a "large" grain.
LARGE_DIAMETER = 0.09


def clusters_of_frame(
    diameter: FloatArray,
    position: FloatArray,
    body_pair: npt.ArrayLike,
    large: float = LARGE_DIAMETER,
    period: tuple[float, float] | None = None,
) -> tuple[list[npt.NDArray[np.int64]], FloatArray]:
    """Clusters of one frame (member lists) and their centres (K, 3).

    ``period`` = (x_lower, length) for a flume periodic in x: members are taken at the nearest image
    of the first one and the centre is folded into the box.
    """
    pairs, _ = pair_forces(body_pair, np.zeros((len(np.asarray(body_pair).reshape(-1, 2)), 3)))
    big = diameter >= large - 1e-9
    links = pairs[big[pairs[:, 0]] & big[pairs[:, 1]]] if len(pairs) else pairs
    groups = connected_groups(len(diameter), links)
    centres = []
    for g in groups:
        p = np.array(position[g], dtype=np.float64)
        if period is not None:
            p[:, 0] -= period[1] * np.round((p[:, 0] - p[0, 0]) / period[1])
        c = p.mean(axis=0)
        if period is not None:
            c[0] = period[0] + np.mod(c[0] - period[0], period[1])
        centres.append(c)
    return groups, np.array(centres) if centres else np.zeros((0, 3))


@dataclass
class Clusters:
    """Clusters per frame of a window."""

    times: FloatArray
    count: npt.NDArray[np.int64]
    mean_size: FloatArray
    largest: npt.NDArray[np.int64]
    share_in_clusters: FloatArray
    centres: list[FloatArray]
    groups: list[list[npt.NDArray[np.int64]]]
    large_grains: int

    def numbers(self) -> dict:
        return {
            "large_diameter_m": LARGE_DIAMETER,
            "large_grains": self.large_grains,
            "times_s": self.times.tolist(),
            "count": self.count.tolist(),
            "mean_size_grains": [None if not np.isfinite(v) else float(v) for v in self.mean_size],
            "largest_grains": self.largest.tolist(),
            "share_of_large_grains_in_clusters": self.share_in_clusters.tolist(),
            "last_frame_centres_m": self.centres[-1].tolist() if self.centres else [],
        }


def clusters_of_run(run: RunData, window: Window = WHOLE_RUN) -> Clusters:
    d = run.body("diameter")
    pos = run.body("position")
    frames = run.frames(window)
    n_large = int(np.sum(d >= LARGE_DIAMETER - 1e-9))
    period = None if run.x_period is None else (float(run.domain_bounds[0][0]), run.x_period)
    out = Clusters(
        run.time[frames], *(np.zeros(len(frames), t) for t in (np.int64, float, np.int64, float)), [], [], n_large
    )
    for k, f in enumerate(frames):
        pair, _, _ = run.contacts(int(f))
        groups, centres = clusters_of_frame(d, pos[f], pair, period=period)
        out.count[k] = len(groups)
        sizes = [len(g) for g in groups]
        out.mean_size[k] = float(np.mean(sizes)) if sizes else np.nan
        out.largest[k] = max(sizes, default=0)
        out.share_in_clusters[k] = sum(sizes) / n_large if n_large else 0.0
        out.centres.append(centres)
        out.groups.append(groups)
    return out


def plot_clusters(result: Clusters, lower: FloatArray, upper: FloatArray) -> Figure:
    """Cluster count and largest cluster against time, and the cluster centres in plan (colour = time)."""
    from coupler.analysis.figures import new_figure

    fig, (ax_t, ax_xy) = new_figure(2, 1, size=(8.0, 5.5))
    ax_t.step(result.times, result.count, where="post", label="clusters")
    ax_t.step(result.times, result.largest, where="post", label="grains in the largest")
    ax_t.set(xlabel="t (s)", ylabel="count", title=f"clusters of D >= {1e3 * LARGE_DIAMETER:.0f} mm grains in contact")
    ax_t.legend(fontsize=7)
    pts = [(t, c) for t, cs in zip(result.times, result.centres, strict=True) for c in cs]
    if pts:
        t = np.array([p[0] for p in pts])
        c = np.array([p[1] for p in pts])
        sc = ax_xy.scatter(c[:, 0], c[:, 1], c=t, cmap="plasma", s=18)
        fig.colorbar(sc, ax=ax_xy, label="t (s)")
    ax_xy.set(
        xlim=(lower[0], upper[0]),
        ylim=(lower[1], upper[1]),
        xlabel="x (m)",
        ylabel="y (m)",
        title="cluster centres (plan)",
    )
    ax_xy.set_aspect("equal")
    return fig
