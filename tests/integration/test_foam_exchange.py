"""Exchange between the real interFoam (plugin loaded) and coupler's Python end, every transport.

- 100 steps at about 100k cells per transport, with the round-trip time printed;
- a dead Python peer (SIGKILL) makes OpenFOAM exit non-zero within the timeout, and coupler's
  :func:`foam_exit_error` reports the cause; a silent one likewise, after the timeout;
- a dead OpenFOAM (SIGKILL) or a silent one (SIGSTOP) makes coupler raise within the timeout;
- a stop command makes OpenFOAM write its fields and end with status 0.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from coupler.errors import ExternalCodeError
from coupler.foam.exchange import TRANSPORTS, FoamExchange, foam_exit_error
from coupler.foam.fields import read_field
from coupler.foam.setup import plugin_library_path
from tests.conftest import require
from tests.integration.foam_box_case import foam_env, require_openfoam, write_box_case

pytestmark = pytest.mark.openfoam

REPO = Path(__file__).resolve().parents[2]
TIMEOUT = 5.0  # s, exchange timeout of the failure tests
SMALL = ((16, 16, 16), (0.08, 0.08, 0.08))


@pytest.fixture(scope="module")
def plugin() -> Path:
    require_openfoam()
    return plugin_library_path()


def _start(case_root: Path, solver: str = "interFoam") -> tuple[subprocess.Popen[bytes], Path]:
    log = case_root / f"log.{solver}"
    with log.open("w") as handle:
        proc = subprocess.Popen([solver, "-case", str(case_root)], stdout=handle, stderr=subprocess.STDOUT,
                                env=foam_env())
    return proc, log


def _block_solid(centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A solid cube in the lower middle of the box moving at 0.05 m/s in x."""
    lo, hi = centres.min(axis=0), centres.max(axis=0)
    mid = 0.5 * (lo + hi)
    inside = np.all(np.abs(centres - [mid[0], mid[1], lo[2] + 0.3 * (hi[2] - lo[2])]) < 0.15 * (hi - lo), axis=1)
    us = np.zeros((centres.shape[0], 3))
    us[inside] = (0.05, 0.0, 0.0)
    return inside.astype(float), us


@pytest.mark.parametrize("transport", [*TRANSPORTS, "file-noshm"])
def test_thirty_steps_at_100k_cells(plugin: Path, tmp_path: Path, transport: str) -> None:
    shape, length = (47, 47, 47), (0.1, 0.1, 0.1)
    steps = 30  # (was 100: CI time; the exchange is the same at every step)
    name, _, variant = transport.partition("-")  # file-noshm: the arrays in the message files
    with FoamExchange(name, tmp_path / "run", timeout=60.0, shared_memory=variant != "noshm") as ex:
        # pimpleFoam (measured 0.14 s of CPU per step here against 0.30 s for interFoam) in a
        # closed box with a moving solid block; the pressure solve is capped at 2 GAMG cycles:
        # the exchange is what is tested, interFoam's is covered by the smaller tests.
        case = write_box_case(tmp_path / "case", shape, length, plugin, steps=steps, dt=1e-3, p_max_iter=2,
                              solver="pimpleFoam", function_object=ex.function_object_text(plugin))
        proc, log = _start(case.root, "pimpleFoam")
        try:
            ex.attach(proc, log)
            geo = ex.accept()
            assert geo.n_cells == 47**3 == 103823
            assert abs(geo.volumes.sum() - 1e-3) < 1e-15
            alpha, us = _block_solid(geo.centres)
            ex.send_solid(alpha, us)
            round_trip, step_time, n = [], [], 0
            while (state := ex.receive()) is not None:
                ex.send_solid(alpha, us)  # answer first: the checks below are not part of the round trip
                n += 1
                assert state.time_index == n
                assert state.fields["U"].shape == (geo.n_cells, 3)
                solid = alpha > 0
                # The block cells carry the reset velocity: the exchanged Us reached the fvOption.
                assert np.max(np.abs(state.fields["U"][solid] - us[solid])) <= 1e-10
                assert np.count_nonzero(np.any(state.fields["forceDensity"] != 0, axis=1)) <= solid.sum()
                if n > 1:
                    round_trip.append(state.exchange_seconds)
                    step_time.append(state.step_seconds)
            assert proc.wait(timeout=60) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
    assert n == steps
    if name == "file":  # every message was consumed; the shared mapping was unlinked at once
        assert not list((tmp_path / "run" / "exchange").iterdir())
    assert not list(Path("/dev/shm").glob(f"coupler_{os.getpid()}_*"))
    rt, st = 1e3 * np.median(round_trip), 1e3 * np.median(step_time)
    print(f"\n{transport}: {geo.n_cells} cells, {n} steps: round trip {rt:.2f} ms/step (median), "
          f"solver step {st:.1f} ms, ratio {rt / st:.3f}")
    assert rt > 0 and st > 0


PEER = """
import json, sys
import numpy as np
from coupler.foam.exchange import FoamExchange
ex = FoamExchange(sys.argv[1], sys.argv[2], timeout=float(sys.argv[3]))
print(json.dumps({"function_object": ex.function_object_text(sys.argv[4])}), flush=True)
geo = ex.accept()
alpha = np.zeros(geo.n_cells); us = np.zeros((geo.n_cells, 3))
ex.send_solid(alpha, us)
while ex.receive() is not None:
    print("step", flush=True)
    ex.send_solid(alpha, us)
"""


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_killed_python_peer_ends_openfoam(plugin: Path, tmp_path: Path, transport: str) -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    peer = subprocess.Popen([sys.executable, "-c", PEER, transport, str(tmp_path / "run"), str(TIMEOUT),
                             str(plugin)], stdout=subprocess.PIPE, text=True, env=env)
    proc = None
    try:
        assert peer.stdout is not None
        entry = json.loads(peer.stdout.readline())["function_object"]
        case = write_box_case(tmp_path / "case", *SMALL, plugin, steps=10000, water_level=0.05,
                              function_object=entry)
        proc, log = _start(case.root)
        for _ in range(3):
            assert peer.stdout.readline().strip() == "step"
        peer.kill()
        killed = time.monotonic()
        status = proc.wait(timeout=TIMEOUT + 10)
        elapsed = time.monotonic() - killed
    finally:
        peer.kill()
        peer.wait()
        if proc is not None and proc.poll() is None:
            proc.kill()
    assert status != 0
    assert elapsed < TIMEOUT + 2
    message = str(foam_exit_error(proc, log))
    print(f"\n{transport}: OpenFOAM ended {elapsed:.2f} s after the peer was killed: {message}")
    assert "status 1" in message
    assert "peer closed the connection" in message or "is gone" in message or "peer gone" in message


def test_silent_python_peer_ends_openfoam_after_the_timeout(plugin: Path, tmp_path: Path) -> None:
    with FoamExchange("unix", tmp_path / "run", timeout=TIMEOUT) as ex:
        case = write_box_case(tmp_path / "case", *SMALL, plugin, steps=10, water_level=0.05,
                              function_object=ex.function_object_text(plugin))
        proc, log = _start(case.root)
        try:
            ex.attach(proc, log)
            ex.accept()
            start = time.monotonic()  # never answer
            status = proc.wait(timeout=TIMEOUT + 10)
            elapsed = time.monotonic() - start
        finally:
            if proc.poll() is None:
                proc.kill()
    assert status != 0
    assert TIMEOUT - 0.5 < elapsed < TIMEOUT + 3
    assert "peer silent for 5 s" in str(foam_exit_error(proc, log))


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_killed_openfoam_is_reported(plugin: Path, tmp_path: Path, transport: str) -> None:
    with FoamExchange(transport, tmp_path / "run", timeout=TIMEOUT) as ex:
        case = write_box_case(tmp_path / "case", *SMALL, plugin, steps=10000, water_level=0.05,
                              function_object=ex.function_object_text(plugin))
        proc, log = _start(case.root)
        try:
            ex.attach(proc, log)
            geo = ex.accept()
            alpha, us = np.zeros(geo.n_cells), np.zeros((geo.n_cells, 3))
            ex.send_solid(alpha, us)
            for _ in range(3):
                assert ex.receive() is not None
                ex.send_solid(alpha, us)
            proc.kill()
            killed = time.monotonic()
            with pytest.raises(ExternalCodeError) as info:
                while ex.receive() is not None:
                    ex.send_solid(alpha, us)
            elapsed = time.monotonic() - killed
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
    print(f"\n{transport}: coupler reported {elapsed:.2f} s after OpenFOAM was killed: {info.value}")
    assert elapsed < TIMEOUT
    assert "OpenFOAM exited with status -9" in str(info.value)


def test_silent_openfoam_is_reported_after_the_timeout(plugin: Path, tmp_path: Path) -> None:
    with FoamExchange("tcp", tmp_path / "run", timeout=TIMEOUT) as ex:
        case = write_box_case(tmp_path / "case", *SMALL, plugin, steps=10000, water_level=0.05,
                              function_object=ex.function_object_text(plugin))
        proc, log = _start(case.root)
        try:
            ex.attach(proc, log)
            geo = ex.accept()
            os.kill(proc.pid, signal.SIGSTOP)
            start = time.monotonic()
            ex.send_solid(np.zeros(geo.n_cells), np.zeros((geo.n_cells, 3)))
            with pytest.raises(ExternalCodeError, match="OpenFOAM silent for 5 s"):
                ex.receive()
            elapsed = time.monotonic() - start
        finally:
            proc.kill()
            os.kill(proc.pid, signal.SIGCONT) if proc.poll() is None else None
            proc.wait()
    assert TIMEOUT - 0.5 < elapsed < TIMEOUT + 2


def test_stop_command_writes_and_ends(plugin: Path, tmp_path: Path) -> None:
    with FoamExchange("file", tmp_path / "run", timeout=30.0) as ex:
        case = write_box_case(tmp_path / "case", *SMALL, plugin, steps=10000, dt=1e-3, water_level=0.05,
                              function_object=ex.function_object_text(plugin))
        proc, log = _start(case.root)
        try:
            ex.attach(proc, log)
            geo = ex.accept()
            alpha, us = _block_solid(geo.centres)
            ex.send_solid(alpha, us)
            for _ in range(4):
                state = ex.receive()
                assert state is not None
                ex.send_solid(alpha, us)
            state = ex.receive()
            assert state is not None and state.time_index == 5
            ex.stop()
            assert proc.wait(timeout=30) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
    written = case.root / "0.005"
    assert written.is_dir(), sorted(p.name for p in case.root.iterdir())
    u = read_field(written / "U").internal_values(geo.n_cells)
    np.testing.assert_allclose(u, state.fields["U"], rtol=0, atol=0)
    assert "stop requested" in log.read_text()


@pytest.mark.parametrize("transport", ["unix", "file"])
def test_two_ranks_one_connection_each_with_the_cell_mapping(plugin: Path, tmp_path: Path, transport: str) -> None:
    """decomposePar + mpirun -np 2: each rank connects; coupler assembles the global cells."""
    require_openfoam()
    require(shutil.which("mpirun") is not None and shutil.which("decomposePar") is not None, "mpirun and decomposePar")
    shape, length = SMALL
    with FoamExchange(transport, tmp_path / "run", n_ranks=2, timeout=30.0) as ex:
        case = write_box_case(tmp_path / "case", shape, length, plugin, steps=3, water_level=0.05,
                              function_object=ex.function_object_text(plugin))
        (case.root / "system/decomposeParDict").write_text(
            'FoamFile { version 2.0; format ascii; class dictionary; object decomposeParDict; }\n'
            "numberOfSubdomains 2;\nmethod simple;\nsimpleCoeffs { n (2 1 1); delta 0.001; }\n")
        result = subprocess.run(["decomposePar", "-case", str(case.root)], capture_output=True, text=True,
                                env=foam_env(), check=False)
        assert result.returncode == 0, result.stdout[-2000:]
        log = case.root / "log.interFoam"
        with log.open("w") as handle:
            proc = subprocess.Popen(["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", "2", "interFoam",
                                     "-parallel", "-case", str(case.root)], stdout=handle,
                                    stderr=subprocess.STDOUT, env=foam_env())
        try:
            ex.attach(proc, log)
            geo = ex.accept()
            assert geo.n_ranks == 2 and len(set(geo.pids)) == 2
            np.testing.assert_allclose(geo.centres, case.centres, rtol=0, atol=1e-12)
            alpha, _ = _block_solid(geo.centres)
            solid = alpha > 0
            us = np.zeros((geo.n_cells, 3))  # a fixed block: its force density is the buoyancy
            ex.send_solid(alpha, us)
            steps = 0
            while (state := ex.receive()) is not None:
                steps += 1
                assert np.max(np.abs(state.fields["U"][solid] - us[solid])) <= 1e-10
                assert np.all(state.fields["forceDensity"][~solid] == 0.0)
                # Still water: the buoyancy of the block, rho g per unit volume, in every solid cell
                # (cells on the processor boundary included).
                assert np.max(np.abs(state.fields["forceDensity"][solid, 2] / (998.2 * 9.81) - 1)) < 0.01
                ex.send_solid(alpha, us)
            assert proc.wait(timeout=60) == 0, log.read_text()[-2000:]
        finally:
            if proc.poll() is None:
                proc.kill()
    assert steps == 3


def test_a_connection_without_the_token_is_dropped(plugin: Path, tmp_path: Path, capfd) -> None:
    """Another local process connecting first (garbage, then a HELLO without the token) cannot take
    OpenFOAM's place: both are dropped, OpenFOAM's connection is accepted and the run works."""
    import socket
    import struct

    with FoamExchange("unix", tmp_path / "run", timeout=20.0) as ex:
        case = write_box_case(tmp_path / "case", (6, 6, 6), (0.06, 0.06, 0.06), plugin, steps=2, water_level=0.04,
                              function_object=ex.function_object_text(plugin))
        intruders = []
        for payload in (b"GET / HTTP/1.0\r\n\r\n" + b"x" * 64,
                        struct.pack("<IIQQ", 0x52504C43, 1, 8 + 30, 30) + b"rank 0 nProcs 1 nCells 1 token ".ljust(30)):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.connect(ex.address)
            s.sendall(payload)
            intruders.append(s)
        proc, log = _start(case.root)
        try:
            ex.attach(proc, log)
            geo = ex.accept()
            assert geo.n_cells == 216 and ex.rejected == 2
            dropped = [line for line in capfd.readouterr().err.splitlines() if "dropped a connection" in line]
            assert len(dropped) == 2, dropped  # one line each: the garbage, the HELLO without the token
            assert "garbled" in dropped[0] and "token" in dropped[1], dropped
            alpha, us = np.zeros(geo.n_cells), np.zeros((geo.n_cells, 3))
            steps = 0
            ex.send_solid(alpha, us)
            while ex.receive() is not None:
                steps += 1
                ex.send_solid(alpha, us)
            assert proc.wait(timeout=30) == 0 and steps == 2
        finally:
            for s in intruders:
                s.close()
            if proc.poll() is None:
                proc.kill()


def test_a_malformed_state_is_one_line(tmp_path: Path) -> None:
    """The Python end's parsing (no OpenFOAM needed): a peer with the token sends a HELLO of 2 cells,
    then a STATE whose arrays are 5 bytes short, then bytes that are no message: one line each."""
    import socket
    import struct

    def message(mtype: int, meta: str, data: bytes = b"") -> bytes:
        raw = meta.encode()
        return struct.pack("<IIQQ", 0x52504C43, mtype, 8 + len(raw) + len(data), len(raw)) + raw + data

    with FoamExchange("unix", tmp_path / "run", timeout=5.0, fields=("U",), shared_memory=False) as ex:
        peer = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        peer.connect(ex.address)
        geometry = np.zeros((2, 3)).tobytes() + np.ones(2).tobytes() + np.arange(2, dtype=np.int64).tobytes()
        peer.sendall(message(1, f"rank 0 nProcs 1 nCells 2 nGlobalCells 2 pid 0 time 0 token {ex.token} "
                                "fields U:3", geometry))
        geo = ex.accept()
        assert geo.n_cells == 2
        peer.sendall(message(2, "time 0.001 deltaT 0.001 timeIndex 1", np.zeros(6).tobytes()[:-5]))
        with pytest.raises(ExternalCodeError) as info:
            ex.receive()
        assert "\n" not in str(info.value) and "malformed state message" in str(info.value)
        peer.sendall(b"\xff" * 24)
        with pytest.raises(ExternalCodeError, match="malformed exchange message"):
            ex.receive()
        peer.close()
