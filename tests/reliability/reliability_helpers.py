"""Helpers of the reliability tests: a working directory with user files, its listing, the CLI in-process."""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from coupler.cli import main

REPO = Path(__file__).resolve().parents[2]
CASES = REPO / "cases"


@dataclass
class Outcome:
    code: int
    out: str
    err: str

    @property
    def lines(self) -> list[str]:
        return self.err.splitlines()


def listing(root: Path, skip: Path | None = None) -> dict[str, tuple[int, int, int]]:
    """Every path under ``root`` (not following symlinks) with its size, mtime and mode, ``skip`` left out."""
    found: dict[str, tuple[int, int, int]] = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for name in dirnames + filenames:
            path = Path(dirpath) / name
            if skip is not None and (path == skip or skip in path.parents):
                continue
            st = path.lstat()
            size = 0 if path.is_dir() and not path.is_symlink() else st.st_size
            found[str(path.relative_to(root))] = (size, st.st_mtime_ns, st.st_mode)
    return found


@pytest.fixture
def work(tmp_path, monkeypatch) -> Path:
    """A working directory (the cwd) with the shipped cases in cases/, user files and a user folder."""
    root = tmp_path / "work"
    root.mkdir()
    shutil.copytree(CASES, root / "cases")
    (root / "notes.txt").write_text("my notes\n")
    (root / "proj").mkdir()
    (root / "proj" / "thesis_chapter.txt").write_text("chapter 3\n")
    (root / "proj" / "case.toml").write_text("# my own case\n")
    monkeypatch.chdir(root)
    return root


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> Outcome:
    capsys.readouterr()
    code = main(argv)
    captured = capsys.readouterr()
    return Outcome(code, captured.out, captured.err)
