"""Every ``python`` block of the README runs (issue 14): the Python API documentation is executed,
from a folder holding the shipped scenarios (as the README says), each block in a fresh namespace.
A block whose info string says ``skip-test`` is shown only (it names the test that runs it)."""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```python([^\n]*)\n(.*?)^```", re.S | re.M)


def _blocks():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        out.append(pytest.param(m.group(2), m.group(1), id=f"README.md:{line + 1}"))
    return out


BLOCKS = _blocks()


def test_readme_has_python_api_examples():
    runnable = [b for b in BLOCKS if "skip-test" not in b.values[1]]
    assert len(runnable) >= 3
    assert all("tests/" in b.values[1] for b in BLOCKS if "skip-test" in b.values[1])


@pytest.mark.parametrize("code,info", BLOCKS)
def test_readme_python_block(code, info, tmp_path, monkeypatch, capsys, request):
    if "skip-test" in info:
        pytest.skip(f"shown only: {info.strip()}")
    shutil.copytree(ROOT / "scenarios", tmp_path / "scenarios")
    monkeypatch.chdir(tmp_path)
    where = request.node.callspec.id          # README.md:<first line of the block>
    exec(compile(code, f"<{where}>", "exec"), {"__name__": "__readme__"})
    assert capsys.readouterr().out.strip(), "the example printed nothing"
