"""Test fixture: doStep hangs once t >= hang_time -- for good (hang_seconds = 0, an endless
loop in Python that only SIGKILL ends) or for hang_seconds of wall time (one slow step). With
the environment variable FIXTURE_HANG_FILE set, that file is created when the endless hang
begins (tests wait on it)."""
import os
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FixtureHang(Fmi2Slave):
    description = "test fixture: hangs in doStep"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.hang_time = 0.5
        self.hang_seconds = 0.0
        self.y = 0.0
        self._slept = False
        self.register_variable(Real("hang_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("hang_seconds", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if current_time >= self.hang_time - 1e-12 and not self._slept:
            if self.hang_seconds > 0.0:
                time.sleep(self.hang_seconds)
                self._slept = True
            else:
                mark = os.environ.get("FIXTURE_HANG_FILE")
                if mark:
                    with open(mark, "w") as fh:
                        fh.write(f"{os.getpid()}\n")
                while True:
                    time.sleep(0.01)
        self.y = current_time + step_size
        return True
