"""``python -m pppauv_cosim.campaigns [ARGS]``: the sweep command line (``--run-one FILE`` runs one
campaign run; the Dask task starts it this way)."""
import sys

from .cli import main

sys.exit(main())
