"""Constructed runs with known answers for the analysis tests, written through the project's ResultsWriter."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coupler.results import BodiesMeta, FluidMeta, ResultsWriter


def case_text(
    upper=(1.0, 0.3, 0.3), classes=(("D40", 0.04), ("D90", 0.09)), fluid: bool = False, cell=0.01, periodic_x=False
) -> str:
    """A small valid case (explicit placement: one body of the first class, the run's bodies are the writer's)."""
    lines = [
        'name = "constructed"',
        "[domain]",
        "lower = [0.0, 0.0, 0.0]",
        f"upper = [{upper[0]}, {upper[1]}, {upper[2]}]",
        f"cell_size = {cell}",
    ]
    if fluid:
        lines += ["[fluid]", "free_surface = true", f"water_depth = {0.8 * upper[2]}"]
    if periodic_x:
        lines += ["[boundaries]", 'x_min = { type = "periodic" }', 'x_max = { type = "periodic" }']
    lines += ["[grains]", "density = 2650.0", 'placement = "explicit"']
    for name, d in classes:
        lines += ["[[grains.classes]]", f'name = "{name}"', f"diameter = {d}", 'shape = "sphere"']
    lines += [
        "[[grains.bodies]]",
        f'class = "{classes[0][0]}"',
        f"position = [{upper[0] / 2}, {upper[1] / 2}, {upper[2] / 2}]",
        "[time]",
        "end = 1.0",
    ]
    return "\n".join(lines) + "\n"


def write_run(
    folder: Path,
    *,
    times,
    diameter,
    class_index,
    class_names,
    series: dict | None = None,
    contacts=None,
    exit_time=None,
    fluid: dict | None = None,
    coords=None,
    upper=(1.0, 0.3, 0.3),
    classes=None,
    summary: dict | None = None,
    periodic_x: bool = False,
) -> Path:
    """Write ``folder/results.h5``: body series (T, N, k), per-frame contacts, fluid snapshots (one per frame)."""
    folder.mkdir(parents=True, exist_ok=True)
    diameter = np.asarray(diameter, dtype=float)
    mass = 2650.0 * np.pi * diameter**3 / 6.0
    cls = np.asarray(class_index)
    if classes is None:
        classes = tuple(
            (name, float(diameter[cls == k][0]) if np.any(cls == k) else 0.05) for k, name in enumerate(class_names)
        )
    meta = BodiesMeta(diameter, np.asarray(class_index), list(class_names), mass)
    fmeta = None
    if fluid is not None:
        x, y, z = coords
        fmeta = FluidMeta(np.asarray(x), np.asarray(y), np.asarray(z), tuple(fluid))
    text = case_text(upper, classes, fluid is not None, periodic_x=periodic_x)
    with ResultsWriter(
        folder / "results.h5",
        backend="native",
        case_toml=text,
        bodies=meta,
        fluid=fmeta,
        contacts=contacts is not None,
    ) as w:
        for k, t in enumerate(times):
            frame = {name: np.asarray(v)[k] for name, v in (series or {}).items()}
            w.write_frame(float(t), contacts=None if contacts is None else contacts[k], **frame)
            if fluid is not None:
                w.write_fluid(float(t), {name: np.asarray(v)[k] for name, v in fluid.items()})
        if exit_time is not None:
            for b, te in enumerate(exit_time):
                if np.isfinite(te):
                    w.mark_exit([b], float(te))
    if summary is not None:
        import json

        (folder / "summary.json").write_text(json.dumps(summary))
    return folder
