"""FMU ``Sum``: y = k1 u1 + k2 u2 + k3 u3 (signed gains), direct feedthrough."""
from .slave import PzaSlave, Var


class Sum(PzaSlave):
    description = "Signed sum y = k1*u1 + k2*u2 + k3*u3 (direct feedthrough, no state)"
    variables = (
        Var.input("u1", 0.0, description="first input (unit as connected)"),
        Var.input("u2", 0.0, description="second input (unit as connected)"),
        Var.input("u3", 0.0, description="third input (unit as connected)"),
        Var.parameter("k1", 1.0, "1", "gain of u1"),
        Var.parameter("k2", 1.0, "1", "gain of u2"),
        Var.parameter("k3", 0.0, "1", "gain of u3"),
        Var.output("y", description="k1*u1 + k2*u2 + k3*u3 (unit as connected)",
                   depends=("u1", "u2", "u3"), getter="output_y"),
    )

    def output_y(self) -> float:
        return self.k1 * self.u1 + self.k2 * self.u2 + self.k3 * self.u3

    def step(self, t: float, h: float) -> None:
        pass
