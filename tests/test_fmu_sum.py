"""The Sum FMU through fmpy: feedthrough, state, and rejection of bad values."""
import math

import numpy as np
import pytest

from orchestration.fmu import FMUError


def test_sum_is_signed_weighted_sum(fmu_instance):
    s = fmu_instance("Sum", "output", k1=1.0, k2=-2.0, k3=0.5)
    rng = np.random.default_rng(1)
    for n in range(20):
        u = rng.normal(size=3)
        s.set(u1=u[0], u2=u[1], u3=u[2])
        # direct feedthrough: the output follows the inputs at the same communication point
        assert s.get("y")[0] == pytest.approx(u[0] - 2.0 * u[1] + 0.5 * u[2], rel=1e-15, abs=1e-15)
        assert s.do_step(n * 0.1, 0.1) == 0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_sum_rejects_non_finite_input_naming_it(fmu_instance, bad):
    s = fmu_instance("Sum", "output")
    with pytest.raises(FMUError) as info:
        s.set(u2=bad)
    text = str(info.value)
    assert "output" in text and "'u2'" in text and repr(bad) in text


def test_sum_rejects_non_finite_gain_at_initialization(fmu_package):
    inst = fmu_package("Sum").instantiate("sum_bad")
    try:
        with pytest.raises(FMUError, match=r"sum_bad: parameter 'k3' = nan"):
            inst.initialize(parameters={"k3": math.nan})
    finally:
        inst.close()
