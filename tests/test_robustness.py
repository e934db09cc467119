"""Nothing a user or an FMU does destroys data, hangs the command or leaves a run "running"
(docs/robustness.md):

* ``--out DIR --overwrite`` removes only a folder this tool made (its marker file with the format
  tag), also through a symlink; anything else is refused naming what was found, and no lock file
  is left in a refused folder."""
from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path

import pytest

from cosim_util import fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.cli import main
from pppauv_cosim.results import runfolder, runlock


def cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def status(d):
    return json.loads((Path(d) / "status.json").read_text())


@pytest.fixture
def loop(tmp_path, fixture_fmus):
    return write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"), name="loop.toml")


# ----------------------------------------------------------------------------------------------
# --overwrite


def _user_folder(d: Path) -> dict:
    """A folder that is not a run folder although it holds a metadata.json and a status.json."""
    (d / "src").mkdir(parents=True)
    files = {d / "thesis.tex": "\\documentclass{article}", d / "src" / "main.c": "int main;",
             d / "metadata.json": "{}", d / "status.json": '{"status": "ok"}'}
    for p, text in files.items():
        p.write_text(text)
    return files


def _unchanged(d: Path, files: dict):
    for p, text in files.items():
        assert p.read_text() == text, p
    assert not (d / runlock.LOCK_NAME).exists()
    assert not (d / runfolder.MARKER_NAME).exists()


def test_overwrite_refuses_a_folder_this_tool_did_not_make(tmp_path, loop):
    d = tmp_path / "thesis"
    files = _user_folder(d)
    for more in ([], ["--overwrite"]):
        rc, _, err = cli(loop, "-q", "--out", d, *more)
        assert rc == 2, err
        (line,) = [ln for ln in err.splitlines() if ln.startswith("error: ")]
        assert line.startswith("error: --out: "), line
        if more:
            assert "not a pppauv-cosim run folder" in line and runfolder.MARKER_NAME in line
            assert "thesis.tex" in line and "src/" in line, line
        _unchanged(d, files)


def test_overwrite_through_a_symlink_is_refused_the_same(tmp_path, loop):
    d = tmp_path / "thesis"
    files = _user_folder(d)
    link = tmp_path / "link"
    link.symlink_to(d)
    rc, _, err = cli(loop, "-q", "--out", link, "--overwrite")
    assert rc == 2 and "not a pppauv-cosim run folder" in err, err
    _unchanged(d, files)
    assert link.is_symlink()


def test_a_marker_that_is_a_symlink_or_of_another_format_is_not_ours(tmp_path, loop):
    good = tmp_path / "good"
    assert cli(loop, "-q", "--out", good)[0] == 0
    assert runfolder.is_run_folder(good)
    d = tmp_path / "faked"
    files = _user_folder(d)
    (d / runfolder.MARKER_NAME).symlink_to(good / runfolder.MARKER_NAME)
    rc, _, err = cli(loop, "-q", "--out", d, "--overwrite")
    assert rc == 2 and "not a regular file" in err, err
    for p, text in files.items():
        assert p.read_text() == text
    (d / runfolder.MARKER_NAME).unlink()
    (d / runfolder.MARKER_NAME).write_text("pppauv-cosim run folder, format 999\n")
    rc, _, err = cli(loop, "-q", "--out", d, "--overwrite")
    assert rc == 2 and "format 999" in err, err
    for p, text in files.items():
        assert p.read_text() == text
    assert not (d / runlock.LOCK_NAME).exists()


def test_overwrite_replaces_a_run_folder_and_keeps_it_marked(tmp_path, loop):
    d = tmp_path / "run"
    assert cli(loop, "-q", "--out", d)[0] == 0
    assert runfolder.is_run_folder(d)
    (d / "stray.txt").write_text("a file the last run left")
    (d / "sub").mkdir()
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("keep")
    (d / "sub" / "link").symlink_to(outside)        # a link is removed, never followed
    (d / "link2").symlink_to(outside)
    first = status(d)["pid"]
    rc, _, err = cli(loop, "-q", "--out", d, "--overwrite")
    assert rc == 0, err
    assert not (d / "stray.txt").exists() and not (d / "sub").exists()
    assert (outside / "keep.txt").read_text() == "keep"
    assert runfolder.is_run_folder(d) and status(d)["status"] == "ok"
    assert status(d)["pid"] == first      # the same process made both runs
    # a run folder from outputs.directory is marked too
    assert cli(loop, "-q")[0] == 0
    (auto,) = sorted((tmp_path / "runs").iterdir())
    assert runfolder.is_run_folder(auto)


def test_a_non_empty_folder_without_overwrite_gets_no_lock_file(tmp_path, loop):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("x")
    rc, _, err = cli(loop, "-q", "--out", d)
    assert rc == 2 and "exists and is not empty" in err, err
    assert sorted(p.name for p in d.iterdir()) == ["notes.txt"]
