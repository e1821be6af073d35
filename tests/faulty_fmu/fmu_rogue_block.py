"""FMU ``RogueBlock``: a test double that takes its host process down, built on PzaSlave.

y = u (direct feedthrough).  At the step whose index (0-based count of doStep calls) is
``at``, ``mode`` does: 0 nothing, 1 ``os._exit(0)`` (the process ends, status 0, no
exception anywhere), 2 ``SIGSEGV`` to its own process (as a crashing native FMU), 3 sleep for
an hour (a hung FMU).  Only for the reliability tests of the executor (a check always
reports); not part of the catalogue.
"""
import os
import signal
import time

from .slave import PzaSlave, Var  # packed into the package beside slave.py


class RogueBlock(PzaSlave):
    description = "y = u; at step `at`: mode 1 os._exit(0), 2 SIGSEGV, 3 hangs"
    variables = (
        Var.input("u", 0.0, description="input"),
        Var.output("y", description="u", depends=("u",), getter="output_y"),
        Var.parameter("mode", 0, description="0 none, 1 os._exit(0), 2 SIGSEGV, 3 hang",
                      type="Integer", min=0, max=3),
        Var.parameter("at", 3, description="index of the rogue step", type="Integer", min=0),
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._n = 0

    def output_y(self) -> float:
        return self.u

    def setup(self) -> None:
        pass

    def step(self, t: float, h: float) -> None:
        pass

    def do_step(self, current_time: float, step_size: float) -> bool:
        n, self._n = self._n, self._n + 1
        if n == self.at and self.mode == 1:
            os._exit(0)
        if n == self.at and self.mode == 2:
            os.kill(os.getpid(), signal.SIGSEGV)
        if n == self.at and self.mode == 3:
            time.sleep(3600.0)
        return super().do_step(current_time, step_size)

    def get_state(self):
        return {"n": self._n}

    def set_state(self, state) -> None:
        self._n = state["n"]
