"""Cheap stale checks (issue 10 item 5): a hash remembered by the stat stamps of its inputs is
recomputed whenever an input changes -- content, size, a replaced file, a file added to a folder --
and never stored while an input is too fresh to be told apart by its time stamps."""
from __future__ import annotations

import os
import shutil

import pytest

from pppauv_cosim.fmus import build, native_build as nb, stamps


@pytest.fixture()
def stamp_dir(tmp_path, monkeypatch):
    d = tmp_path / "stamps"
    monkeypatch.setenv("PPPAUV_STAMP_DIR", str(d))
    return d


def _counting(fn):
    calls = []

    def compute():
        calls.append(1)
        return fn()
    return compute, calls


def test_a_value_is_remembered_until_an_input_changes(stamp_dir, tmp_path, monkeypatch):
    monkeypatch.setattr(stamps, "RACY_NS", 0)      # the files below are seconds old at most
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("one")
    b.write_text("two")
    compute, calls = _counting(lambda: a.read_text() + b.read_text())
    assert stamps.remembered("t", "k", [a, b], compute) == "onetwo"
    assert stamps.remembered("t", "k", [a, b], compute) == "onetwo" and len(calls) == 1
    # same size, mtime put back: the new ctime (and a new inode, below) still shows the edit
    st = a.stat()
    a.write_text("ONE")
    os.utime(a, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert stamps.remembered("t", "k", [a, b], compute) == "ONEtwo" and len(calls) == 2
    tmp = tmp_path / "b.new"
    tmp.write_text("TWO")
    shutil.copystat(b, tmp)
    os.replace(tmp, b)
    assert stamps.remembered("t", "k", [a, b], compute) == "ONETWO" and len(calls) == 3
    # another input list, another extra text, a missing input: computed again
    c = tmp_path / "c.txt"
    c.write_text("3")
    assert stamps.remembered("t", "k", [a, b, c], compute) == "ONETWO" and len(calls) == 4
    assert stamps.remembered("t", "k", [a, b, c], compute, extra="x") and len(calls) == 5
    c.unlink()
    stamps.remembered("t", "k", [a, b, c], compute, extra="x")
    stamps.remembered("t", "k", [a, b, c], compute, extra="x")
    assert len(calls) == 6          # stamped as missing ...
    c.write_text("3")
    stamps.remembered("t", "k", [a, b, c], compute, extra="x")
    assert len(calls) == 7          # ... until it appears
    assert stamps.remembered("t", "k", [a], lambda: None) is None
    assert stamps.remembered("t", "k", [a], lambda: 8) == 8       # None is never stored


def test_fresh_inputs_are_not_stamped(stamp_dir, tmp_path):
    a = tmp_path / "a.txt"
    a.write_text("fresh")
    compute, calls = _counting(lambda: a.read_text())
    for _ in range(3):
        assert stamps.remembered("t", "k", [a], compute) == "fresh"
    assert len(calls) == 3 and not any(stamp_dir.glob("*.json"))


def test_a_corrupt_stamp_or_no_cache_folder_only_costs_a_computation(tmp_path, monkeypatch):
    monkeypatch.setattr(stamps, "RACY_NS", 0)
    a = tmp_path / "a.txt"
    a.write_text("x")
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("PPPAUV_STAMP_DIR", str(blocker / "stamps"))    # cannot be created
    assert stamps.remembered("t", "k", [a], lambda: 1) == 1
    monkeypatch.setenv("PPPAUV_STAMP_DIR", str(tmp_path / "s"))
    stamps.remembered("t", "k", [a], lambda: 1)
    (f,) = (tmp_path / "s").glob("*.json")
    f.write_text("{not json")
    assert stamps.remembered("t", "k", [a], lambda: 2) == 2


def test_native_source_hash_follows_an_edit_after_being_remembered(stamp_dir, tmp_path,
                                                                   monkeypatch):
    monkeypatch.setattr(stamps, "RACY_NS", 0)
    root = tmp_path / "root"
    for sub in ("native", "models", "pppmath"):
        shutil.copytree(nb.FMU_SRC / sub, root / sub, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(nb, "ROOT", root)
    monkeypatch.setattr(nb, "MODELS", root / "models")
    monkeypatch.setattr(nb, "MATH", root / "pppmath")
    monkeypatch.setattr(nb, "NATIVE_ROOT", root / "native")
    monkeypatch.setattr(nb, "COMMON", root / "native" / "common")
    monkeypatch.setattr(nb, "GENERATOR", root / "native" / "generate.py")
    name = "NativeAuvPlant"
    before = nb.source_hash(name)
    assert nb.source_hash(name) == before == nb._compute_source_hash(name)
    assert any(stamp_dir.glob("native-source-*.json"))        # remembered
    src = root / "native" / "plant" / "auv_plant.c"
    text = src.read_text()
    st = src.stat()
    src.write_text(text.replace("const", "CONST", 1))             # same size, same mtime
    os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns))
    after = nb.source_hash(name)
    assert after != before and after == nb._compute_source_hash(name)
    (root / "native" / "common" / "extra.h").write_text("/* a new header */\n")
    assert nb.source_hash(name) not in (before, after)


def test_pythonfmu_source_hash_follows_an_edit_after_being_remembered(stamp_dir, tmp_path,
                                                                      monkeypatch):
    monkeypatch.setattr(stamps, "RACY_NS", 0)
    math_copy = tmp_path / "pppmath"
    shutil.copytree(build.MATH, math_copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(build, "MATH", math_copy)
    before = build.source_hash("AuvPlant")
    assert build.source_hash("AuvPlant") == before == build._compute_source_hash("AuvPlant")
    (math_copy / "vehicle.py").write_text((math_copy / "vehicle.py").read_text() + "# edit\n")
    assert build.source_hash("AuvPlant") != before
    (math_copy / "new_module.py").write_text("X = 1\n")
    assert build.source_hash("AuvPlant") == build._compute_source_hash("AuvPlant")


def test_up_to_date_fmus_are_returned_without_the_build_lock(fmus, monkeypatch):
    def no_lock(folder):
        raise AssertionError("the build lock was taken for up-to-date FMUs")

    monkeypatch.setattr(build, "_build_lock", no_lock)
    logs = []
    paths = build.ensure_built(log=logs.append)
    assert paths == fmus and len(logs) == len(build.BUILTIN_FMUS) and all(m.endswith("is up to date") for m in logs)
    with pytest.raises(AssertionError, match="build lock"):
        build.ensure_built(["AuvPlant"], force=True, log=None)
    with pytest.raises(AssertionError, match="build lock"):   # unknown: the locked way says so
        build.ensure_built(["NoSuchFmu"], log=None)


def test_a_compiler_cache_wrappers_target_is_asked_every_time(tmp_path, monkeypatch):
    """`cc -dumpmachine` is remembered under the compiler's file; a wrapper such as ccache is not
    the compiler (the one it runs can change or go), so its answer is not remembered."""
    from pppauv_cosim.fmus import platforms

    monkeypatch.setenv("PPPAUV_STAMP_DIR", str(tmp_path / "stamps"))
    monkeypatch.setattr(stamps, "RACY_NS", 0)
    answer = tmp_path / "target.txt"
    answer.write_text("x86_64-w64-mingw32\n")
    for name in ("ccache", "realcc"):
        exe = tmp_path / name
        exe.write_text(f"#!/bin/sh\ncat {answer}\n")
        exe.chmod(0o755)
        os.utime(exe, ns=(1, 1))                      # old enough to be stamped
        (tmp_path / f"x86_64-w64-mingw32-gcc-{name}").symlink_to(exe)
    wrapped = str(tmp_path / "x86_64-w64-mingw32-gcc-ccache")
    real = str(tmp_path / "x86_64-w64-mingw32-gcc-realcc")
    monkeypatch.setattr(platforms, "_TARGETS", {})
    assert platforms._dumpmachine(wrapped) == "x86_64-w64-mingw32"
    assert platforms._dumpmachine(real) == "x86_64-w64-mingw32"
    answer.write_text("i686-w64-mingw32\n")           # the compiler behind the wrapper changed
    monkeypatch.setattr(platforms, "_TARGETS", {})     # a new process
    assert platforms._dumpmachine(wrapped) == "i686-w64-mingw32"
    assert platforms._dumpmachine(real) == "x86_64-w64-mingw32"      # remembered: same file
