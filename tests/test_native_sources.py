"""The native FMUs are also source FMUs: the files that modelDescription.xml lists under
<SourceFiles> (names, FMI 2.0 §4.3.1, no patterns) are in sources/ and compile there alone with
the FMI 2.0 headers into a library that exports the FMI functions -- what a tool that builds
source FMUs for its own platform does (fmpy's compile_platform_binary)."""
from __future__ import annotations

import ctypes
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile

import pytest

from pppauv_cosim.fmus.native_build import fmi_headers_dir
from pppauv_cosim.fmus.sources import NATIVE_TWINS

CC = shutil.which("gcc") or shutil.which("cc")


@pytest.mark.skipif(CC is None, reason="no C compiler")
@pytest.mark.parametrize("name", sorted(NATIVE_TWINS))
def test_sources_folder_compiles_alone(fmus, tmp_path, name):
    from pppauv_cosim.fmus.native_build import build_native

    fmu = build_native(name)
    with zipfile.ZipFile(fmu) as z:
        md = ET.fromstring(z.read("modelDescription.xml"))
        listed = [f.get("name") for f in md.find("CoSimulation/SourceFiles")]
        src = [n for n in z.namelist() if n.startswith("sources/")]
        z.extractall(tmp_path, members=src)
    assert listed and not any(c in f for f in listed for c in "*?["), listed
    d = tmp_path / "sources"
    assert all((d / f).is_file() for f in listed), (listed, src)
    lib = tmp_path / f"{name}.so"
    r = subprocess.run([CC, "-shared", "-fPIC", "-O1", "-I", str(d), "-I", str(fmi_headers_dir()),
                        *(str(d / f) for f in listed), "-o", str(lib), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    so = ctypes.CDLL(str(lib))
    so.fmi2GetVersion.restype = ctypes.c_char_p
    assert so.fmi2GetVersion() == b"2.0"
    for fn in ("fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2SerializeFMUstate"):
        assert hasattr(so, fn)
