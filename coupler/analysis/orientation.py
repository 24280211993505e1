"""Grain orientation at the start and the end of motion (thesis 6.3.6, Figs. 6-40 and 6-41).

The **long axis** of a grain is the eigenvector of its smallest principal moment of inertia, the
**short axis** that of its largest (they are orthogonal; the short axis is near the normal of the
flattest face). The stored quaternion maps the body (principal) frame, whose x, y, z are the
ascending principal moments, to the world, so long = R(q) e_x and short = R(q) e_z.

A motion episode starts at the first frame whose speed exceeds 0.3 m/s after a frame at or
below it, and ends at the first frame at or below 0.3 m/s after a moving frame. At those frames
we record the angle between the long axis and the flow (x) and between the short axis and the
vertical (z), both in [0, 90] deg (an axis is a line, not an arrow): arccos|l_x| and arccos|s_z|.
Beside them, as in Fig. 6-41, the x fluid and contact forces over the submerged weight
(rho_s - rho) g V.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from coupler.analysis.run import MOVING_SPEED, WHOLE_RUN, RunData, Window, quaternion_to_matrix

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Orientation", "axis_angles", "motion_events", "orientation", "orientation_of_run", "plot_orientation"]

FloatArray = npt.NDArray[np.float64]

#: Histogram bin edges (deg).
ANGLE_EDGES = np.linspace(0.0, 90.0, 10)


def axis_angles(quaternion: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(long axis to x, short axis to z) in degrees, in [0, 90], for unit quaternions (..., 4)."""
    rot = quaternion_to_matrix(quaternion)
    long_x = np.clip(np.abs(rot[..., 0, 0]), 0.0, 1.0)  # x component of R e_x
    short_z = np.clip(np.abs(rot[..., 2, 2]), 0.0, 1.0)  # z component of R e_z
    return np.degrees(np.arccos(long_x)), np.degrees(np.arccos(short_z))


def motion_events(
    speed: FloatArray, threshold: float = MOVING_SPEED
) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """(frame, body) of the starts and of the stops of motion in a (T, N) speed series."""
    moving = speed > threshold
    start = np.argwhere(moving[1:] & ~moving[:-1])
    stop = np.argwhere(~moving[1:] & moving[:-1])
    return [(int(k) + 1, int(b)) for k, b in start], [(int(k) + 1, int(b)) for k, b in stop]


@dataclass
class Orientation:
    """Angles at the motion events of a window, by event kind ("start", "stop").

    Attributes
    ----------
    long_angle, short_angle : dict kind -> (E,) float
        deg, per event.
    event_class : dict kind -> (E,) int
    fluid_force_ratio, contact_force_ratio : dict kind -> (E,) float
        x force over the submerged weight at the event.
    """

    class_names: list[str]
    long_angle: dict[str, FloatArray] = field(default_factory=dict)
    short_angle: dict[str, FloatArray] = field(default_factory=dict)
    event_class: dict[str, npt.NDArray[np.int64]] = field(default_factory=dict)
    fluid_force_ratio: dict[str, FloatArray] = field(default_factory=dict)
    contact_force_ratio: dict[str, FloatArray] = field(default_factory=dict)
    edges: FloatArray = field(default_factory=lambda: ANGLE_EDGES.copy())
    window: tuple[float, float] = (0.0, 0.0)

    def histogram(self, kind: str, which: str = "long") -> npt.NDArray[np.int64]:
        values = (self.long_angle if which == "long" else self.short_angle)[kind]
        return np.histogram(values, bins=self.edges)[0]

    @property
    def n_events(self) -> int:
        return int(sum(len(v) for v in self.long_angle.values()))

    def numbers(self) -> dict:
        out: dict = {"window_s": list(self.window), "bin_edges_deg": self.edges.tolist()}
        for kind in ("start", "stop"):
            la, sa = self.long_angle[kind], self.short_angle[kind]
            out[kind] = {
                "events": int(len(la)),
                "long_axis_to_x_histogram": self.histogram(kind, "long").tolist(),
                "short_axis_to_z_histogram": self.histogram(kind, "short").tolist(),
                "long_axis_to_x_mean_deg": float(la.mean()) if len(la) else None,
                "short_axis_to_z_mean_deg": float(sa.mean()) if len(sa) else None,
                "fluid_force_x_over_submerged_weight_mean": _mean(self.fluid_force_ratio[kind]),
                "contact_force_x_over_submerged_weight_mean": _mean(self.contact_force_ratio[kind]),
                "events_per_class": np.bincount(self.event_class[kind], minlength=len(self.class_names)).tolist(),
            }
        return out


def _mean(v: FloatArray) -> float | None:
    v = v[np.isfinite(v)]
    return float(np.mean(v)) if len(v) else None


def orientation(
    quaternion: FloatArray,
    velocity: FloatArray,
    class_index: npt.ArrayLike,
    class_names: list[str],
    *,
    fluid_force: FloatArray | None = None,
    contact_force: FloatArray | None = None,
    submerged_weight: FloatArray | None = None,
    threshold: float = MOVING_SPEED,
    window: tuple[float, float] = (0.0, 0.0),
) -> Orientation:
    """Angles and force ratios at every start and stop of motion (see the module docstring).

    Parameters
    ----------
    quaternion : (T, N, 4) float
    velocity : (T, N, 3) float
        m/s.
    fluid_force, contact_force : (T, N, 3) float, optional
        N.
    submerged_weight : (N,) float, optional
        N, (rho_s - rho) g V.
    """
    cls = np.asarray(class_index, dtype=np.int64)
    speed = np.linalg.norm(velocity, axis=2)
    starts, stops = motion_events(speed, threshold)
    result = Orientation(list(class_names), window=window)
    for kind, events in (("start", starts), ("stop", stops)):
        frames = np.array([e[0] for e in events], dtype=np.int64)
        bodies = np.array([e[1] for e in events], dtype=np.int64)
        if len(events):
            la, sa = axis_angles(quaternion[frames, bodies])
        else:
            la = sa = np.zeros(0)
        result.long_angle[kind] = la
        result.short_angle[kind] = sa
        result.event_class[kind] = cls[bodies] if len(events) else np.zeros(0, np.int64)
        for store, force in ((result.fluid_force_ratio, fluid_force), (result.contact_force_ratio, contact_force)):
            if force is None or submerged_weight is None or not len(events):
                store[kind] = np.zeros(0)
            else:
                w = submerged_weight[bodies]
                store[kind] = np.divide(force[frames, bodies, 0], w, out=np.full(len(w), np.nan), where=w > 0)
    return result


def orientation_of_run(run: RunData, window: Window = WHOLE_RUN) -> Orientation:
    frames = run.frames(window)
    d = run.body("diameter")
    g = float(np.linalg.norm(run.gravity))
    weight = (run.grain_density - run.water[0]) * g * np.pi * d**3 / 6.0
    return orientation(
        run.body("quaternion")[frames],
        run.body("velocity")[frames],
        run.body("class"),
        run.class_names,
        fluid_force=run.body("fluid_force")[frames],
        contact_force=run.body("contact_force")[frames],
        submerged_weight=weight,
        window=window.bounds(run.time),
    )


def plot_orientation(result: Orientation) -> Figure:
    """Histograms of the long-axis angle to x and the short-axis angle to z at the starts and stops."""
    from coupler.analysis.figures import new_figure

    fig, axes = new_figure(2, 2, size=(8.0, 5.5))
    centres = 0.5 * (result.edges[1:] + result.edges[:-1])
    width = 0.9 * np.diff(result.edges)
    for row, kind in enumerate(("start", "stop")):
        for col, which in enumerate(("long", "short")):
            ax = axes[2 * row + col]
            ax.bar(centres, result.histogram(kind, which), width, color="tab:blue" if col == 0 else "tab:orange")
            label = "long axis to x" if which == "long" else "short axis to z"
            ax.set(xlim=(0, 90), xlabel=f"{label} (deg)", ylabel="events", title=f"{kind} of motion: {label}")
    return fig
