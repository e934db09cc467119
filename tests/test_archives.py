"""Hostile archives (issue 13 items 1 and 2): FMUs and SSP packages whose zip holds members with
absolute paths, drive letters, backslashes, '..', symbolic links or special files, too many
members, too many bytes or a zip-bomb ratio are one-line setup errors naming the member (exit 2)
in ``check``, in the worker and in-process; SSP sources outside the package are refused; the
SSP extraction cache is private and verified, a planted copy is never used.

The archives are generated here from the fixture FMUs (zipfile with crafted ZipInfo)."""
from __future__ import annotations

import contextlib
import hashlib
import io
import os
import stat
import zipfile
from pathlib import Path

import pytest

from cosim_util import fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.cli import main


def cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def rewrite(src: Path, dst: Path, extra=(), drop=(), replace=None):
    """Copy the zip ``src`` to ``dst`` without the members ``drop``, with ``replace``
    {name: bytes}, plus ``extra`` [(ZipInfo or name, bytes)]."""
    replace = replace or {}
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if info.filename in drop:
                continue
            zout.writestr(info, replace.get(info.filename, zin.read(info.filename)))
        for info, data in extra:
            zout.writestr(info, data)
    return dst


def member(name, mode=None) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name)
    info.compress_type = zipfile.ZIP_DEFLATED
    if mode is not None:
        info.create_system = 3
        info.external_attr = mode << 16
    return info


HOSTILE = {   # case -> (member, data, words the message must contain)
    "absolute": (lambda: member("/tmp/pppauv-evil.txt"), b"x", "absolute path"),
    "drive": (lambda: member("C:/evil.txt"), b"x", "drive letter"),
    "backslash": (lambda: member("resources\\evil.txt"), b"x", "backslash"),
    "dotdot": (lambda: member("resources/../../evil.txt"), b"x", "'..'"),
    "symlink": (lambda: member("resources/link", stat.S_IFLNK | 0o777), b"/etc/passwd",
                "symbolic link"),
    "fifo": (lambda: member("resources/fifo", stat.S_IFIFO | 0o644), b"", "special file"),
    "bomb": (lambda: member("resources/zeros.bin"), b"\0" * (8 << 20), "zip bomb"),
}


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("archives")


def hostile_fmu(fx, work, case) -> Path:
    make, data, _ = HOSTILE[case]
    return rewrite(fx["FixtureGain"], work / f"gain-{case}.fmu", extra=[(make(), data)])


def scenario(fx, work, gain: Path, name: str) -> Path:
    d = work / name
    d.mkdir(exist_ok=True)
    fx = dict(fx, FixtureGain=gain)
    return write(d, loop_toml(fx, d / "runs"))


def one_error_line(rc, err, *needles):
    assert rc == 2, (rc, err)
    assert "internal error" not in err and "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("mode", ["check", "worker", "in-process"])
@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_fmu_members_are_setup_errors(fixture_fmus, work, case, mode):
    fmu = hostile_fmu(fixture_fmus, work, case)
    sc = scenario(fixture_fmus, work, fmu, f"{case}-{mode}")
    if mode == "check":
        rc, out, err = cli("check", sc)
    else:
        rc, out, err = cli(sc, "-q", "--no-postprocess", *(["--in-process"] if mode ==
                                                             "in-process" else []))
    line = one_error_line(rc, err, HOSTILE[case][2], "gain-")
    if case not in ("bomb",):
        assert "member '" in line, line
    assert not (work / f"{case}-{mode}" / "runs").exists() or not any(
        (work / f"{case}-{mode}" / "runs").iterdir()), "no run folder for a setup error"
    assert not Path("/tmp/pppauv-evil.txt").exists()


def test_limits_on_member_count_and_size_are_named(fixture_fmus, work, monkeypatch):
    fmu = fixture_fmus["FixtureGain"]
    sc = scenario(fixture_fmus, work, fmu, "limits")
    monkeypatch.setenv("PPPAUV_MAX_ARCHIVE_MEMBERS", "3")
    rc, _, err = cli("check", sc)
    one_error_line(rc, err, "MAX_ARCHIVE_MEMBERS", "PPPAUV_MAX_ARCHIVE_MEMBERS")
    monkeypatch.delenv("PPPAUV_MAX_ARCHIVE_MEMBERS")
    monkeypatch.setenv("PPPAUV_MAX_ARCHIVE_BYTES", "1000")
    rc, _, err = cli("check", sc)
    one_error_line(rc, err, "MAX_ARCHIVE_BYTES", "PPPAUV_MAX_ARCHIVE_BYTES")
    monkeypatch.delenv("PPPAUV_MAX_ARCHIVE_BYTES")
    rc, out, err = cli("check", sc)
    assert rc == 0, err


def test_a_large_modelDescription_is_refused_before_parsing(fixture_fmus, work, monkeypatch):
    monkeypatch.setenv("PPPAUV_MAX_MODEL_DESCRIPTION_BYTES", "2000")
    sc = scenario(fixture_fmus, work, fixture_fmus["FixtureGain"], "md-size")
    rc, _, err = cli("check", sc)
    one_error_line(rc, err, "modelDescription.xml is", "PPPAUV_MAX_MODEL_DESCRIPTION_BYTES")


def test_a_whitespace_bomb_modelDescription_is_refused(fixture_fmus, work):
    """A modelDescription padded with 64 MiB of spaces (the issue's 2 GB case, smaller): refused
    by its declared size, nothing is decompressed."""
    src = fixture_fmus["FixtureGain"]
    with zipfile.ZipFile(src) as zf:
        md = zf.read("modelDescription.xml")
    padded = md.replace(b"?>", b"?>" + b" " * (64 << 20), 1)
    fmu = rewrite(src, work / "gain-mdbomb.fmu", replace={"modelDescription.xml": padded})
    sc = scenario(fixture_fmus, work, fmu, "md-bomb")
    rc, _, err = cli("check", sc)
    one_error_line(rc, err, "gain-mdbomb.fmu", "limit MAX_", "PPPAUV_MAX_")


def test_a_foreign_architecture_is_named_at_setup(fixture_fmus, work):
    """A valid ELF shared object of another architecture (e_machine patched to AArch64 or
    x86-64): a setup error naming both, not "cannot open shared object file"."""
    import platform

    src = fixture_fmus["FixtureGain"]
    with zipfile.ZipFile(src) as zf:
        name = next(n for n in zf.namelist() if n.startswith("binaries/linux64/") and
                    n.endswith(".so"))
        data = bytearray(zf.read(name))
    if platform.machine().lower() not in ("x86_64", "amd64", "aarch64", "arm64"):
        pytest.skip(f"no foreign architecture chosen for {platform.machine()}")
    other = 183 if data[18:20] == b"\x3e\x00" else 62
    data[18:20] = other.to_bytes(2, "little")
    fmu = rewrite(src, work / "gain-arch.fmu", replace={name: bytes(data)})
    sc = scenario(fixture_fmus, work, fmu, "arch")
    for args in (("check", sc), (sc, "-q", "--no-postprocess")):
        rc, _, err = cli(*args)
        line = one_error_line(rc, err, "gain-arch.fmu")
        assert ("AArch64" if other == 183 else "x86-64") in line, line
        assert "this machine is" in line, line


def test_binary_problem_knows_mach_o_and_pe():
    from pppauv_cosim.setup.fmu_files import _binary_problem

    pe = bytearray(256)
    pe[:2] = b"MZ"
    pe[60:64] = (128).to_bytes(4, "little")
    pe[128:132] = b"PE\0\0"
    pe[132:134] = (0xAA64).to_bytes(2, "little")
    assert "ARM64" in _binary_problem(bytes(pe), "win64", machine="AMD64")
    assert _binary_problem(bytes(pe), "win64", machine="ARM64") is None
    macho = b"\xcf\xfa\xed\xfe" + (0x0100000C).to_bytes(4, "little") + bytes(24)
    assert "ARM64" in _binary_problem(macho, "darwin64", machine="x86_64")
    assert _binary_problem(macho, "darwin64", machine="arm64") is None


# ----------------------------------------------------------------------------------------------
# SSP packages


@pytest.fixture()
def ssp_cache(tmp_path, monkeypatch):
    d = tmp_path / "ssp-cache"
    monkeypatch.setenv("PPPAUV_SSP_CACHE", str(d))
    return d


@pytest.fixture(scope="module")
def package(fixture_fmus, tmp_path_factory):
    from pppauv_cosim.interop.export_ssp import export_ssp

    d = tmp_path_factory.mktemp("ssp-src")
    sc = write(d, loop_toml(fixture_fmus, d / "runs"))
    return Path(export_ssp(sc, d / "loop.ssp")["path"])


def _fmu_member(path):
    with zipfile.ZipFile(path) as zf:
        return next(n for n in zf.namelist() if n.endswith("FixtureGain.fmu"))


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_ssp_members_are_setup_errors(package, tmp_path, ssp_cache, case):
    make, data, words = HOSTILE[case]
    ssp = rewrite(package, tmp_path / f"{case}.ssp", extra=[(make(), data)])
    for args in (("check", ssp), (ssp, "-q", "--no-postprocess", "--out", tmp_path / "run")):
        rc, _, err = cli(*args)
        one_error_line(rc, err, words, f"{case}.ssp")
    assert not (tmp_path / "run").exists()


def test_a_hostile_fmu_inside_an_ssp_is_a_setup_error(package, fixture_fmus, tmp_path,
                                                      ssp_cache):
    bad = hostile_fmu(fixture_fmus, tmp_path, "symlink")
    ssp = rewrite(package, tmp_path / "inner.ssp",
                  replace={_fmu_member(package): bad.read_bytes()})
    rc, _, err = cli(ssp, "-q", "--no-postprocess", "--out", tmp_path / "run")
    one_error_line(rc, err, "symbolic link", "inner.ssp")


def _ssd_text(path):
    with zipfile.ZipFile(path) as zf:
        return zf.read("SystemStructure.ssd").decode("utf-8")


@pytest.mark.parametrize("how", ["file-uri", "dotdot"])
def test_ssp_sources_outside_the_package_are_refused(package, fixture_fmus, tmp_path,
                                                     ssp_cache, how):
    name = _fmu_member(package)
    outside = fixture_fmus["FixtureGain"]
    if how == "file-uri":
        src = outside.resolve().as_uri()
    else:                                   # the package as a folder, a source beside it
        src = "../" + outside.name
    text = _ssd_text(package).replace(f'source="{name}"', f'source="{src}"')
    assert src in text
    if how == "file-uri":
        target = rewrite(package, tmp_path / "outside.ssp",
                         replace={"SystemStructure.ssd": text.encode()})
    else:
        target = tmp_path / "pkg"
        target.mkdir()
        with zipfile.ZipFile(package) as zf:
            zf.extractall(target)
        (target / "SystemStructure.ssd").write_text(text)
        (tmp_path / outside.name).write_bytes(outside.read_bytes())
        target = target / "SystemStructure.ssd"
    rc, _, err = cli("check", target)
    one_error_line(rc, err, "outside the package")


def test_a_planted_cache_folder_is_not_used(package, fixture_fmus, tmp_path, ssp_cache):
    """Someone plants a folder for this package's content hash in the cache (with a different
    FMU inside): the run uses the package's own FMU."""
    from pppauv_cosim.execution.run import setup

    digest = hashlib.sha256(package.read_bytes()).hexdigest()
    name = _fmu_member(package)
    with zipfile.ZipFile(package) as zf:
        own = hashlib.sha256(zf.read(name)).hexdigest()
    planted = rewrite(fixture_fmus["FixtureGain"], tmp_path / "planted.fmu",
                      extra=[(member("resources/planted.txt"), b"planted")])
    ssp_cache.mkdir(mode=0o700)
    for n in (20, 32, 64):                   # whatever prefix length a version uses
        d = ssp_cache / digest[:n]
        (d / Path(name).parent).mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(package) as zf:
            zf.extract("SystemStructure.ssd", d)
        (d / name).write_bytes(planted.read_bytes())
        (d / ".complete").write_text(digest + "\n")
    def gain_sha(system):
        (sha,) = {f.sha256 for f in system.fmus.values() if f.path.name == Path(name).name}
        return sha

    assert gain_sha(setup(package)) == own, "the planted FMU was used"
    assert gain_sha(setup(package)) == own          # the verified copy is reused


def test_a_cache_folder_of_someone_else_is_not_used(package, tmp_path, ssp_cache):
    from pppauv_cosim.execution.run import setup

    ssp_cache.mkdir(mode=0o777)
    os.chmod(ssp_cache, 0o777)                         # writable by everyone: not private
    system = setup(package)
    path = next(iter(system.fmus.values())).path
    assert ssp_cache not in Path(path).parents, path
    if hasattr(os, "getuid") and os.getuid() == 0:      # root: a folder owned by nobody
        other = tmp_path / "other-cache"
        other.mkdir(mode=0o700)
        os.chown(other, 65534, 65534)
        os.environ["PPPAUV_SSP_CACHE"] = str(other)
        system = setup(package)
        path = next(iter(system.fmus.values())).path
        assert other not in Path(path).parents, path


def test_the_default_cache_is_private_to_the_user(monkeypatch, tmp_path):
    from pppauv_cosim.setup import ssp

    monkeypatch.delenv("PPPAUV_SSP_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    root = ssp.cache_root()
    import tempfile

    assert Path(tempfile.gettempdir()) not in root.parents or str(tmp_path) in str(root)
    from pppauv_cosim.setup.archives import private_dir

    p = private_dir(root)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o700


def test_extraction_of_selected_members_checks_every_member(tmp_path):
    """safe_extract(members=...) writes only the accepted members; every member is still checked
    (issue 10 item 5: a run extracts what it needs on this platform, slots.runtime_member)."""
    import zipfile as _zf

    from pppauv_cosim.execution.slots import runtime_member
    from pppauv_cosim.setup.archives import UnsafeArchive, safe_extract

    fmu = tmp_path / "x.fmu"
    with _zf.ZipFile(fmu, "w") as z:
        for n in ("modelDescription.xml", "binaries/linux64/x.so", "binaries/win64/x.dll",
                  "resources/data.txt", "sources/x.c", "documentation/index.html"):
            z.writestr(n, n)
    out = safe_extract(fmu, tmp_path / "out", members=lambda n: runtime_member(n, "linux64"))
    got = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert got == ["binaries/linux64/x.so", "modelDescription.xml", "resources/data.txt"]
    bad = tmp_path / "bad.fmu"
    with _zf.ZipFile(bad, "w") as z:
        z.writestr("modelDescription.xml", "x")
        z.writestr("sources/../../evil.c", "x")      # not extracted, still refused
    with pytest.raises(UnsafeArchive):
        safe_extract(bad, tmp_path / "out2", members=lambda n: runtime_member(n, "linux64"))
    assert not (tmp_path / "out2").exists()
