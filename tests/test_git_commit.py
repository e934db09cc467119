"""metadata.json's ``git_commit``: the checkout's HEAD (+ "-dirty" when orchestrator/ or
fmu_src/ differ), None outside a checkout. It was None for every run after the layout change
(the lookup searched orchestrator/ for .git)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from pppauv_cosim.execution import run as R

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(not (ROOT / ".git").exists() or shutil.which("git") is None,
                    reason="not a git checkout")
def test_git_commit_is_the_checkouts_head():
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--",
                            "orchestrator", "fmu_src"], capture_output=True, text=True,
                           check=True).stdout.strip()
    assert R._git_commit() == head + ("-dirty" if dirty else "")


def test_git_commit_is_none_outside_a_checkout(monkeypatch, tmp_path):
    fake = tmp_path / "site" / "pppauv_cosim" / "execution" / "run.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("")
    monkeypatch.setattr(R, "__file__", str(fake))
    assert R._git_commit() is None
