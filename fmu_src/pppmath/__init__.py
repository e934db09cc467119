"""Pure math of pppauv-cosim (SPEC.md): no FMI imports, scalar Python in the hot paths.

This package is bundled into every FMU's resources/ as the top-level package ``pppmath``;
inside it, modules import each other relatively only.
"""
