"""The package versions of metadata.json (issue 10 item 5): the same content as asking
importlib.metadata on every run, remembered across runs under the stat stamps of sys.path."""
from __future__ import annotations

import sys
from importlib import metadata

from pppauv_cosim.execution import versions
from pppauv_cosim.fmus import stamps


def _expected():
    out = {}
    for pkg in versions.PACKAGES:
        mod = sys.modules.get(pkg)
        if mod is not None and isinstance(getattr(mod, "__version__", None), str):
            out[pkg] = mod.__version__
            continue
        try:
            out[pkg] = metadata.version(pkg)
        except Exception:
            out[pkg] = None
    if out["pppauv-cosim"] is None:
        import pppauv_cosim
        out["pppauv-cosim"] = pppauv_cosim.__version__ + " (source tree)"
    return out


def test_the_versions_are_the_ones_importlib_metadata_gives(tmp_path, monkeypatch):
    monkeypatch.setenv("PPPAUV_STAMP_DIR", str(tmp_path))
    monkeypatch.setattr(stamps, "RACY_NS", 0)
    first = versions.package_versions()
    assert first == _expected() and first["fmpy"] and first["numpy"]
    assert any(tmp_path.glob("versions-*.json"))
    calls = []
    monkeypatch.setattr(versions, "_lookup", lambda pk: calls.append(1) or {})
    assert versions.package_versions() == first and not calls        # remembered


def test_a_new_distribution_on_sys_path_is_seen(tmp_path, monkeypatch):
    monkeypatch.setenv("PPPAUV_STAMP_DIR", str(tmp_path / "stamps"))
    monkeypatch.setattr(stamps, "RACY_NS", 0)
    site = tmp_path / "site"
    site.mkdir()
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr(versions, "PACKAGES", versions.PACKAGES + ("pppauv-fake-dist",))
    pk = versions.PACKAGES
    assert versions.installed_versions(pk)["pppauv-fake-dist"] is None
    assert versions.installed_versions(pk)["pppauv-fake-dist"] is None
    info = site / "pppauv_fake_dist-1.2.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: pppauv-fake-dist\nVersion: 1.2.3\n")
    assert versions.installed_versions(pk)["pppauv-fake-dist"] == "1.2.3"
    assert versions.package_versions(pk)["pppauv-fake-dist"] == "1.2.3"


def test_other_changes_of_a_path_folder_do_not_count(tmp_path, monkeypatch):
    """A run folder made in the current directory (sys.path[0] of `python -m`) keeps the stamp."""
    monkeypatch.setattr(stamps, "RACY_NS", 0)
    site = tmp_path / "site"
    site.mkdir()
    (site / "a-1.0.dist-info").mkdir()
    before, ok = versions.distribution_signature([str(site)])
    (site / "runs").mkdir()
    (site / "notes.txt").write_text("x")
    assert versions.distribution_signature([str(site)]) == (before, ok) and ok
    (site / "b-2.0.dist-info").mkdir()
    assert versions.distribution_signature([str(site)])[0] != before


def test_an_unreadable_distribution_entry_is_not_stamped(tmp_path, monkeypatch):
    """A dangling *.dist-info link makes the folder's signature unknown: looked up every time
    (a stamp over it would hide later installs in that folder)."""
    monkeypatch.setattr(stamps, "RACY_NS", 0)
    site = tmp_path / "site"
    site.mkdir()
    (site / "broken-1.0.dist-info").symlink_to(tmp_path / "nowhere")
    sig, ok = versions.distribution_signature([str(site)])
    assert not ok
    sig2, ok2 = versions.distribution_signature([str(tmp_path / "missing")])
    assert ok2 and sig2 == [[str(tmp_path / "missing"), None]]


def test_one_record_per_interpreter_whatever_the_current_directory(tmp_path, monkeypatch):
    monkeypatch.setenv("PPPAUV_STAMP_DIR", str(tmp_path / "stamps"))
    monkeypatch.setattr(stamps, "RACY_NS", 0)
    for d in ("a", "b", "c"):
        (tmp_path / d).mkdir()
        monkeypatch.chdir(tmp_path / d)
        monkeypatch.setattr(sys, "path", [""] + [p for p in sys.path if p])
        versions.installed_versions()
    assert len(list((tmp_path / "stamps").glob("versions-*.json"))) == 1
