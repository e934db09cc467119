"""pppauv-cosim orchestrator: scenario loading, setup checks, master algorithm, results."""
__version__ = "0.1.0"
