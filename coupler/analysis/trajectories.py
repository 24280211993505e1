"""Trajectories of the moving grains by size class (thesis Figs. 6-25 to 6-39).

A grain is *moving* in a frame when its speed exceeds 0.3 m/s, the thesis's threshold. The
trajectory of a grain over a window is the polyline of its centre of mass through consecutive
moving frames; shown from above (x-y, Figs. 6-25, 6-26, 6-28 to 6-33) and from the side
(x-z, Figs. 6-34 to 6-39).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from coupler.analysis.run import MOVING_SPEED, WHOLE_RUN, RunData, Window

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Trajectories", "moving_segments", "trajectories", "trajectories_of_run", "plot_trajectories"]

FloatArray = npt.NDArray[np.float64]


@dataclass
class Trajectories:
    """Moving-grain paths of one window.

    Attributes
    ----------
    segments : list of (body, class, (k, 3) positions)
        Runs of consecutive frames in which the grain is faster than ``threshold``.
    class_names : list of str
    moving_count : (C,) int
        Grains of each class that moved at least once in the window.
    mean_height : (C,) float
        m, mean height above ``floor`` of the centres of the moving grains (NaN: none moved).
    mean_speed : (C,) float
        m/s, mean speed of the moving grains over their moving frames.
    """

    segments: list[tuple[int, int, FloatArray]]
    class_names: list[str]
    moving_count: npt.NDArray[np.int64]
    mean_height: FloatArray
    mean_speed: FloatArray
    threshold: float
    window: tuple[float, float]

    def numbers(self) -> dict:
        return {
            "threshold_m_per_s": self.threshold,
            "window_s": list(self.window),
            "per_class": {
                name: {
                    "moving_grains": int(self.moving_count[k]),
                    "mean_height_above_floor_m": _json_float(self.mean_height[k]),
                    "mean_speed_m_per_s": _json_float(self.mean_speed[k]),
                }
                for k, name in enumerate(self.class_names)
            },
        }


def _json_float(v: float) -> float | None:
    return None if not np.isfinite(v) else float(v)


def moving_segments(moving: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(first, last + 1) frame ranges of the runs of True in a 1-D mask (runs of one frame included)."""
    m = np.concatenate([[False], np.asarray(moving, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def trajectories(
    position: FloatArray,
    velocity: FloatArray,
    class_index: npt.ArrayLike,
    class_names: list[str],
    *,
    floor: float = 0.0,
    threshold: float = MOVING_SPEED,
    window: tuple[float, float] = (0.0, 0.0),
    period: tuple[float, float] | None = None,
) -> Trajectories:
    """Paths of the grains faster than ``threshold``, by class.

    Parameters
    ----------
    position, velocity : (T, N, 3) arrays
        m and m/s, the frames of the window.
    class_index : (N,) int
    class_names : list of str
    floor : float
        m, elevation the heights are measured from (top of the fixed bed).
    threshold : float
        m/s, the moving threshold (0.3 m/s in the thesis).
    period : (x_lower, length) or None
        For a flume periodic in x: the unwrapped paths are folded into the box and cut where they
        wrap (the heights and speeds do not depend on it).
    """
    cls = np.asarray(class_index, dtype=np.int64)
    speed = np.linalg.norm(velocity, axis=2)
    moving = speed > threshold
    segments: list[tuple[int, int, FloatArray]] = []
    for body in range(position.shape[1]):
        for a, b in moving_segments(moving[:, body]):
            path = position[a:b, body].copy()
            if period is None:
                segments.append((body, int(cls[body]), path))
                continue
            lo, length = period
            lap = np.floor((path[:, 0] - lo) / length)
            path[:, 0] -= lap * length
            cuts = np.flatnonzero(np.diff(lap)) + 1
            for piece in np.split(path, cuts):
                segments.append((body, int(cls[body]), piece))
    n_cls = len(class_names)
    count = np.zeros(n_cls, dtype=np.int64)
    height = np.full(n_cls, np.nan)
    mean_speed = np.full(n_cls, np.nan)
    for k in range(n_cls):
        sel = cls == k
        mk = moving[:, sel]
        count[k] = int(np.sum(mk.any(axis=0)))
        if mk.any():
            height[k] = float(np.mean(position[:, sel, 2][mk]) - floor)
            mean_speed[k] = float(np.mean(speed[:, sel][mk]))
    return Trajectories(segments, list(class_names), count, height, mean_speed, threshold, window)


def trajectories_of_run(run: RunData, window: Window = WHOLE_RUN) -> Trajectories:
    frames = run.frames(window)
    return trajectories(
        run.body("position")[frames],
        run.body("velocity")[frames],
        run.body("class"),
        run.class_names,
        floor=run.floor,
        window=window.bounds(run.time),
        period=None if run.x_period is None else (float(run.domain_bounds[0][0]), run.x_period),
    )


def plot_trajectories(result: Trajectories, lower: FloatArray, upper: FloatArray) -> Figure:
    """Plan (x-y) and side (x-z) views of the moving-grain paths, one colour per class."""
    from coupler.analysis.figures import class_colours, new_figure

    fig, (ax_plan, ax_side) = new_figure(2, 1, size=(9.0, 6.5))
    colours = class_colours(len(result.class_names))
    drawn = set()
    for _body, k, path in result.segments:
        label = result.class_names[k] if k not in drawn else None
        drawn.add(k)
        style = {"color": colours[k], "lw": 1.2, "label": label}
        if len(path) == 1:
            ax_plan.plot(path[:, 0], path[:, 1], "o", ms=2.5, **style)
            ax_side.plot(path[:, 0], path[:, 2], "o", ms=2.5, color=colours[k])
        else:
            ax_plan.plot(path[:, 0], path[:, 1], **style)
            ax_side.plot(path[:, 0], path[:, 2], color=colours[k], lw=1.2)
    ax_plan.set(xlim=(lower[0], upper[0]), ylim=(lower[1], upper[1]), xlabel="x (m)", ylabel="y (m)")
    ax_plan.set_aspect("equal")
    ax_plan.set_title(
        f"grains faster than {result.threshold:g} m/s, t = {result.window[0]:.3g}-{result.window[1]:.3g} s (plan)"
    )
    ax_side.set(xlim=(lower[0], upper[0]), xlabel="x (m)", ylabel="z (m)", title="side view (x-z)")
    if drawn:
        ax_plan.legend(loc="upper right", fontsize=7, ncol=min(5, len(drawn)))
    return fig
