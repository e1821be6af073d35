"""FMU ``RogueBlock``: a test double that takes its host process down, built on PzaSlave.

y = u (direct feedthrough).  At the step whose index (0-based count of doStep calls) is
``at``, ``mode`` does: 0 nothing, 1 ``os._exit(0)`` (the process ends, status 0, no
exception anywhere), 2 ``SIGSEGV`` to its own process (as a crashing native FMU), 3 sleep for
an hour (a hung FMU), 4 leave a mark in its process (an environment variable, as an FMU's
global state or a loaded library stays) and fail if a mark was there already (another
system ran in the same process before).  Only for the reliability tests of the executor (a check always
reports); not part of the catalogue.
"""
import os
import signal
import time

from .slave import PzaSlave, Var  # packed into the package beside slave.py

_MARK = "PZA_ROGUE_BLOCK_RAN"


class RogueBlock(PzaSlave):
    description = "y = u; at step `at`: mode 1 os._exit(0), 2 SIGSEGV, 3 hangs, 4 marks"
    variables = (
        Var.input("u", 0.0, description="input"),
        Var.output("y", description="u", depends=("u",), getter="output_y"),
        Var.parameter("mode", 0, description="0 none, 1 os._exit(0), 2 SIGSEGV, 3 hang, "
                                              "4 mark the process",
                      type="Integer", min=0, max=4),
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
        if n == self.at and self.mode == 4:
            if _MARK in os.environ:
                raise RuntimeError(f"a RogueBlock of another system ran in this process "
                                   f"before (pid {os.environ[_MARK]})")
            os.environ[_MARK] = str(os.getpid())
        return super().do_step(current_time, step_size)

    def get_state(self):
        return {"n": self._n}

    def set_state(self, state) -> None:
        self._n = state["n"]
