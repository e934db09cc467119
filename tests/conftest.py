"""Shared pytest fixtures: the repo on sys.path, the built FMUs, a small fmpy loader."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="session")
def fmus():
    """Paths of the six pythonfmu built-in FMUs (built once per session if missing or stale)."""
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built(log=None)
