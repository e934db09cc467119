"""Where the FMU sources are and where built FMUs go.

* ``PKG`` -- this package's folder (``pppauv_cosim/``; ``orchestrator/`` in a source checkout);
* ``FMU_SRC`` -- the FMU sources and their math: ``pppauv_cosim/fmu_src`` in a wheel,
  ``<checkout>/fmu_src`` in a checkout;
* :func:`scenarios_dir` -- the shipped scenario files (``pppauv_cosim/scenarios`` installed,
  ``<checkout>/scenarios`` in a checkout);
* :func:`source_checkout` -- the repository root, when running from one;
* :func:`build_dir` -- where ``builtin:NAME`` FMUs are built on demand and looked up:
  ``$PPPAUV_BUILD_DIR``; else ``<checkout>/build`` in a source checkout; else the user cache folder
  ``platformdirs.user_cache_dir("pppauv-cosim")/fmus-<version>`` (never site-packages).

May import: the standard library, platformdirs.
"""
from __future__ import annotations

import os
from pathlib import Path

#: the installed package (``pppauv_cosim/``; ``orchestrator/`` in a source checkout)
PKG = Path(__file__).resolve().parents[1]
#: the FMU sources: ``pppauv_cosim/fmu_src`` in a wheel, ``<checkout>/fmu_src`` in a checkout
FMU_SRC = PKG / "fmu_src" if (PKG / "fmu_src" / "pppmath").is_dir() else PKG.parent / "fmu_src"


def source_checkout() -> Path | None:
    """The repository root when this package runs from a source checkout (editable install), else
    None."""
    root = PKG.parent
    if PKG.name == "orchestrator" and (root / "pyproject.toml").is_file() and (root / "fmu_src").is_dir():
        return root
    return None


def build_dir() -> Path:
    """Where ``builtin:`` FMUs are built and found (see the module docstring)."""
    env = os.environ.get("PPPAUV_BUILD_DIR")
    if env:
        return Path(env)
    root = source_checkout()
    if root is not None:
        return root / "build"
    from platformdirs import user_cache_dir

    from .. import __version__
    return Path(user_cache_dir("pppauv-cosim")) / f"fmus-{__version__}"


def spec_path() -> Path:
    """docs/SPEC.md, the specification that "SPEC §N" in messages refers to (shipped with the
    package as pppauv_cosim/docs/SPEC.md)."""
    inside = PKG / "docs" / "SPEC.md"
    return inside if inside.is_file() else PKG.parent / "docs" / "SPEC.md"


def scenarios_dir() -> Path:
    """The folder of the shipped scenario files."""
    inside = PKG / "scenarios"
    return inside if inside.is_dir() else PKG.parent / "scenarios"


#: the native C twins of the pythonfmu blocks (modelName -> the twin's modelName): same variables,
#: same math (fmu_src/native/; docs/ARCHITECTURE.md "Two implementations of every block")
NATIVE_TWINS = {"NativeAuvPlant": "AuvPlant", "NativePPController": "PPController",
                "NativeFormationReference": "FormationReference",
                "NativeOceanDisturbance": "OceanDisturbance",
                "NativeAcousticLink": "AcousticLink", "NativeFollowerReference": "FollowerReference"}


def model_family(model_name: str | None) -> str | None:
    """The pythonfmu block a modelName stands for: ``NativePPController`` -> ``PPController``;
    any other name is its own family."""
    return NATIVE_TWINS.get(model_name, model_name)
