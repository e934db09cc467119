"""Interoperability with other FMI tools.

* :mod:`.export_ssp` -- any scenario as an SSP 1.0 package (``pppauv-cosim export-ssp``);
* :mod:`.crosscheck` -- fmi-cross-check submissions for the built FMUs (``pppauv-cosim crosscheck``).

(Reading SSP packages is part of setup: :mod:`pppauv_cosim.setup.ssp`.)
May import: errors, setup, execution.run, fmus, fmu_src.pppmath (units); lxml, fmpy.
"""
