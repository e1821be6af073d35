"""FMU ``FaultyBlock``: a test double that fails on purpose, built on the PzaSlave base.

y = u + 1 (direct feedthrough).  ``fault`` selects what happens at the step whose index
(0-based count of doStep calls) is ``fail_at``: 0 nothing, 1 the step raises (pythonfmu turns it
into fmi2Fatal after :meth:`PzaSlave.fail` logs the message), 2 the step returns False
(``do_step`` -> False, which pythonfmu reports as a failed step without an exception).
Only for the reliability tests; not part of the catalogue.
"""
from .slave import PzaSlave, Var  # packed into the package beside slave.py


class FaultyBlock(PzaSlave):
    description = "y = u + 1; fails at step fail_at (fault 1: raises, 2: returns False)"
    variables = (
        Var.input("u", 0.0, description="input"),
        Var.output("y", description="u + 1", depends=("u",), getter="output_y"),
        Var.parameter("fault", 0, description="0 none, 1 raise, 2 return False",
                      type="Integer", min=0, max=2),
        Var.parameter("fail_at", 5, description="index of the failing step", type="Integer",
                      min=0),
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._n = 0

    def output_y(self) -> float:
        return self.u + 1.0

    def setup(self) -> None:
        pass

    def step(self, t: float, h: float) -> None:
        pass

    def do_step(self, current_time: float, step_size: float) -> bool:
        n, self._n = self._n, self._n + 1
        if n == self.fail_at and self.fault == 1:
            self.fail(f"deliberate fault at step {n} (t = {current_time!r} s)")
        if n == self.fail_at and self.fault == 2:
            self.log(f"{self.instance_name}: deliberate discard at step {n} "
                     f"(t = {current_time!r} s)")
            return False
        return super().do_step(current_time, step_size)

    def get_state(self):
        return {"n": self._n}

    def set_state(self, state) -> None:
        self._n = state["n"]
