"""benchmarks/ runs to its end when a third-party host cannot load (issue 14 item 6): that section
says "skipped: why" instead of ending in a KeyError."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_benchmark_ecos_section_skips_when_ecospy_cannot_load(tmp_path):
    (tmp_path / "ecospy.py").write_text('raise ImportError("libtbb.so.12: cannot open shared object '
                                        'file (simulated by the test)")\n')
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    res = subprocess.run([sys.executable, "-m", "benchmarks.run", "--quick", "--sections", "ecos"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "skipped: ImportError: libtbb.so.12" in res.stdout
    assert "benchmark wall time" in res.stdout
    assert "Traceback" not in res.stdout + res.stderr
