"""OpenFOAM runner helpers without running OpenFOAM: log parsing, decomposition, time folders.

The runs themselves are tested against the real OpenFOAM in tests/integration/test_foam_cases.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from coupler.case import loads_case
from coupler.errors import CouplerError
from coupler.foam.dictionary import read_foam_file, write_foam_file
from coupler.foam.mesh import block_mesh_dict
from coupler.foam.run import count_time_steps, time_folders
from coupler.foam.runner import fatal_error_message, set_decomposition

# The tail of a v1912 interFoam log with an unknown boundary condition (serial), and the MPI form.
SERIAL_LOG = """Reading field p_rgh

--> FOAM FATAL IO ERROR:
Unknown patchField type noSuchCondition for patch type wall

Valid patchField types are :

74
(
calculated
)

file: /tmp/case/0/p_rgh.boundaryField.x_min from line 4 to line 4.

    From function static Foam::tmp<Foam::fvPatchField<Type> > Foam::fvPatchField<Type>::New
    in file fields/fvPatchFields/fvPatchField/fvPatchFieldNew.C at line 115.

FOAM exiting
"""
MPI_LOG = """[0]
[0]
[0] --> FOAM FATAL ERROR:
[0] number of processor directories = 1 is not equal to the number of processors = 2
[0]
FOAM parallel run exiting
[0]
--------------------------------------------------------------------------
MPI_ABORT was invoked on rank 0 in communicator MPI_COMM_WORLD
"""


def test_fatal_error_is_one_line() -> None:
    assert fatal_error_message(SERIAL_LOG) == "Unknown patchField type noSuchCondition for patch type wall"
    assert fatal_error_message(MPI_LOG) == (
        "number of processor directories = 1 is not equal to the number of processors = 2")
    assert fatal_error_message("Time = 0.1\nEnd\n") is None


def _mesh(tmp_path: Path, upper: str, cells: str) -> Path:
    case = loads_case(f'name = "m"\n[domain]\nupper = {upper}\ncell_size = {cells}\n[fluid]\n[time]\nend = 1.0\n')
    write_foam_file(tmp_path / "system" / "blockMeshDict", block_mesh_dict(case))
    write_foam_file(tmp_path / "system" / "decomposeParDict",
                    read_foam_file(Path(__file__).resolve().parents[2] / "foam_templates" / "decomposeParDict"))
    return tmp_path


@pytest.mark.parametrize(("ranks", "split"), [(2, [2, 1, 1]), (4, [4, 1, 1]), (6, [3, 2, 1]), (8, [4, 2, 1])])
def test_decomposition_splits_the_longest_axes(tmp_path: Path, ranks: int, split: list[int]) -> None:
    case = _mesh(tmp_path, "[0.8, 0.4, 0.1]", "[0.05, 0.05, 0.05]")  # 16 x 8 x 2 cells
    set_decomposition(case, ranks)
    body = read_foam_file(case / "system" / "decomposeParDict").body
    assert body["numberOfSubdomains"] == ranks and body["method"] == "simple"
    assert body["coeffs"]["n"] == split


def test_decomposition_refuses_too_many_ranks(tmp_path: Path) -> None:
    case = _mesh(tmp_path, "[0.1, 0.1, 0.1]", "0.05")  # 2 x 2 x 2 cells
    with pytest.raises(CouplerError, match=r"ranks: 16 MPI ranks cannot split a grid of \[2, 2, 2\] cells"):
        set_decomposition(case, 16)


def test_time_folders_and_steps(tmp_path: Path) -> None:
    for name in ("0", "0.5", "1e-05", "10", "constant", "system", "processor0"):
        (tmp_path / name).mkdir()
    assert [t for t, _ in time_folders(tmp_path)] == [0.0, 1e-05, 0.5, 10.0]
    (tmp_path / "log").write_text("Time = 0.1\nCourant\nTime = 0.2\nExecutionTime = 1\n  Time = x\n")
    assert count_time_steps(tmp_path / "log") == 2


def test_mpi_stays_on_the_loopback_unless_told(monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    from coupler.foam.runner import mpirun_prefix
    from tests.conftest import require

    env = {"PATH": "/usr/bin:/bin"}
    require(shutil.which("mpirun", path=env["PATH"]) is not None, "mpirun (Debian package openmpi-bin)")
    monkeypatch.delenv("COUPLER_MPI_INTERFACE", raising=False)
    local = mpirun_prefix(2, env)
    start = next(k for k, item in enumerate(local) if item.endswith("/mpirun"))
    assert local[start + 1:start + 3] == ["-np", "2"]
    assert "self,vader" in local and local[local.index("oob_tcp_if_include") + 1] == "lo"
    # in a network namespace of its own where the machine allows one (tests/integration/test_foam_loopback.py)
    assert start == 0 or local[0].endswith("/unshare")
    assert mpirun_prefix(2, env, isolate=False)[0].endswith("/mpirun")
    monkeypatch.setenv("COUPLER_MPI_INTERFACE", "eth0")
    multi = mpirun_prefix(2, env)
    assert multi[0].endswith("/mpirun"), "several hosts: no namespace"
    assert "self,vader,tcp" in multi and multi[multi.index("btl_tcp_if_include") + 1] == "eth0"
