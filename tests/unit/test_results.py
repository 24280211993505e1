"""Results contract: layout, reader, crash safety (SIGKILL mid-run), VTK files that VTK readers open."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from coupler.results import (
    BodiesMeta,
    FluidMeta,
    PvdSeries,
    ResultsReader,
    ResultsWriter,
    write_rectilinear_vtr,
    write_spheres_vtp,
)


def _writer(path, n=3, contacts=True, fluid=True):
    return ResultsWriter(
        path,
        backend="native",
        case_toml='name = "x"',
        bodies=BodiesMeta(np.full(n, 0.05), np.arange(n) % 2, ["D50", "D70"], np.ones(n)),
        fluid=FluidMeta(np.arange(4.0), np.arange(3.0), np.arange(2.0), ["alpha_water", "velocity"]) if fluid else None,
        contacts=contacts,
    )


def test_layout_and_round_trip(tmp_path):
    path = tmp_path / "results.h5"
    rng = np.random.default_rng(0)
    positions = rng.normal(size=(4, 3, 3))
    with _writer(path) as w:
        for k in range(4):
            w.write_frame(
                0.1 * k,
                position=positions[k],
                velocity=positions[k] * 2,
                contacts=(np.array([[0, 1]] * k), np.ones((k, 3)) * k, np.zeros((k, 3))),
            )
            w.write_fluid(0.2 * k, {"alpha_water": np.full((4, 3, 2), k), "velocity": np.zeros((4, 3, 2, 3))})
        w.mark_exit([2], 0.25)
        w.mark_exit([2], 0.35)  # the first exit counts
    with ResultsReader(path) as r:
        assert r.attrs["backend"] == "native" and r.attrs["case_toml"] == 'name = "x"' and "coupler_version" in r.attrs
        np.testing.assert_array_equal(r.time, [0.0, 0.1, 0.2, 0.30000000000000004])
        np.testing.assert_array_equal(r.bodies("position"), positions)
        np.testing.assert_array_equal(r.bodies("velocity"), positions * 2)
        q = r.bodies("quaternion")
        np.testing.assert_array_equal(q[..., 0], 1.0)
        assert r.bodies("fluid_force").shape == (4, 3, 3)
        assert np.isnan(r.bodies("exit_time")[0]) and r.bodies("exit_time")[2] == 0.25
        pair, force, point = r.contacts(3)
        assert pair.shape == (3, 2) and np.all(force == 3)
        assert r.contacts(0)[0].shape == (0, 2)
        assert r.fluid("alpha_water").shape == (4, 4, 3, 2) and r.fluid("alpha_water", 2).max() == 2
        assert r.class_names == ["D50", "D70"]


def test_refuses_bad_frames(tmp_path):
    with _writer(tmp_path / "r.h5") as w:
        w.write_frame(0.0)
        with pytest.raises(ValueError, match="not after"):
            w.write_frame(0.0)
        with pytest.raises(ValueError, match="shape"):
            w.write_frame(1.0, position=np.zeros((2, 3)))
        with pytest.raises(KeyError, match="unknown body series"):
            w.write_frame(1.0, speed=np.zeros((3, 3)))
    with pytest.raises(FileExistsError):
        _writer(tmp_path / "r.h5")


def test_killed_writer_leaves_a_readable_file(tmp_path):
    """SIGKILL at an arbitrary moment: every frame flushed before is there and the file opens."""
    path = tmp_path / "results.h5"
    progress = tmp_path / "progress"
    script = textwrap.dedent(
        f"""
        import numpy as np
        from coupler.results import BodiesMeta, FluidMeta, ResultsWriter
        w = ResultsWriter({str(path)!r}, backend="native", case_toml="x",
                          bodies=BodiesMeta(np.full(50, 0.05), np.zeros(50, int)),
                          fluid=FluidMeta(np.arange(16.), np.arange(8.), np.arange(8.), ["pressure"]), contacts=True)
        k = 0
        while True:
            pairs = (np.zeros((5, 2)), np.ones((5, 3)), np.ones((5, 3)))
            w.write_frame(float(k), position=np.full((50, 3), k), contacts=pairs)
            w.write_fluid(float(k), {{"pressure": np.full((16, 8, 8), float(k))}})
            k += 1
            open({str(progress)!r}, "w").write(str(k))
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 60
    while time.time() < deadline:
        if progress.exists() and progress.read_text().strip() and int(progress.read_text()) >= 40:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    flushed = int(progress.read_text())
    assert flushed >= 40
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        t = f["time"][...]
        assert t.shape[0] >= flushed
        np.testing.assert_array_equal(t, np.arange(t.shape[0]))
        pos = f["bodies/position"][: t.shape[0]]
        np.testing.assert_array_equal(pos[:, 0, 0], np.arange(t.shape[0]))
        assert f["fluid/time"].shape[0] >= flushed
    with ResultsReader(path) as r:
        assert r.n_frames >= flushed


def test_vtk_files_open_in_vtk(tmp_path):
    pv = pytest.importorskip("pyvista")
    rng = np.random.default_rng(1)
    centres = rng.random((7, 3))
    write_spheres_vtp(
        tmp_path / "s.vtp", centres, np.full(7, 0.01), {"velocity": rng.random((7, 3)), "body": np.arange(7)}
    )
    mesh = pv.read(tmp_path / "s.vtp")
    np.testing.assert_allclose(mesh.points, centres, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(mesh.point_data["body"], np.arange(7))
    field = rng.random((4, 3, 2))
    write_rectilinear_vtr(tmp_path / "f.vtr", np.arange(5.0), np.arange(4.0), np.arange(3.0), {"p": field})
    grid = pv.read(tmp_path / "f.vtr")
    assert grid.n_cells == 24
    # VTK cell order is x fastest.
    np.testing.assert_array_equal(grid.cell_data["p"], field.transpose(2, 1, 0).ravel())
    series = PvdSeries(tmp_path / "spheres.pvd")
    series.add(0.0, tmp_path / "s.vtp")
    series.add(0.5, tmp_path / "s.vtp")
    text = (tmp_path / "spheres.pvd").read_text()
    assert text.count("<DataSet") == 2 and 'file="s.vtp"' in text


def test_clear_open_flags_lets_plain_h5py_open_a_killed_writers_file(tmp_path):
    """A killed SWMR writer leaves the "open for write" flags; clearing them rewrites the superblock
    checksum, and plain h5py (no SWMR, no h5clear) then reads every flushed frame, and can append."""
    from coupler.results import clear_open_flags

    path = tmp_path / "results.h5"
    script = textwrap.dedent(
        f"""
        import os, signal
        import numpy as np
        from coupler.results import BodiesMeta, ResultsWriter
        w = ResultsWriter({str(path)!r}, backend="native", case_toml="x", bodies=BodiesMeta(np.full(3, 0.05),
                          np.zeros(3, int)))
        for k in range(7):
            w.write_frame(float(k), position=np.full((3, 3), k))
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    subprocess.run([sys.executable, "-c", script], check=False, timeout=120)
    with pytest.raises(OSError, match="already open for write"):
        h5py.File(path, "r")
    assert clear_open_flags(path) is True
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["time"][...], np.arange(7.0))
    assert clear_open_flags(path) is False  # a clean file is left alone
    from coupler.results import ResultsWriter

    w = ResultsWriter.reopen(path, frames=5, fluid_frames=0, time=4.0)
    w.write_frame(5.5, position=np.full((3, 3), 9.0))
    w.close()
    with ResultsReader(path) as r:
        np.testing.assert_array_equal(r.time, [0, 1, 2, 3, 4, 5.5])
        assert r.bodies("position")[-1, 0, 0] == 9.0
