"""The Sum FMU through fmpy: feedthrough, state, and rejection of bad values."""
import math

import numpy as np
import pytest

from orchestration.engine.fmu import FMUError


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


def test_cached_reader_never_returns_a_value_a_later_call_changed(fmu_instance, monkeypatch):
    """The recorder's cached fmi2GetReal (FMUInstance.cached_real_reader): the value of the
    last read while nothing was called since, a fresh read after any call that may change an
    output (a set of a feedthrough input, a step, a state restored)."""
    s = fmu_instance("Sum", "output", k1=1.0, k2=1.0)
    _, vr_y = s.vr("y")
    _, vr_u1 = s.vr("u1")
    calls = []
    read = s.real_reader([vr_y])
    cached = s.cached_real_reader([vr_y])
    write = s.real_writer([vr_u1])
    fn = s._slave.dll.fmi2GetReal
    monkeypatch.setattr(s._slave.dll, "fmi2GetReal",
                        lambda *a: (calls.append(1), fn(*a))[1])
    s2 = s.cached_real_reader([vr_y])  # binds the counting function
    write([1.0])
    assert s2() == [1.0] and len(calls) == 1          # nothing read yet at this generation
    assert s2() == [1.0] and len(calls) == 1          # the same generation: no call
    write([2.5])                                      # feedthrough u1 -> y
    assert s2() == [2.5] and len(calls) == 2
    state = s.get_state()                             # read-only: still cached
    assert s2() == [2.5] and len(calls) == 2
    write([4.0])
    s.set_state(state)                                # back to u1 = 2.5
    assert s2() == [2.5] and len(calls) == 3
    s.free_state(state)
    assert s.do_step(0.0, 0.1) == 0
    assert s2() == [2.5] and len(calls) == 4
    assert read() == cached() == [2.5]
