"""Worker protocol (pipe, error reporting, survival of an abort) against a working fake.

The fake (tests/unit/liggghts_fake.py) stands in for LIGGGHTS only here; the real
library is exercised by tests/integration/test_liggghts_*.py.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from coupler.errors import CouplerError, ExternalCodeError
from coupler.liggghts.library import last_error
from coupler.liggghts.worker import LiggghtsWorker

sys.path.insert(0, str(Path(__file__).resolve().parent))
ENGINE = "liggghts_fake:FakeLiggghts"


def _worker(tmp_path: Path, **kwargs) -> LiggghtsWorker:
    return LiggghtsWorker(
        engine=ENGINE, log_path=str(tmp_path / "log"), screen_path=str(tmp_path / "screen"), n=3, dt=0.01, **kwargs
    )


def test_calls_return_results_through_the_pipe(tmp_path):
    with _worker(tmp_path) as dem:
        t = dem.call("advance", 10)
        state = dem.call("state")
        dem.call("set_fluid_loads", np.full((3, 3), 2.0), np.zeros((3, 3)))
        dem.call("advance", 10)
        after = dem.call("state")
    assert abs(t - 0.1) < 1e-12
    assert np.abs(state["position"] - 0.1).max() < 1e-12
    # v = 1 + 2 * 0.1 after the load, x = 0.1 + 1.2 * 0.1
    assert np.abs(after["velocity"] - 1.2).max() < 1e-12
    assert np.abs(after["position"] - 0.22).max() < 1e-12


def test_python_error_in_engine_is_reported_and_worker_stays_usable(tmp_path):
    # one worker start for the two checks: spawning costs about a second
    with _worker(tmp_path) as dem:
        with pytest.raises(CouplerError, match="ZeroDivisionError"):
            dem.call("divide", 1.0, 0.0)
        assert dem.call("divide", 1.0, 4.0) == 0.25
        dem.close()
        with pytest.raises(ExternalCodeError, match="closed"):
            dem.call("state")


def test_abort_reports_the_error_line_and_parent_survives(tmp_path):
    dem = _worker(tmp_path)
    with pytest.raises(ExternalCodeError) as info:
        dem.call("command", "bogus_command 1 2")
    message = str(info.value)
    assert "\n" not in message
    assert "ERROR: Unknown command: bogus_command 1 2" in message
    assert not dem.alive
    assert dem.exitcode == 1
    with pytest.raises(ExternalCodeError, match="closed"):
        dem.call("state")
    dem.close()
    assert os.getpid() > 0  # this process is still here to say so


def test_abort_during_start_is_reported(tmp_path):
    with pytest.raises(ExternalCodeError, match=r"Illegal fix wall/gran command"):
        _worker(tmp_path, fail_on_start=True)


def test_last_error_joins_continuation_lines_and_cause(tmp_path):
    log = tmp_path / "log"
    log.write_text(
        "Setting up run\n"
        "ERROR: Unable to calculate region volume. Possible sources of error: \n"
        "   (a) region volume is too small or out of domain\n"
        "   (b) particles too large\n"
        " (./src/region.cpp:694)\n"
        "Last command: run 1\n"
    )
    assert last_error(log) == (
        "ERROR: Unable to calculate region volume. Possible sources of error: (a) region volume is too small "
        "or out of domain (b) particles too large (./src/region.cpp:694)"
    )
    other = tmp_path / "screen"
    other.write_text("LIGGGHTS could not find property foo requested by calling program.\n"
                     "ERROR: This error is fatal (./src/cfd_datacoupling.cpp:180)\n")
    assert last_error(tmp_path / "missing", other).startswith("LIGGGHTS could not find property foo")
    assert last_error(tmp_path / "missing") is None


def test_a_hung_engine_is_reported_within_the_timeout_and_killed(tmp_path):
    import time

    dem = _worker(tmp_path, timeout=1.0)
    pid = dem.pid
    started = time.monotonic()
    with pytest.raises(ExternalCodeError) as info:
        dem.call("sleep", 30.0)
    waited = time.monotonic() - started
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"LIGGGHTS worker (pid {pid}) did not answer within 1 s while running 'sleep'")
    assert 1.0 <= waited < 3.0  # the limit, plus the kill and reap
    assert not dem.alive
    dem.close()


def test_a_stopped_engine_is_named_stopped(tmp_path):
    import signal

    dem = _worker(tmp_path, timeout=1.0)
    os.kill(dem.pid, signal.SIGSTOP)
    with pytest.raises(ExternalCodeError, match=r"is stopped \(SIGSTOP\) within 1 s"):
        dem.call("state")
    assert not dem.alive
    dem.close()


def test_the_worker_does_not_import_the_callers_main(tmp_path):
    """The child is a fresh interpreter: nothing of this process's __main__ runs there."""
    with _worker(tmp_path, spin=0.0) as dem:
        assert dem.call("divide", 3.0, 2.0) == 1.5
        main = dem.call("main_module")
    assert main in ("<none>", "<string>", "-c")


def test_the_child_spin_can_be_set_and_calls_still_answer(tmp_path):
    """``set_child_spin`` is a message of its own: the calls around it answer as before."""
    with _worker(tmp_path, spin=0.0) as dem:
        dem.set_child_spin(1.0e-3)
        assert [dem.call("divide", 3.0, k) for k in (1.0, 2.0)] == [3.0, 1.5]
        dem.set_child_spin(0.0)
        assert dem.call("divide", 1.0, 4.0) == 0.25
