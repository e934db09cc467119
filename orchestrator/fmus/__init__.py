"""Building and locating the built-in FMUs.

* :mod:`.build` -- the pythonfmu FMUs, stale checks, build folders (``pppauv-cosim build``);
* :mod:`.native_build` -- the native (C) twins with gcc.

May import: the standard library, fmpy (headers), pythonfmu (build tool); nothing else of the
package.
"""
