"""Building and locating the built-in FMUs.

* :mod:`.sources` -- where the FMU sources and shipped scenarios are, where built FMUs go;
* :mod:`.build` -- the pythonfmu FMUs, stale checks, build folders (``pppauv-cosim build``);
* :mod:`.native_build` -- the native (C) twins;
* :mod:`.platforms` -- compilers per binary platform (linux64, win64 by mingw-w64 cross
  compilation), flags, and the checks of each shared library (ELF / PE exports and imports).

May import: the standard library, fmpy (headers), pythonfmu (build tool), pefile (optional);
nothing else of the package.
"""
