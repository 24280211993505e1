"""The DEM warm-up process of a cold numba cache (coupler.native.warmup)."""

from __future__ import annotations

import os

import pytest

from coupler.case import load_case
from coupler.native import warmup
from tests.conftest import CASES

SPHERE = CASES / "settling_sphere.toml"


def test_the_warm_up_makes_the_coupled_loops_dem_and_solid_map_calls() -> None:
    case = load_case(SPHERE, overrides=["domain.cell_size=0.004"])
    warmup._warm(case)  # the participant and map calls of the coupled loop, on the case's own lattices


def test_no_warm_up_without_fluid_or_when_switched_off(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(warmup, "dem_cache_is_cold", lambda: True)
    assert warmup.start(load_case(CASES / "bed_pour.toml")) is None  # grains only: no fluid to overlap with
    monkeypatch.setenv("COUPLER_NO_WARMUP", "1")
    assert warmup.start(load_case(SPHERE)) is None


def test_a_started_warm_up_is_stopped_and_leaves_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("COUPLER_NO_WARMUP", raising=False)
    monkeypatch.setattr(warmup, "dem_cache_is_cold", lambda: True)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    warm = warmup.start(load_case(SPHERE))
    assert warm is not None and warm.case_file.is_file()
    warm.stop()
    assert warm.process.returncode is not None  # ended (killed, or done)
    assert not warm.case_file.exists()


def test_the_cache_probe_sees_the_step_kernels_index() -> None:
    from coupler.native.dem import step_kernels

    index = step_kernels.advance._cache._cache_file._index_path
    assert warmup.dem_cache_is_cold() == (not os.path.isfile(index))


def test_the_warm_up_dies_with_the_run(tmp_path) -> None:
    """A run killed with SIGKILL (its ``finally`` never runs) takes its warm-up with it: the warm-up
    here waits forever on a FIFO instead of a case file, and must be gone once its parent is."""
    import signal
    import subprocess
    import sys
    import time

    fifo = tmp_path / "case.pickle"
    os.mkfifo(fifo)
    script = tmp_path / "parent.py"
    script.write_text(
        "import subprocess, sys, time\n"
        f"child = subprocess.Popen([sys.executable, '-m', 'coupler.native.warmup', {str(fifo)!r}], "
        "start_new_session=True)\n"
        "print(child.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    time.sleep(2.0)  # the warm-up imports, sets its death signal and blocks opening the FIFO
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    for _ in range(100):
        try:
            with open(f"/proc/{child}/stat") as stat:
                if stat.read().split(")")[-1].split()[0] == "Z":  # a zombie until init reaps it: gone
                    break
        except FileNotFoundError:
            break
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        raise AssertionError(f"warm-up {child} still runs 5 s after its run was killed")
