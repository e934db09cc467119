"""The command-line program's process settings (issue 10 item 5): one BLAS thread unless the
user chose a count; the garbage collector paused during setup and restored after."""
from __future__ import annotations

import gc
import os
import subprocess
import sys

import pytest

from pppauv_cosim import startup


@pytest.mark.parametrize("var", startup.BLAS_THREAD_VARIABLES)
def test_a_users_blas_thread_count_wins(var, monkeypatch):
    env = {var: "3"}
    monkeypatch.delitem(sys.modules, "numpy", raising=False)
    assert startup.single_threaded_blas(env) is False and env == {var: "3"}


def test_one_blas_thread_unless_numpy_is_imported(monkeypatch):
    monkeypatch.delitem(sys.modules, "numpy", raising=False)
    env = {"PATH": "/bin", "OMP_NUM_THREADS": ""}
    assert startup.single_threaded_blas(env) is True and env["OPENBLAS_NUM_THREADS"] == "1"
    import numpy  # noqa: F401

    monkeypatch.setitem(sys.modules, "numpy", sys.modules["numpy"])
    env = {}
    assert startup.single_threaded_blas(env) is False and env == {}


def test_the_cli_sets_it_before_numpy_is_imported():
    env = {k: v for k, v in os.environ.items() if k not in startup.BLAS_THREAD_VARIABLES}
    code = ("import os, sys; from pppauv_cosim import cli; cli.main(['scenarios']); "
            "print(os.environ.get('OPENBLAS_NUM_THREADS'), 'numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True).stdout.splitlines()[-1]
    assert out == "1 False"


def test_setup_phase_pauses_the_collector_and_restores_it():
    assert gc.isenabled()
    with startup.setup_phase():
        assert not gc.isenabled()
    assert gc.isenabled() and gc.get_freeze_count() > 0
    gc.disable()
    try:
        with startup.setup_phase():
            pass
        assert not gc.isenabled()          # the caller's setting is kept
    finally:
        gc.enable()
        gc.unfreeze()
