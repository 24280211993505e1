"""Bad inputs through the real CLI: exit 2 (3 for a missing external code), one stderr line naming
the key or path, no traceback, and no file outside ``--out`` changed (listing before and after).

Each input is what a careless or hostile user types; every refusal here is validation-level
(nothing is simulated), so the whole folder stays fast.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from reliability_helpers import listing, run_cli

from coupler.rundir import MARKER, RunLock

PAIR = "cases/collision_pair.toml"
POUR = "cases/bed_pour.toml"
DAM = "cases/dam_break.toml"
CHANNEL = "cases/open_channel.toml"
BAD = "cases/bad.toml"


@dataclass
class Bad:
    id: str
    argv: list[str]
    needles: tuple[str, ...]
    code: int = 2
    edit: tuple[str, str, str] | None = None  # (source case, old text, new text) -> cases/bad.toml
    prepare: Callable[[Path], None] | None = None
    out: str | None = None  # the --out of the command (its contents may change)
    keep: tuple[str, ...] = field(default=())  # files that must still hold their text afterwards
    ran: bool = False  # a failure during the run, which keeps its run folder (what was written), not a refusal


def validate(case: str, *sets: str) -> list[str]:
    return ["validate", case, *(item for s in sets for item in ("--set", s))]


def run(case: str, out: str = "runs/x", *sets: str, force: bool = False) -> list[str]:
    argv = ["run", case, "--out", out, *(item for s in sets for item in ("--set", s))]
    return [*argv, "--force"] if force else argv


def _symlink(work: Path) -> None:
    (work / "runs").mkdir()
    (work / "link").symlink_to(work / "runs")


def _marked_locked(work: Path) -> None:
    folder = work / "busy"
    folder.mkdir()
    (folder / MARKER).write_text("{}\n")
    (folder / "results.h5").write_text("a running job's frames")
    _LOCKS.append(RunLock(folder).acquire())


def _marked(work: Path) -> None:
    folder = work / "old"
    folder.mkdir()
    (folder / MARKER).write_text("{}\n")
    (folder / "results.h5").write_text("an earlier run")


def _dir_as_case(work: Path) -> None:
    (work / "dir.toml").mkdir()


def _binary_case(work: Path) -> None:
    (work / "binary.toml").write_bytes(b"\xff\xfe\x00garbage")


def _repairable(work: Path) -> None:
    (work / "done").mkdir()


def _run_without_checkpoint(work: Path) -> None:
    folder = work / "stopped"
    folder.mkdir()
    (folder / MARKER).write_text("{}\n")
    (folder / "case.toml").write_text((work / PAIR).read_text())


def _run_without_grains(work: Path) -> None:
    from coupler.results import ResultsWriter

    (work / "fluidrun").mkdir()
    ResultsWriter(work / "fluidrun" / "results.h5", backend="native", case_toml="").close()


def _unreadable_run(work: Path) -> None:
    (work / "brokenrun").mkdir()
    (work / "brokenrun" / "results.h5").write_text("not HDF5")


def _fluid_run_and_csv(text: str) -> Callable[[Path], None]:
    def prepare(work: Path) -> None:
        _run_without_grains(work)
        (work / "meas.csv").write_text(text)
    return prepare


def _run_with_checkpoint(state: object) -> Callable[[Path], None]:
    def prepare(work: Path) -> None:
        import pickle

        _run_without_checkpoint(work)
        (work / "stopped" / "checkpoints").mkdir()
        (work / "stopped" / "checkpoints" / "checkpoint_000001.pkl").write_bytes(pickle.dumps(state))
    return prepare


def _marker_folder(work: Path) -> None:
    """A run folder with a complete checkpoint whose marker is a folder (cannot be opened for the lock)."""
    from coupler.simulation import CHECKPOINT_FORMAT, CHECKPOINT_KEYS

    text = (work / PAIR).read_text()
    state: dict = {key: None for key in CHECKPOINT_KEYS}
    state.update(format=CHECKPOINT_FORMAT, case_toml=text, time=0.0, frames=0)
    _run_with_checkpoint(state)(work)
    (work / "stopped" / MARKER).unlink()
    (work / "stopped" / MARKER).mkdir()


def _from_pair_run(old: str, new: str) -> Callable[[Path], None]:
    """A real short run of the collision pair (``pairrun``, about 1.5 s with the numba cache warm) and
    cases/bad.toml taking its grains (``grains.initial``) with ``old`` replaced by ``new`` in its classes."""
    def prepare(work: Path) -> None:
        from coupler.cli import main

        assert main(["run", PAIR, "--out", "pairrun", "--set", "time.end=0.0002", "--set", "output.interval=0.0001",
                     "--set", "output.vtk=false"]) == 0
        head, rest = (work / PAIR).read_text().split("[[grains.bodies]]", 1)
        text = head.replace('placement = "explicit"\n', 'initial = { run = "../pairrun" }\n') + rest[rest.index(
            "[contact]"):]
        assert old in text
        (work / BAD).write_text(text.replace(old, new))
    return prepare


def _symlink_loop(work: Path) -> None:
    (work / "loop").symlink_to("loop")


_LOCKS: list[RunLock] = []

BAD_INPUTS = [
    # ------------------------------------------------------------ non-finite numbers (file and --set)
    Bad("upper-inf-file", validate(BAD), ("bad.toml:6", "domain.upper[0]", "finite"),
        edit=(PAIR, "upper = [0.4, 0.2, 0.2]", "upper = [inf, 0.2, 0.2]")),
    Bad("time-end-inf", validate(PAIR, "time.end=inf"), ("time.end", "finite")),
    Bad("time-end-nan-file", validate(BAD), ("time.end", "finite"), edit=(PAIR, "end = 0.04", "end = nan")),
    Bad("water-density-inf", validate(DAM, "fluids.water.density=inf"), ("fluids.water.density", "finite")),
    Bad("water-viscosity-nan", validate(DAM, "fluids.water.viscosity=nan"), ("fluids.water.viscosity", "finite")),
    Bad("grain-velocity-nan", validate(POUR, "grains.initial_velocity=[nan, 0.0, 0.0]"),
        ("grains.initial_velocity[0]", "finite")),
    Bad("body-velocity-inf-file", validate(BAD), ("grains.bodies[0].velocity[0]", "finite"),
        edit=(PAIR, "velocity = [1.0, 0.0, 0.0]", "velocity = [inf, 0.0, 0.0]")),
    Bad("gravity-nan", validate(PAIR, "domain.gravity=[0.0, 0.0, nan]"), ("domain.gravity[2]", "finite")),
    Bad("gravity-minus-inf-run", run(PAIR, "runs/g", "domain.gravity=[0.0, 0.0, -inf]"),
        ("domain.gravity[2]", "finite"), out="runs/g"),
    Bad("stiffness-inf", validate(PAIR, "contact.normal_stiffness=inf"), ("contact.normal_stiffness", "finite")),
    Bad("fluid-velocity-nan", validate(DAM, "fluid.initial_velocity=[nan, 0.0, 0.0]"),
        ("fluid.initial_velocity[0]", "finite")),
    Bad("cell-size-inf", validate(DAM, "domain.cell_size=inf"), ("domain.cell_size", "finite")),
    Bad("interval-nan", validate(DAM, "output.interval=nan"), ("output.interval", "finite")),
    Bad("inflow-velocity-inf", validate(CHANNEL, "boundaries.x_min.velocity=inf"),
        ("boundaries.x_min.velocity", "finite")),
    Bad("diameter-minus-inf", validate(POUR, "grains.classes[0].diameter=-inf"),
        ("grains.classes[0].diameter", "finite")),
    Bad("fixed-dt-nan", validate(DAM, "time.dt=nan"), ("time.dt", "finite")),
    Bad("friction-inf", validate(PAIR, "contact.friction=inf"), ("contact.friction", "finite")),
    Bad("max-velocity-inf", validate(DAM, "fluid.max_velocity=inf"), ("fluid.max_velocity", "finite")),
    Bad("hydrograph-inf", validate(CHANNEL, 'boundaries.x_min={type="inflow", depth=0.1, '
                                            "hydrograph=[[0.0, 0.1], [1.0, inf]]}"),
        ("boundaries.x_min.hydrograph[1][1]", "finite")),
    # ------------------------------------------------------------ counts and sizes beyond this machine
    Bad("count-int64-max", validate(POUR, f"grains.count={2**63 - 1}"), ("grains.count", "this machine allows")),
    Bad("count-float", validate(POUR, "grains.count=1e20"), ("grains.count", "must be an integer")),
    Bad("count-beyond-int64", validate(POUR, "grains.count=99999999999999999999"),
        ("grains.count", "64-bit")),
    Bad("iterations-beyond-int64", validate(DAM, f"fluid.pressure_max_iterations={2**64}"),
        ("fluid.pressure_max_iterations", "64-bit")),
    Bad("fine-grid-memory", validate(DAM, "domain.cell_size=0.00005"), ("domain.cell_size", "cells")),
    Bad("huge-grid-run", run(DAM, "runs/huge", "domain.cell_size=0.00005"), ("domain.cell_size", "needs about"),
        out="runs/huge"),
    Bad("stiffness-1e300-run", run(PAIR, "runs/stiff", "contact.normal_stiffness=1e300"),
        ("contact.normal_stiffness", "steps"), out="runs/stiff"),
    Bad("bed-layers", validate(CHANNEL, "bed.layers=11"), ("bed.layers", "<= 10")),
    # ------------------------------------------------------------ frame limit
    Bad("interval-1e-9", validate(DAM, "output.interval=1e-9"), ("output.interval", "output.max_frames")),
    Bad("interval-1e-5", run(DAM, "runs/frames", "output.interval=1e-5"), ("output.interval", "3e+04 frames"),
        out="runs/frames"),
    Bad("max-frames-zero", validate(DAM, "output.max_frames=0"), ("output.max_frames", ">= 1")),
    Bad("max-frames-lowered", validate(DAM, "output.max_frames=10"), ("output.interval", "max_frames = 10")),
    # ------------------------------------------------------------ regions and beds outside the domain
    Bad("water-region-outside", validate(DAM, "fluid.water_region={lower=[5.0, 0.0, 0.0], upper=[6.0, 0.005, 0.2]}"),
        ("fluid.water_region", "outside the domain")),
    Bad("water-region-above-file", validate(BAD), ("bad.toml:11", "fluid.water_region", "z range"),
        edit=(DAM, "upper = [0.1, 0.005, 0.2]", "upper = [0.1, 0.005, 3.0]")),
    Bad("bed-above-domain", validate(DAM, 'bed.type="flat"', "bed.elevation=1.0"), ("bed.elevation", "domain height")),
    Bad("bed-below-domain", validate(DAM, 'bed.type="flat"', "bed.elevation=-0.5"), ("bed.elevation",)),
    Bad("bed-thicker-than-domain", validate(CHANNEL, "bed.grain_diameter=0.25"), ("bed.elevation", "0..0.25")),
    Bad("grain-region-outside", validate(POUR, "grains.region={lower=[2.0, 0.0, 0.0], upper=[3.0, 0.5, 1.0]}"),
        ("grains.region", "outside the domain")),
    # ------------------------------------------------------------ strings that could reach engine inputs
    Bad("name-newline-shell", validate(PAIR, 'name="pair\\nshell touch /tmp/owned"'), ("name", "letters, digits")),
    Bad("name-macro", validate(PAIR, 'name="${HOME}"'), ("name", "letters, digits")),
    Bad("name-include", validate(PAIR, 'name="#include \\"/etc/passwd\\""'), ("name",)),
    Bad("name-quote", validate(PAIR, "name=\"a'b\""), ("name",)),
    Bad("name-empty", validate(PAIR, 'name=""'), ("name",)),
    Bad("name-too-long", validate(PAIR, f'name="{"a" * 65}"'), ("name",)),
    Bad("name-ampersand-file", validate(BAD), ("bad.toml:1", "name"), edit=(PAIR, 'name = "collision_pair"',
                                                                             'name = "pair &"')),
    Bad("class-name-newline", validate(PAIR, 'grains.classes[0].name="D50\\nrun 1"'), ("grains.classes[0].name",)),
    Bad("body-class-semicolon", validate(PAIR, 'grains.bodies[0].class="D50; shell ls"'),
        ("grains.bodies[0].class",)),
    Bad("description-newline", validate(PAIR, 'description="one\\nshell touch x"'), ("description", "one line")),
    Bad("description-bell", validate(PAIR, 'description="ring \\u0007"'), ("description",)),
    Bad("description-too-long", validate(PAIR, f'description="{"x" * 2001}"'), ("description", "2000")),
    # ------------------------------------------------------------ --out that must never be written or replaced
    Bad("out-empty", ["run", PAIR, "--out", "", "--force"], ("--out", "empty run folder name")),
    Bad("out-cwd", ["run", PAIR, "--out", ".", "--force"], ("current directory", "a run needs a folder of its own")),
    Bad("out-parent-of-cwd", ["run", PAIR, "--out", "..", "--force"], ("parent of the current directory",)),
    Bad("out-case-folder", ["run", "proj/case.toml", "--out", "proj", "--force"], ("proj", "case file"),
        keep=("proj/thesis_chapter.txt",)),
    Bad("out-parent-of-case", ["run", "cases/sub/c.toml", "--out", "cases", "--force"], ("cases", "parent of"),
        prepare=lambda w: ((w / "cases" / "sub").mkdir(), (w / "cases" / "sub" / "c.toml").write_text(
            (w / PAIR).read_text()))),
    Bad("out-regular-file", run(PAIR, "notes.txt", force=True), ("notes.txt", "--out exists and is not a folder"),
        keep=("notes.txt",)),
    Bad("out-symlink", run(PAIR, "link", force=True), ("link", "--out is a symlink"), prepare=_symlink),
    Bad("out-user-folder-forced", run(PAIR, "proj", force=True), ("proj", MARKER),
        keep=("proj/thesis_chapter.txt", "proj/case.toml")),
    Bad("out-run-folder-unforced", run(PAIR, "old"), ("old", "--force"), prepare=_marked, keep=("old/results.h5",)),
    Bad("out-locked", run(PAIR, "busy", force=True), ("busy", f"pid {os.getpid()}"), prepare=_marked_locked,
        keep=("busy/results.h5",)),
    Bad("out-through-file", run(PAIR, "notes.txt/run"), ("notes.txt/run", "Not a directory")),
    Bad("out-name-too-long", run(PAIR, "r" * 300), ("r" * 20, "--out cannot be used", "too long")),
    Bad("out-under-proc", run(PAIR, "/proc/coupler-run"), ("/proc/coupler-run", "cannot create the run folder")),
    Bad("out-symlink-loop", run(PAIR, "loop/x"), ("loop/x", "--out cannot be resolved"), prepare=_symlink_loop),
    # ------------------------------------------------------------ run-time refusals: nothing left behind
    Bad("overlap", run(PAIR, "runs/overlap", "grains.bodies[1].position=[0.16, 0.1, 0.1]"), ("overlap",),
        out="runs/overlap"),
    Bad("body-outside", run(PAIR, "runs/outside", "grains.bodies[1].position=[3.0, 0.1, 0.1]"),
        ("grains.bodies[1].position", "outside"), out="runs/outside"),
    Bad("body-in-bed", run(PAIR, "runs/wall", 'bed.type="flat"', "bed.elevation=0.09"),
        ("grains", "start inside a wall"), out="runs/wall"),
    Bad("fft-with-free-surface", run(DAM, "runs/fft", 'fluid.pressure_solver="fft"'),
        ("cases/dam_break.toml: fluid.pressure_solver", "uniform density"), out="runs/fft"),
    Bad("multigrid-not-converging", run(DAM, "mg", 'fluid.pressure_solver="multigrid"',
                                        "fluid.pressure_max_iterations=1", "time.end=0.002", "output.interval=0.001"),
        ("multigrid-CG did not reach", "fluid.pressure_max_iterations"), out="mg", ran=True),
    Bad("foam-bed-over-outflow-floor", run(DAM, "runs/bedfloor", 'coupling.fluid="openfoam"', 'bed.type="flat"',
                                           "bed.elevation=0.01", 'boundaries.z_min={type="outflow"}'),
        ("boundaries.z_min: a fixed bed needs a wall floor, not outflow",), out="runs/bedfloor"),
    Bad("foam-periodic-free-surface-driven", run(DAM, "runs/drive", 'coupling.fluid="openfoam"',
                                                 'boundaries.x_min={type="periodic"}',
                                                 'boundaries.x_max={type="periodic"}',
                                                 "fluid.driving_acceleration=[0.1, 0.0, 0.0]"),
        ("fluid.driving_acceleration", "stock interFoam has no density-weighted body force"), out="runs/drive"),
    Bad("periodic-box-below-two-cutoffs", run(PAIR, "runs/short", 'boundaries.x_min={type="periodic"}',
                                              'boundaries.x_max={type="periodic"}', "domain.upper=[0.05, 0.2, 0.2]",
                                              "grains.bodies[0].position=[0.01, 0.1, 0.1]",
                                              "grains.bodies[1].position=[0.03, 0.1, 0.1]"),
        ("domain: periodic length 0.05 m along x", "is below twice the contact cutoff"), out="runs/short"),
    Bad("dem-dt-too-large", run(PAIR, "runs/dt", "time.dem_dt=0.001"), ("time.dem_dt", "t_c/20"), out="runs/dt"),
    # ------------------------------------------------------------ refusals of the case loader and --set
    Bad("set-no-equals", validate(PAIR, "time.end"), ("--set time.end", "KEY=VALUE")),
    Bad("set-empty-key", validate(PAIR, "=3"), ("--set =3", "empty key")),
    Bad("set-malformed-path", validate(PAIR, "time..end=1"), ("malformed key path",)),
    Bad("set-no-list-item", validate(PAIR, "grains.classes[5].diameter=0.1"), ("grains.classes[5]", "no such list")),
    Bad("set-not-a-table", validate(PAIR, "name.x=1"), ("name", "not a table")),
    Bad("set-not-a-table-inside", validate(PAIR, "domain.upper[0].x.y=1"), ("domain.upper[0]", "is not a table")),
    Bad("set-no-list-item-last", validate(PAIR, "grains.classes[5]=1"), ("grains.classes[5]", "no such list item")),
    Bad("no-case-file", validate("cases/none.toml"), ("cases/none.toml", "no such case file")),
    Bad("case-is-folder", validate("dir.toml"), ("dir.toml", "cannot read"), prepare=_dir_as_case),
    Bad("case-binary", validate("binary.toml"), ("binary.toml", "cannot read"), prepare=_binary_case),
    Bad("toml-syntax", validate(BAD), ("bad.toml", "TOML syntax"), edit=(PAIR, "[time]", "[time")),
    Bad("unknown-key", validate(PAIR, "time.ends=1.0"), ("time.ends", "unknown key")),
    Bad("missing-key-file", validate(BAD), ("bad.toml", "time.end", "required"), edit=(PAIR, "end = 0.04", "")),
    Bad("inflow-two-values", validate(CHANNEL, "boundaries.x_min.discharge=0.1"),
        ("boundaries.x_min", "exactly one of")),
    Bad("hydrograph-decreasing", validate(CHANNEL, 'boundaries.x_min={type="inflow", depth=0.1, '
                                                   "hydrograph=[[1.0, 0.1], [0.5, 0.2]]}"), ("increasing time",)),
    Bad("periodic-one-side", validate(DAM, 'boundaries.x_min={type="periodic"}'), ("x_min and x_max",)),
    Bad("atmosphere-floor", validate(DAM, 'boundaries.z_min={type="atmosphere"}'), ("z_min cannot be atmosphere",)),
    Bad("bed-grains-no-diameter", validate(DAM, 'bed.type="grains"'), ("bed", "grain_diameter")),
    Bad("axes-missing", validate(POUR, 'grains.classes[0].shape="axes"'), ("grains.classes[0]", "needs axes")),
    Bad("axes-order", validate(POUR, 'grains.classes[0].shape="axes"', "grains.classes[0].axes=[0.5, 1.0, 0.2]"),
        ("a >= b >= c",)),
    Bad("spheres-missing", validate(POUR, 'grains.classes[0].shape="spheres"'), ("needs spheres",)),
    Bad("class-names-unique", validate(POUR, 'grains.classes[1].name="D40"'), ("unique",)),
    Bad("explicit-with-count", validate(PAIR, "grains.count=3"), ("placement 'explicit' takes no count",)),
    Bad("body-unknown-class", validate(PAIR, 'grains.bodies[0].class="D90"'), ("body class 'D90'",)),
    Bad("count-and-height", validate(POUR, "grains.packing_height=0.2"), ("exactly one of count",)),
    Bad("quaternion-not-unit", validate(PAIR, "grains.bodies[0].quaternion=[1.0, 1.0, 0.0, 0.0]"),
        ("grains.bodies[0]", "quaternion must be unit")),
    Bad("free-surface-no-water", validate(BAD), ("a free surface needs water_depth",),
        edit=(DAM, "water_region = { lower = [0.0, 0.0, 0.0], upper = [0.1, 0.005, 0.2] }", "")),
    Bad("water-depth-too-deep", validate(CHANNEL, "fluid.water_depth=0.5"), ("fluid.water_depth", "domain height")),
    Bad("interval-beyond-end", validate(PAIR, "output.interval=1.0"), ("output.interval", "exceeds time.end")),
    Bad("box-not-whole-cells", validate(PAIR, "domain.cell_size=0.03"), ("domain", "whole number of cells")),
    Bad("box-inverted", validate(PAIR, "domain.lower=[1.0, 0.0, 0.0]"), ("domain", "must be > lower")),
    Bad("outflow-with-free-surface-inflow", validate(CHANNEL, 'boundaries.x_min={type="inflow", velocity=1.0}'),
        ("boundaries.x_min", "needs depth")),
    Bad("no-scene", validate(BAD), ("bad.toml", "needs [fluid], [grains]"), prepare=lambda w: (w / BAD).write_text(
        'name = "empty"\n[domain]\nupper = [1.0, 1.0, 1.0]\ncell_size = 0.1\n[time]\nend = 1.0\n')),
    # ------------------------------------------------------------ other verbs
    Bad("new-unknown-template", ["new", "no_such_case", "fresh"], ("no_such_case", "unknown template")),
    Bad("new-into-file", ["new", "dam_break", "notes.txt"], ("notes.txt", "exists and is not a folder"),
        keep=("notes.txt",)),
    Bad("new-into-user-folder", ["new", "dam_break", "proj"], ("proj", "folder exists and is not empty"),
        keep=("proj/case.toml",)),
    Bad("grains-no-grains", ["grains", DAM], ("grains", "this case has no grains")),
    Bad("repair-no-results", ["repair", "done"], ("done/results.h5", "no results file"), prepare=_repairable),
    Bad("run-without-case-or-out", ["run"], ("give a case file and --out RUN_DIR",)),
    Bad("resume-with-a-case", ["run", PAIR, "--resume", "done"], ("--resume RUN_DIR takes no case file",),
        prepare=_repairable),
    Bad("resume-not-a-run", ["run", "--resume", "done"], ("done", "not a run folder (no case.toml)"),
        prepare=_repairable),
    # ------------------------------------------------------------ run-time refusals of placement and writers
    Bad("region-smaller-than-a-grain", run(POUR, "runs/region", "grains.region={lower=[0.0, 0.0, 0.0], "
                                                               "upper=[0.01, 0.01, 0.01]}", "time.end=0.001",
                                           "output.interval=0.001"),
        ("grains.region", "does not fit the region"), out="runs/region"),
    Bad("too-many-grains-for-region", run(POUR, "runs/many", "grains.count=3000", "time.end=0.001",
                                          "output.interval=0.001"),
        ("grains.count", "could not place 3000 grains", "enlarge grains.region"), out="runs/many"),
    Bad("initial-run-with-count", validate(POUR, 'grains.initial={run="old"}'),
        ("grains", "grains.initial takes the grains of an earlier run")),
    Bad("restitution-above-one", validate(PAIR, "contact.restitution=1.5"), ("contact.restitution", "<= 1")),
    Bad("friction-negative", validate(PAIR, "contact.friction=-0.1"), ("contact.friction", ">= 0")),
    Bad("engine-unknown", validate(DAM, 'coupling.fluid="foo"'), ("coupling.fluid", "'native' or 'openfoam'")),
    Bad("resume-without-checkpoint", ["run", "--resume", "stopped"], ("stopped/checkpoints", "no complete checkpoint"),
        prepare=_run_without_checkpoint, keep=("stopped/case.toml",)),
    Bad("resume-other-checkpoint-format", ["run", "--resume", "stopped"],
        ("stopped/checkpoints/checkpoint_000001.pkl", "checkpoint format -1 is not"),
        prepare=_run_with_checkpoint({"format": -1}), keep=("stopped/case.toml",)),
    Bad("resume-checkpoint-not-a-dict", ["run", "--resume", "stopped"], ("checkpoint_000001.pkl", "format list"),
        prepare=_run_with_checkpoint([1, 2]), keep=("stopped/case.toml",)),
    Bad("resume-checkpoint-incomplete", ["run", "--resume", "stopped"],
        ("checkpoint_000001.pkl", "not a complete checkpoint (lacks case_toml, time"),
        prepare=_run_with_checkpoint({"format": 1}),
        keep=("stopped/case.toml",)),
    Bad("resume-marker-is-a-folder", ["run", "--resume", "stopped"], (MARKER, "cannot open the run marker"),
        prepare=_marker_folder, keep=("stopped/case.toml",)),
    # ------------------------------------------------------------ compare: measurement files
    Bad("measurements-missing", ["compare", "fluidrun", "--measurements", "none.csv"],
        ("none.csv", "No such file"), prepare=_run_without_grains),
    Bad("measurements-not-a-number", ["compare", "fluidrun", "--measurements", "meas.csv"],
        ("meas.csv:2", "could not convert"), prepare=_fluid_run_and_csv("t,quantity,value\nabc,front,1.0\n")),
    Bad("measurements-no-quantity-column", ["compare", "fluidrun", "--measurements", "meas.csv"],
        ("meas.csv", "measurement CSV lacks the column(s) ['quantity']"),
        prepare=_fluid_run_and_csv("t,value\n0.0,1.0\n")),
    Bad("measurement-unknown-quantity", ["compare", "fluidrun", "--measurements", "meas.csv"],
        ("measurement quantity 'body7.q' unknown",), prepare=_fluid_run_and_csv("t,quantity,value\n0.0,body7.q,1\n")),
    Bad("compare-tolerance-negative", ["compare", "fluidrun", "fluidrun", "--tolerance", "-1"],
        ("--tolerance must be >= 0",), prepare=_run_without_grains),
    Bad("compare-one-run", ["compare", "fluidrun"], ("give two or more run folders",), prepare=_run_without_grains),
    Bad("report-no-results", ["report", "norun"], ("norun", "no results.h5")),
    Bad("initial-run-missing", run(BAD, "runs/init", "time.end=0.001", "output.interval=0.001"),
        ("grains.initial.run", "does not exist"), edit=(POUR, "count = 1000", 'initial = { run = "../norun" }'),
        out="runs/init"),
    Bad("initial-run-missing-validate", validate(BAD), ("grains.initial.run", "does not exist"),
        edit=(POUR, "count = 1000", 'initial = { run = "../norun" }')),
    Bad("initial-run-without-grains", run(BAD, "runs/init", "time.end=0.001", "output.interval=0.001"),
        ("grains.initial.run", "holds no grain frames"), prepare=_run_without_grains, out="runs/init",
        edit=(POUR, "count = 1000", 'initial = { run = "../fluidrun" }')),
    Bad("initial-run-other-class", run(BAD, "runs/init"), ("grains.classes: the run's class 'D50' is not a class",),
        prepare=_from_pair_run('name = "D50"', 'name = "D40"'), out="runs/init"),
    Bad("initial-run-class-changed", run(BAD, "runs/init"),
        ("grains.classes: class 'D50' differs from the run's", "the grains would change shape"),
        prepare=_from_pair_run("diameter = 0.05", "diameter = 0.04"), out="runs/init"),
    Bad("sor-not-converging", run(DAM, "sor", 'fluid.pressure_solver="sor"', "fluid.pressure_max_iterations=1",
                                  "time.end=0.002", "output.interval=0.001"),
        ("pressure: SOR did not reach the relative residual", "fluid.pressure_max_iterations"), out="sor", ran=True),
    Bad("initial-run-unreadable", run(BAD, "runs/init", "time.end=0.001", "output.interval=0.001"),
        ("grains.initial.run: cannot read",), edit=(POUR, "count = 1000", 'initial = { run = "../brokenrun" }'),
        prepare=_unreadable_run, out="runs/init"),
]


def _keep_texts(work: Path, names: tuple[str, ...]) -> dict[str, str]:
    return {name: (work / name).read_text() for name in names}


@pytest.mark.parametrize("bad", BAD_INPUTS, ids=[b.id for b in BAD_INPUTS])
def test_bad_input_is_one_line_and_changes_nothing(bad: Bad, work: Path, capsys) -> None:
    if bad.edit is not None:
        source, old, new = bad.edit
        text = (work / source).read_text()
        assert old in text, f"{bad.id}: the edit does not apply"
        (work / BAD).write_text(text.replace(old, new, 1))
    if bad.prepare is not None:
        bad.prepare(work)
    out = (work / bad.out) if bad.out else None
    existed = out is not None and out.exists()
    before = listing(work, skip=out)
    kept = _keep_texts(work, bad.keep)
    try:
        result = run_cli(bad.argv, capsys)
    finally:
        while _LOCKS:
            _LOCKS.pop().release()
    assert result.code == bad.code, result.err
    assert len(result.lines) == 1, result.err
    line = result.lines[0]
    assert line.startswith("coupler: error: ")
    for needle in bad.needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    assert "Traceback" not in result.err + result.out
    assert listing(work, skip=out) == before
    assert _keep_texts(work, bad.keep) == kept
    if out is not None and not existed and not bad.ran:
        assert not out.exists(), f"{bad.id}: a refused run left {out} behind"


def test_at_least_sixty_bad_inputs() -> None:
    assert len(BAD_INPUTS) >= 60
    assert len({b.id for b in BAD_INPUTS}) == len(BAD_INPUTS)


def test_ten_billion_cells_refused_within_a_second(work: Path, capsys) -> None:
    started = time.perf_counter()
    result = run_cli(validate(DAM, "domain.upper=[100.0, 10.0, 10.0]", "domain.cell_size=0.01",
                              "fluid.water_region={lower=[0.0, 0.0, 0.0], upper=[1.0, 1.0, 1.0]}"), capsys)
    elapsed = time.perf_counter() - started
    assert result.code == 2 and len(result.lines) == 1
    assert "1e+10 cells" in result.lines[0] and "domain.cell_size" in result.lines[0]
    assert elapsed < 1.0, f"took {elapsed:.2f} s"


def test_validate_prints_estimate_and_counts(work: Path, capsys) -> None:
    result = run_cli(validate(PAIR), capsys)
    assert result.code == 0
    assert "40x20x20 = 16000 cells, 2 spheres, memory about" in result.out


def test_missing_openfoam_is_refused_before_the_run_folder(work: Path, capsys, monkeypatch) -> None:
    from coupler.foam import runner as foam_runner

    monkeypatch.setattr(foam_runner, "have_openfoam", lambda: False)
    before = listing(work)
    result = run_cli(run(DAM, "runs/foam", 'coupling.fluid="openfoam"'), capsys)
    assert result.code == 3, result.err
    assert len(result.lines) == 1 and "OpenFOAM is not installed" in result.lines[0]
    assert "coupling.fluid" in result.lines[0]
    assert listing(work) == before and not (work / "runs").exists()


def test_missing_liggghts_is_refused_before_the_run_folder(work: Path, capsys, monkeypatch) -> None:
    from coupler.liggghts import library

    monkeypatch.setattr(library, "LIBRARY_NAME", "libno-such-liggghts.so.3")
    before = listing(work)
    result = run_cli(run(PAIR, "runs/lig", 'coupling.dem="liggghts"'), capsys)
    assert result.code == 3, result.err
    assert len(result.lines) == 1 and "LIGGGHTS cannot be loaded" in result.lines[0]
    assert listing(work) == before and not (work / "runs").exists()
