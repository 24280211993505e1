"""One run's ``results.h5`` as arrays for the chapter-6 analyses (read through :mod:`coupler.results`).

The analyses are pure functions of arrays; :class:`RunData` is the one place that opens a run
folder, reads the case the run was made from (the ``case_toml`` attribute) and picks the frames of
a time window. Nothing here imports an engine.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import numpy.typing as npt

from coupler.errors import CouplerError
from coupler.results import ResultsReader

__all__ = ["RunData", "open_run", "MOVING_SPEED", "Window", "WHOLE_RUN", "quaternion_to_matrix"]

FloatArray = npt.NDArray[np.float64]

#: Speed (m/s) above which a grain counts as moving (thesis 6.3.5-6.3.6, Figs. 6-28 to 6-41).
MOVING_SPEED = 0.3


@dataclass(frozen=True)
class Window:
    """A time window [start, end] (s); None = the run's first / last frame."""

    start: float | None = None
    end: float | None = None

    def mask(self, times: FloatArray) -> npt.NDArray[np.bool_]:
        lo = -np.inf if self.start is None else self.start
        hi = np.inf if self.end is None else self.end
        return (times >= lo - 1e-12) & (times <= hi + 1e-12)

    def bounds(self, times: FloatArray) -> tuple[float, float]:
        if len(times) == 0:
            return (0.0, 0.0)
        lo = float(times[0]) if self.start is None else max(float(times[0]), self.start)
        hi = float(times[-1]) if self.end is None else min(float(times[-1]), self.end)
        return lo, hi


#: The whole run (no window).
WHOLE_RUN = Window()


def quaternion_to_matrix(q: npt.ArrayLike) -> FloatArray:
    """Body-to-world rotation matrices of unit quaternions (scalar first), shape (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = (q[..., k] for k in range(4))
    r = np.empty((*q.shape[:-1], 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


@dataclass
class RunData:
    """The arrays of one run folder.

    Attributes
    ----------
    path : Path
        The run folder (holding ``results.h5``; ``summary.json`` when the run finished).
    reader : ResultsReader
        The open file; fluid snapshots are read on demand.
    case : coupler.case.Case or None
        The resolved case of the run (None when the stored text no longer validates; the
        analyses that need it are then skipped with that reason).
    """

    path: Path
    reader: ResultsReader
    case: object | None
    case_error: str | None = None
    summary: dict = field(default_factory=dict)
    label: str = ""

    # -- bodies ------------------------------------------------------------------------
    @property
    def has_bodies(self) -> bool:
        return self.reader.has_bodies and self.n_bodies > 0

    @cached_property
    def time(self) -> FloatArray:
        return self.reader.time

    @cached_property
    def n_bodies(self) -> int:
        return int(len(self.reader.bodies("diameter"))) if self.reader.has_bodies else 0

    def body(self, name: str) -> npt.NDArray:
        """A body dataset (cached)."""
        cache = self.__dict__.setdefault("_body_cache", {})
        if name not in cache:
            cache[name] = self.reader.bodies(name)
        return cache[name]

    @property
    def class_names(self) -> list[str]:
        names = self.reader.class_names
        n = int(self.body("class").max()) + 1 if self.n_bodies else 0
        return names if len(names) >= n else names + [f"class {k}" for k in range(len(names), n)]

    @cached_property
    def grain_density(self) -> FloatArray:
        """kg/m3 per body: mass over the equivalent-sphere volume, else the case's grain density."""
        d = self.body("diameter")
        volume = np.pi * d**3 / 6.0
        if "mass" in self.reader._file["bodies"]:
            return np.asarray(self.body("mass")) / volume
        rho = getattr(getattr(self.case, "grains", None), "density", 2650.0)
        return np.full(len(d), float(rho))

    # -- contacts ----------------------------------------------------------------------
    @property
    def has_contacts(self) -> bool:
        return "contacts" in self.reader._file

    def contacts(self, frame: int) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
        return self.reader.contacts(frame)

    # -- fluid -------------------------------------------------------------------------
    @property
    def has_fluid(self) -> bool:
        return self.reader.has_fluid and len(self.fluid_time) > 0

    @cached_property
    def fluid_time(self) -> FloatArray:
        return self.reader.fluid_time if self.reader.has_fluid else np.zeros(0)

    @cached_property
    def fluid_fields(self) -> list[str]:
        if not self.reader.has_fluid:
            return []
        return [k for k in self.reader._file["fluid"] if k not in ("time", "x", "y", "z")]

    def fluid(self, name: str, snapshot: int) -> npt.NDArray:
        return np.asarray(self.reader.fluid(name, snapshot), dtype=np.float64)

    @cached_property
    def coordinates(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.reader.fluid_coordinates

    # -- case constants ----------------------------------------------------------------
    @property
    def gravity(self) -> FloatArray:
        return np.asarray(getattr(getattr(self.case, "domain", None), "gravity", (0.0, 0.0, -9.81)), dtype=float)

    @property
    def water(self) -> tuple[float, float]:
        """(density kg/m3, kinematic viscosity m2/s) of the water."""
        fl = getattr(self.case, "fluids", None)
        if fl is None:
            return 998.2, 1.004e-6
        return float(fl.water.density), float(fl.water.viscosity)

    @property
    def air(self) -> tuple[float, float]:
        fl = getattr(self.case, "fluids", None)
        if fl is None:
            return 1.204, 1.516e-5
        return float(fl.air.density), float(fl.air.viscosity)

    @property
    def domain_bounds(self) -> tuple[FloatArray, FloatArray]:
        dom = getattr(self.case, "domain", None)
        if dom is not None:
            return np.asarray(dom.lower, dtype=float), np.asarray(dom.upper, dtype=float)
        pos = self.body("position") if self.has_bodies else np.zeros((1, 1, 3))
        return pos.min(axis=(0, 1)), pos.max(axis=(0, 1))

    @cached_property
    def exits(self) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray] | None:
        """Every exit (body, time s, position m) of a run with a recirculating feed (``/exits``), else None:
        there each body leaves at most once and ``exit_time`` says when."""
        return self.reader.exits() if self.reader.has_exits else None

    def inside(self, frames: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(F, N) for frame indices (F,), or (N,) for one: the body is in the box then (not yet left; in a
        run with a recirculating feed, whose bodies leave and come back, its centre lies in the box)."""
        t = self.time[frames]
        if self.exits is None:
            et = self.body("exit_time")
            return ~(np.isfinite(et) & (et <= np.asarray(t)[..., None] + 1e-12))
        lower, upper = self.domain_bounds
        pos = self.body("position")[frames]
        return np.all((pos >= lower - 1e-9) & (pos <= upper + 1e-9), axis=-1)

    def recirculated_x(self) -> FloatArray:
        """(T, N) centre-of-mass x (m) unwrapped across the recirculation: a body that left through the
        downstream face and entered again at the inlet is a lap on, x + k L (k: its downstream exits by the
        frame, less one while it waits frozen past the face), so it crosses a section x_c + k L once per lap."""
        pos = self.body("position")[:, :, 0]
        if self.exits is None:
            return pos
        lower, upper = self.domain_bounds
        length = float(upper[0] - lower[0])
        body, time, where = self.exits
        down = where[:, 0] >= float(upper[0]) - 1e-9
        laps = np.zeros(pos.shape)
        for b, t in zip(body[down], time[down], strict=True):
            laps[self.time >= t - 1e-12, b] += 1.0
        laps -= pos > float(upper[0])
        return pos + length * laps

    @property
    def x_period(self) -> float | None:
        """m, the box length when x is periodic (positions are then unwrapped), else None."""
        bnd = getattr(self.case, "boundaries", None)
        if bnd is None or getattr(bnd.x_min, "type", "") != "periodic":
            return None
        lower, upper = self.domain_bounds
        return float(upper[0] - lower[0])

    @property
    def floor(self) -> float:
        """Top of the fixed bed (m): the flume floor the analyses measure from."""
        if self.case is None:
            return float(self.domain_bounds[0][2])
        from coupler.placement import bed_top

        return float(bed_top(self.case))

    def frames(self, window: Window) -> npt.NDArray[np.int64]:
        """Indices of the body frames inside a window."""
        return np.flatnonzero(window.mask(self.time))

    def fluid_snapshots(self, window: Window) -> npt.NDArray[np.int64]:
        return np.flatnonzero(window.mask(self.fluid_time))

    def close(self) -> None:
        self.reader.close()

    def __enter__(self) -> RunData:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_run(run_dir: str | Path) -> RunData:
    """Open a run folder (or a ``results.h5`` path) for analysis.

    Raises
    ------
    CouplerError
        No ``results.h5`` there.
    """
    path = Path(run_dir)
    h5 = path if path.suffix == ".h5" else path / "results.h5"
    if not h5.is_file():
        raise CouplerError(f"{path}: no results.h5 (run it with: coupler run CASE --out {path})")
    reader = ResultsReader(h5)
    case = None
    case_error = None
    text = str(reader.attrs.get("case_toml", ""))
    try:
        from coupler.case import loads_case

        case = loads_case(text, source=str(h5))
    except Exception as exc:  # noqa: BLE001 - an old or foreign case text: analyses that need it are skipped
        case_error = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    summary: dict = {}
    summary_path = h5.parent / "summary.json"
    if summary_path.is_file():
        try:
            summary = json.loads(summary_path.read_text())
        except (OSError, ValueError):
            summary = {}
    return RunData(path=h5.parent, reader=reader, case=case, case_error=case_error, summary=summary)
