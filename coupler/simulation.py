"""The one simulation loop: every ``coupler run`` goes through :class:`Simulation`.

It owns the clock, the time-step policy, the output schedule (``results.h5`` and VTK), the
progress bar, callbacks and the checkpoint hook, and meets the engines only through the
participant interface (:mod:`coupler.coupling.participant`): a fluid participant, a DEM
participant, or both joined by :class:`coupler.coupling.step.CoupledStep`. The engines are picked
by ``coupling.fluid`` (native | openfoam) and ``coupling.dem`` (native | liggghts).

Time-step policy
----------------
* **Fluid**: ``time.dt`` if fixed, refused when above the fluid's own limit (``stable_dt()``:
  CFL and viscous limits) with both numbers; otherwise ``stable_dt()`` capped by
  ``time.max_dt`` and, in a coupled run, by the grains' own Courant number
  ``cfl * dx_min / |v|_max``.
* **DEM**: the DEM participant's step ``h`` (``substep_dt()``: ``time.dem_dt`` or
  ``time.dem_dt_fraction`` t_c, refused above t_c/20 on every DEM engine).
* **Coupled**: the fluid step is always a whole number ``k >= 1`` of DEM steps, ``dt = k h`` with
  ``k = floor(dt_fluid / h)``; ``time.dem_substeps`` fixes ``k`` (then ``k h`` is checked
  against the fluid's limit). Grains without contacts (``h = inf``) take the fluid step.
* **Output**: frames at ``j * output.interval`` and at ``time.end``. The DEM step ``h`` is
  shortened so that the interval is a whole number of DEM steps; a fluid-only step is shortened
  to land on the output time (a fluid with its own clock, OpenFOAM fluid-only, is advanced once
  per output interval and takes its own steps: ``FluidParticipant.own_clock``); a coupled step
  takes at most the DEM steps left to the output time, so frames fall on it (a ``time.end``
  that is not a whole number of intervals ends at the DEM step at or after it).

Results follow the same contract on every pairing (``results.h5``: ``backend`` =
``"<fluid>+<dem>"`` for coupled runs, the engine's name otherwise; ``vtk/grains.pvd`` with
``fluid_force`` and ``contact_force`` per sphere, ``vtk/fluid.pvd``).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time as wallclock
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.coupling.participant import CELL_FIELDS, DemParticipant, FluidParticipant
from coupler.errors import CaseError, CouplerError

__all__ = ["FAST_GRAIN_SPEED", "Simulation", "make_dem", "make_fluid", "run"]

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]

#: Speed (m/s) above which a grain counts as moving (the thesis's 0.3 m/s).
FAST_GRAIN_SPEED = 0.3
#: Version of the checkpoint layout (:meth:`Simulation.get_state`).
CHECKPOINT_FORMAT = 1
# what a checkpoint of this format holds (checked before a resume uses it)
CHECKPOINT_KEYS = ("case_toml", "time", "steps", "frames", "fluid_frames", "exited", "max_speed", "pvd_grains",
                   "pvd_fluid", "fluid", "dem", "coupling")
#: Checkpoints kept in ``RUN_DIR/checkpoints`` (the newest ones).
CHECKPOINTS_KEPT = 2


def make_fluid(case: Any, out_dir: Path, coupled: bool) -> FluidParticipant:
    """The fluid participant of ``coupling.fluid`` (not initialized)."""
    engine = case.coupling.fluid_engine
    if engine == "native":
        from coupler.native.participants import NativeFluid

        return NativeFluid(coupled=coupled, keep_stress=coupled and case.coupling.force_model == "stress")
    if engine == "openfoam":
        from coupler.foam.participant import FoamParticipant

        return FoamParticipant(out_dir, coupled=coupled, timeout=case.coupling.timeout)
    raise CaseError(f"{case.source_path}: coupling.fluid: unknown engine {engine!r} (valid: native, openfoam)")


def make_dem(case: Any, out_dir: Path) -> DemParticipant:
    """The DEM participant of ``coupling.dem`` (not initialized)."""
    engine = case.coupling.dem_engine
    if engine == "native":
        from coupler.native.participants import NativeDem

        return NativeDem()
    if engine == "liggghts":
        from coupler.liggghts.participant import LiggghtsParticipant

        return LiggghtsParticipant(out_dir / "liggghts", timeout=case.coupling.timeout)
    raise CaseError(f"{case.source_path}: coupling.dem: unknown engine {engine!r} (valid: native, liggghts)")


def _finite(name: str, values: Any, t: float, step: int) -> None:
    """Every engine's state is checked at output times: a NaN or inf ends the run in one line."""
    from coupler.checks import check_finite

    check_finite(name, values, t, step)


class Simulation:
    """Run a case to ``time.end`` through its participants and write the run folder.

    Parameters
    ----------
    case : coupler.case.Case
    out_dir : path
        The run folder (it exists; :func:`coupler.runner.run_case` makes it).
    fluid, dem : participant, optional
        Participants to use instead of those the case names (initialized here unless
        ``initialized``); pass None for a scene without that part.
    progress : bool or None
        Progress bar (None: only on a terminal).
    callbacks : sequence of callables
        Called with the simulation after every step.
    checkpoint : callable, optional
        Called with the simulation after each checkpoint is written.
    checkpoint_interval : float, optional
        Simulated seconds between checkpoints (default ``case.checkpoint_interval``; ``inf``: none).
        A checkpoint is taken at the first frame at or after each multiple of it.
    initialized : bool
        The given participants are already initialized.
    stop : callable, optional
        Called with the simulation after every step (after the callbacks); when it returns True the
        run writes a last frame (unless one was just written) and ends before ``time.end``.
    check_density : bool
        Refuse grains lighter than :data:`coupler.coupling.step.MIN_DENSITY_RATIO` times the fluid
        (default). False only for validation scenes whose stability the caller shows (ten Cate's
        sphere, density ratio 1.16, :func:`coupler.native.scenes.ten_cate_fall`).
    """

    def __init__(
        self,
        case: Any,
        out_dir: str | Path,
        *,
        fluid: FluidParticipant | None = None,
        dem: DemParticipant | None = None,
        progress: bool | None = None,
        callbacks: Sequence[Callable[[Simulation], None]] = (),
        checkpoint: Callable[[Simulation], None] | None = None,
        checkpoint_interval: float | None = None,
        initialized: bool = False,
        stop: Callable[[Simulation], bool] | None = None,
        check_density: bool = True,
    ) -> None:
        self.case = case
        self.stop = stop
        self.check_density = check_density
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.progress = progress
        self.callbacks = list(callbacks)
        self.checkpoint = checkpoint
        self.checkpoint_interval = case.checkpoint_interval if checkpoint_interval is None else checkpoint_interval
        self.checkpoint_seconds = 0.0
        self.checkpoints_written = 0
        coupled = case.has_fluid and case.has_grains
        if case.has_fluid and fluid is None:
            fluid = make_fluid(case, self.out, coupled)
        if case.has_grains and dem is None:
            dem = make_dem(case, self.out)
        self.fluid = fluid
        self.dem = dem
        self.coupling = None
        self.writer = None
        self.last_substeps = 0
        self.time = 0.0
        self.steps = 0
        self._initialized = initialized

    # ------------------------------------------------------------------ set-up
    @property
    def backend(self) -> str:
        fl = self.fluid.engine if self.fluid is not None else None
        de = self.dem.engine if self.dem is not None else None
        return f"{fl}+{de}" if fl and de else (fl or de or "")

    def _initialize(self) -> None:
        case = self.case
        if not self._initialized:
            if self.dem is not None:
                self.dem.initialize(case)
            if self.fluid is not None:
                self.fluid.initialize(case)
        if self.fluid is not None and self.dem is not None:
            from coupler.coupling.step import CoupledStep, check_density_ratio

            if self.check_density:
                check_density_ratio(case)
            self.coupling = CoupledStep(case, self.fluid, self.dem, force_model=case.coupling.force_model,
                                        reset=case.coupling.reset)

    # ------------------------------------------------------------------ time-step policy
    def fluid_dt(self) -> float:
        """The fluid's step now (s): fixed and checked, or adaptive (module docstring)."""
        case, fluid = self.case, self.fluid
        assert fluid is not None
        limit = fluid.stable_dt()
        tc = case.time
        if tc.dt is not None:
            if tc.dt > limit * (1.0 + 1e-9):
                raise CaseError(
                    f"{case.source_path}: time.dt: the fixed step {tc.dt:.4g} s exceeds the stable limit "
                    f"{limit:.4g} s (CFL {tc.cfl:g}) at t = {self.time:.4g} s"
                )
            return float(tc.dt)
        dt = limit
        if tc.max_dt is not None:
            dt = min(dt, tc.max_dt)
        if self.coupling is not None and self.coupling.n_bodies:
            vmax = float(np.abs(self.coupling.velocity[self.coupling.active]).max(initial=0.0))
            if vmax > 0.0:
                dt = min(dt, tc.cfl * self.coupling.min_spacing / vmax)
        return dt

    def coupled_dt(self, to_output: float) -> float:
        """A whole number of DEM steps within the fluid's limit and the time to the next output."""
        assert self.dem is not None
        h = self.dem.substep_dt()
        fixed = self.case.time.dem_substeps
        if not math.isfinite(h):
            dt = self.fluid_dt()
            return min(dt, to_output) if to_output > 1e-12 * dt else dt
        if fixed is not None:
            dt = fixed * h
            limit = self.fluid.stable_dt()
            if self.case.time.dt is None and dt > limit * (1.0 + 1e-9):
                raise CaseError(
                    f"{self.case.source_path}: time.dem_substeps: {fixed} DEM steps of {h:.4g} s = {dt:.4g} s exceed "
                    f"the fluid's stable step {limit:.4g} s at t = {self.time:.4g} s"
                )
            return dt
        k = max(1, int(math.floor(self.fluid_dt() / h * (1.0 + 1e-12))))
        left = max(1, int(math.ceil(to_output / h - 1e-6)))
        return min(k, left) * h

    # ------------------------------------------------------------------ output
    def _grain_series(self) -> dict[str, FloatArray]:
        dem = self.dem
        assert dem is not None
        out = {name: dem.read(name) for name in ("position", "quaternion", "velocity", "omega", "contact_force")}
        if self.coupling is not None:
            out["fluid_force"] = self.coupling.fluid_force
            out["fluid_torque"] = self.coupling.fluid_torque
        return out

    def _cell_fields(self) -> dict[str, FloatArray]:
        fluid = self.fluid
        assert fluid is not None
        out: dict[str, FloatArray] = {}
        for name in self.case.output.fields:
            if name == "velocity":
                out[name] = fluid.read("cell_velocity")
            elif name == "solid_fraction":
                if self.coupling is not None:
                    out[name] = np.array(self.coupling.map.cell_fraction(), copy=True)
                else:
                    out[name] = self._fluid_only_solid()
            else:
                out[name] = fluid.read(name)
        return out

    def _fluid_only_solid(self) -> FloatArray:
        lattice = self.fluid.cell_lattice()
        if self.case.bed is None:
            return np.zeros(lattice.shape)
        from coupler.coupling.solid_map import SolidMap, bed_from_case

        bed = bed_from_case(self.case)
        smap = SolidMap({"cell": lattice}, np.zeros(0), np.zeros(0, np.int64), np.zeros(0), bed=bed)
        smap.update(np.zeros((0, 3)))
        return smap.cell_fraction()

    def _open_output(self, writer: Any = None) -> None:
        from coupler.placement import initial_bodies
        from coupler.results import BodiesMeta, FluidMeta, PvdSeries, ResultsWriter

        case = self.case
        bodies = fluid = None
        feed = case.grains.feed if case.grains is not None else None
        #: a recirculating feed: bodies leave more than once, every exit goes to /exits
        self._recirculates = bool(self.dem is not None and feed is not None and feed.recirculate)
        if self.dem is not None:
            init = initial_bodies(case)
            bodies = BodiesMeta(init.diameter, init.class_index, init.class_names, init.mass)
            self._diameter = np.asarray(init.diameter, dtype=np.float64)
        self._fields = tuple(f for f in case.output.fields if f in CELL_FIELDS) if self.fluid is not None else ()
        if self.fluid is not None:
            lat = self.fluid.cell_lattice()
            self._cell_axes = [lat.axis(a) for a in range(3)]
            fluid = FluidMeta(*self._cell_axes, self._fields)
        self.writer = writer if writer is not None else ResultsWriter(
            self.out / "results.h5",
            backend=self.backend,
            case_toml=case.source_text,
            bodies=bodies,
            fluid=fluid,
            contacts=bool(case.output.contacts and self.dem is not None),
            exits=self._recirculates,
            attrs={"fluid_engine": self.fluid.engine if self.fluid else "",
                   "dem_engine": self.dem.engine if self.dem else ""},
        )
        self.pvd_grains = self.pvd_fluid = None
        self.vtk_dir = self.out / "vtk"
        if case.output.vtk:
            self.vtk_dir.mkdir(exist_ok=True)
            if self.dem is not None:
                self.pvd_grains = PvdSeries(self.vtk_dir / "grains.pvd")
                self._write_bed_vtk()
            if self.fluid is not None:
                self.pvd_fluid = PvdSeries(self.vtk_dir / "fluid.pvd")
        self._exited = np.zeros(self.dem.n_bodies if self.dem is not None else 0, dtype=bool)

    def _write_bed_vtk(self) -> None:
        if self.case.bed is None or self.case.bed.type == "flat":
            return
        from coupler.placement import fixed_bed_spheres
        from coupler.results import write_spheres_vtp

        centres, radii = fixed_bed_spheres(self.case)
        if len(radii):
            write_spheres_vtp(self.vtk_dir / "bed.vtp", centres, radii)

    def write_frame(self) -> None:
        """Append a frame at the current time (bodies, contacts, fluid snapshot, VTK)."""
        from coupler.results import write_rectilinear_vtr, write_spheres_vtp

        t, frame = self.time, self.writer.frames
        series: dict[str, FloatArray] = {}
        contacts = None
        if self.dem is not None:
            series = self._grain_series()
            for name, values in series.items():
                _finite(f"grain {name}", values, t, self.steps)
            if self.case.output.contacts:
                contacts = self.dem.read("contacts")
        fields = self._cell_fields() if self.fluid is not None else {}
        for name, values in fields.items():
            _finite(f"fluid {name}", values, t, self.steps)
        self.writer.write_frame(t, contacts=contacts, **series)
        if self.fluid is not None:
            self.writer.write_fluid(t, {k: fields[k] for k in self._fields})
        if self.pvd_grains is not None:
            dem = self.dem
            sb = dem.read("sphere_body")
            speed = np.linalg.norm(series["velocity"], axis=1)
            point = {"body": sb.astype(np.int64), "speed": speed[sb], "diameter": self._diameter[sb],
                     "velocity": series["velocity"][sb], "contact_force": series["contact_force"][sb],
                     "fluid_force": series.get("fluid_force", np.zeros_like(series["velocity"]))[sb]}
            path = write_spheres_vtp(self.vtk_dir / f"grains_{frame:05d}.vtp", dem.read("sphere_position"),
                                     dem.read("sphere_radius"), point)
            self.pvd_grains.add(t, path)
        if self.pvd_fluid is not None:
            lat = self.fluid.cell_lattice()
            nodes = [lat.axis(a)[0] - 0.5 * lat.spacing[a] + np.arange(lat.shape[a] + 1) * lat.spacing[a]
                     for a in range(3)]
            cells = {k: v for k, v in fields.items() if k in ("velocity", "pressure", "solid_fraction", "alpha_water")}
            path = write_rectilinear_vtr(self.vtk_dir / f"fluid_{frame:05d}.vtr", *nodes, cells)
            self.pvd_fluid.add(t, path)

    def _mark_exits(self) -> None:
        if self.dem is None or not len(self._exited):
            return
        exit_time = np.asarray(self.dem.read("exit_time"))
        now = np.isfinite(exit_time) & ~self._exited
        if now.any():
            for t_exit in np.unique(exit_time[now]):
                self.writer.mark_exit(np.nonzero(now & (exit_time == t_exit))[0], float(t_exit))
            self._exited |= now
        if self._recirculates:
            self.writer.log_exits(*self.dem.read("exit_events"))

    # ------------------------------------------------------------------ stepping
    def _step(self, to_output: float) -> float:
        """One step of the scene, at most ``to_output`` long (coupled: DEM steps to it); its dt."""
        if self.coupling is not None:
            dt = self.coupled_dt(to_output)
            self.coupling.step(dt)
            h = self.dem.substep_dt()
            self.last_substeps = int(round(dt / h)) if math.isfinite(h) else 1
        elif self.fluid is not None and self.fluid.own_clock:
            # the engine steps on its own clock to the output time (one advance per interval);
            # a fixed time.dt is still held to the fluid's limit at every output time
            if self.case.time.dt is not None:
                self.fluid_dt()
            dt = to_output
            self.fluid.advance(dt)
        elif self.fluid is not None:
            dt = self.fluid_dt()
            dt = min(dt, to_output) if to_output > 1e-12 * dt else dt
            self.fluid.advance(dt)
        else:
            assert self.dem is not None
            dt = to_output
            self.dem.advance(dt)
        self.steps += 1
        return dt

    def _align_dem(self, interval: float) -> None:
        """Make the output interval a whole number of DEM steps (the DEM step shortened)."""
        if self.dem is None:
            return
        h = self.dem.substep_dt()
        if math.isfinite(h):
            per = max(1, math.ceil(interval / h - 1e-9))
            if abs(interval / per - h) > 1e-15 * h:
                self.dem.set_substep_dt(interval / per)

    def run(self) -> dict[str, Any]:
        """Run to ``time.end``; returns the summary (also written by the runner to summary.json).

        The participants are finalized (external engines stopped) whatever happens.
        """
        try:
            self._start()
            self._open_output()
            self.write_frame()
            return self._loop()
        finally:
            self._close()

    def resume(self, state: dict[str, Any]) -> dict[str, Any]:
        """Continue from a checkpoint of :meth:`get_state` to ``time.end`` (appending to the run folder).

        The frames written after the checkpoint are dropped from ``results.h5`` and written again,
        so every frame is there once.
        """
        from coupler.results import ResultsWriter

        try:
            self._start()
            if self.fluid is not None:
                self.fluid.set_state(state["fluid"])
            if self.dem is not None:
                self.dem.set_state(state["dem"])
            if self.coupling is not None:
                self.coupling.set_state(state["coupling"])
            self.time, self.steps = float(state["time"]), int(state["steps"])
            self._max_speed = float(state["max_speed"])
            self._open_output(ResultsWriter.reopen(self.out / "results.h5", int(state["frames"]),
                                                   int(state["fluid_frames"]), self.time))
            self._exited[:] = state["exited"]
            for pvd, entries in ((self.pvd_grains, state["pvd_grains"]), (self.pvd_fluid, state["pvd_fluid"])):
                if pvd is not None:
                    pvd.entries = [tuple(e) for e in entries]
            return self._loop()
        finally:
            self._close()

    def get_state(self) -> dict[str, Any]:
        """A checkpoint of the whole run now (right after a frame): clock, output, every engine.

        No random state evolves during a run (placement draws its seeds before the first step),
        so none is kept.
        """
        return {
            "format": CHECKPOINT_FORMAT,
            "case_toml": self.case.source_text,
            "time": self.time,
            "steps": self.steps,
            "frames": self.writer.frames,
            "fluid_frames": self.writer.fluid_frames,
            "exited": self._exited.copy(),
            "max_speed": self._max_speed,
            "pvd_grains": list(self.pvd_grains.entries) if self.pvd_grains is not None else [],
            "pvd_fluid": list(self.pvd_fluid.entries) if self.pvd_fluid is not None else [],
            "fluid": self.fluid.get_state() if self.fluid is not None else None,
            "dem": self.dem.get_state() if self.dem is not None else None,
            "coupling": self.coupling.get_state() if self.coupling is not None else None,
        }

    def _start(self) -> None:
        self._started_wall = wallclock.perf_counter()
        self._max_speed = 0.0
        self._initialize()
        self.end = float(self.case.time.end)
        self.interval = float(self.case.output_interval)
        self._align_dem(self.interval)
        # a fixed step above a limit is refused before anything is written
        if self.coupling is not None:
            self.coupled_dt(self.interval)
        elif self.fluid is not None:
            self.fluid_dt()

    def _close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        for part in (self.fluid, self.dem):
            if part is not None:
                part.finalize()

    def _loop(self) -> dict[str, Any]:
        case, end, interval = self.case, self.end, self.interval
        n_frames = max(1, int(round(end / interval)))
        outputs = [min(end, j * interval) for j in range(1, n_frames + 1)]
        if outputs[-1] < end * (1 - 1e-12):
            outputs.append(end)
        k_out = 0
        while k_out < len(outputs) and outputs[k_out] <= self.time + 1e-9 * interval:
            k_out += 1
        ckpt_every = self.checkpoint_interval
        next_checkpoint = None
        if ckpt_every is not None:
            next_checkpoint = (math.floor(self.time / ckpt_every + 1e-9) + 1) * ckpt_every
        bar = None
        show = sys.stderr.isatty() if self.progress is None else self.progress
        if show:
            from tqdm import tqdm

            bar = tqdm(total=end, initial=self.time, unit="s", desc=case.name,
                       bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} s [{elapsed}<{remaining}] {postfix}")
        loop_started = wallclock.perf_counter()
        steps_before = self.steps
        h = self.dem.substep_dt() if (self.dem is not None and self.fluid is None) else math.nan
        try:
            while k_out < len(outputs):
                target = outputs[k_out]
                if self.fluid is None and math.isfinite(h):
                    # DEM only: whole DEM steps to the output time in one call
                    n = max(1, int(round((target - self.time) / h)))
                    self.dem.advance(n * h)
                    self.steps += n
                    self.time = float(self.dem.time)
                else:
                    dt = self._step(target - self.time)
                    if self.coupling is not None:
                        self.time = self.coupling.time
                    elif self.fluid is not None:
                        self.time = float(self.fluid.time)
                    else:
                        self.time += dt
                self._mark_exits()
                for callback in self.callbacks:
                    callback(self)
                self._track_speed()
                stopping = self.stop is not None and bool(self.stop(self))
                written = False
                if self.time >= target - 1e-9 * interval:
                    self.write_frame()
                    written = True
                    k_out += 1
                    while k_out < len(outputs) and outputs[k_out] <= self.time + 1e-9 * interval:
                        k_out += 1
                    if next_checkpoint is not None and self.time >= next_checkpoint * (1 - 1e-9) \
                            and k_out < len(outputs) and not stopping:
                        self.write_checkpoint()
                        next_checkpoint = (math.floor(self.time / ckpt_every + 1e-9) + 1) * ckpt_every
                if stopping:
                    if not written:
                        self.write_frame()
                    break
                if bar is not None:
                    wall = wallclock.perf_counter() - loop_started
                    bar.n = min(self.time, end)
                    bar.set_postfix_str(self._progress_text(wall, self.steps - steps_before), refresh=True)
        except CaseError:
            raise
        except CouplerError as exc:
            raise type(exc)(f"{exc}; {self.writer.frames} frames up to the failure are in {self.out / 'results.h5'}") \
                from None
        finally:
            if bar is not None:
                bar.close()
        loop_wall = wallclock.perf_counter() - loop_started
        if ckpt_every is not None and math.isfinite(ckpt_every):
            self.write_checkpoint()  # so that a finished run can be continued to a later time.end
        return self._summary(wallclock.perf_counter() - self._started_wall, loop_wall, self.steps - steps_before)

    def _track_speed(self) -> None:
        if self.dem is None or not self.dem.n_bodies:
            return
        vel = self.coupling.velocity if self.coupling is not None else None
        if vel is None and self.fluid is None:
            vel = self.dem.read("velocity")
        if vel is not None:
            _finite("grain velocity", vel, self.time, self.steps)
            self._max_speed = max(self._max_speed, float(np.linalg.norm(vel, axis=1).max()))

    # ------------------------------------------------------------------ checkpoints
    def write_checkpoint(self) -> Path:
        """Write :meth:`get_state` atomically to ``checkpoints/`` (write, then rename); keep the last two."""
        import pickle

        folder = self.out / "checkpoints"
        folder.mkdir(exist_ok=True)
        path = folder / f"checkpoint_{self.writer.frames:06d}.pkl"
        tmp = path.with_suffix(".tmp")
        started = wallclock.perf_counter()
        with open(tmp, "wb") as fh:
            pickle.dump(self.get_state(), fh, protocol=pickle.HIGHEST_PROTOCOL)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        for old in sorted(folder.glob("checkpoint_*.pkl"))[:-CHECKPOINTS_KEPT]:
            old.unlink()
        self.checkpoint_seconds += wallclock.perf_counter() - started
        self.checkpoints_written += 1
        if self.checkpoint is not None:
            self.checkpoint(self)
        return path

    def _progress_text(self, wall: float, steps: int) -> str:
        text = f"steps/s={steps / max(wall, 1e-9):.3g}"
        if self.coupling is not None and self.coupling.n_bodies:
            speed = np.linalg.norm(self.coupling.velocity, axis=1)
            text += f" fast={int(np.sum(speed > FAST_GRAIN_SPEED))}"
        return text

    def _summary(self, wall: float, loop_wall: float, loop_steps: int) -> dict[str, Any]:
        summary: dict[str, Any] = {
            "backend": self.backend,
            "steps": self.steps,
            "time": self.time,
            "end_time": self.time,
            "frames": self.writer.frames,
            "fluid_frames": self.writer.fluid_frames,
            "wall_s": wall,
            "loop_wall_s": loop_wall,
            "checkpoints": self.checkpoints_written,
            "checkpoint_s": self.checkpoint_seconds,
        }
        if self.dem is not None:
            vel = self.dem.read("velocity")
            speed = np.linalg.norm(vel, axis=1) if len(vel) else np.zeros(0)
            summary.update(
                bodies=int(self.dem.n_bodies),
                exited=int(self._exited.sum()),
                max_speed=float(speed.max()) if len(speed) else 0.0,
                peak_speed=self._max_speed,
                fast_grains=int(np.sum(speed > FAST_GRAIN_SPEED)),
            )
            summary.update(self.dem.diagnostics())
        if self.fluid is not None:
            summary.update({f"fluid_{k}" if k in summary else k: v for k, v in self.fluid.diagnostics().items()})
            cells = self.fluid.cell_lattice().size
            summary["cells"] = cells
            summary["cell_steps_per_second"] = cells * loop_steps / loop_wall if loop_wall > 0 else float("nan")
        if self.coupling is not None:
            summary["substeps"] = self.last_substeps
        return summary


def run(case: Any, out_dir: str | Path, **options: Any) -> dict[str, Any]:
    """Run ``case`` into the existing folder ``out_dir`` (see :class:`Simulation`)."""
    return Simulation(case, out_dir, **options).run()
