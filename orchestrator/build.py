"""`pppauv-cosim build`: build the four FMUs from fmu_src/ into build/ (issue 2).

Filled in by the FMU work; the public API is fixed:

* ``BUILTIN_FMUS`` -- tuple of the built-in FMU names
  ("AuvPlant", "PPController", "FormationReference", "OceanDisturbance").
* ``build_dir()`` -- the folder the FMUs are written to (``<repo>/build`` or ``$PPPAUV_BUILD_DIR``).
* ``ensure_built(names=None, force=False, log=print) -> dict[str, pathlib.Path]`` -- builds the
  named FMUs if missing or stale and returns their paths.
* ``builtin_path(name) -> pathlib.Path`` -- ``ensure_built([name])[name]``.
"""
