"""The master against mock slaves (and once against the real Sum FMU).

The expected values come from independent references: closed-form recurrences of the
Jacobi and Gauss-Seidel schemes written out here, exp(-k t) for the analytic loop, and the
time grid start + n*h.
"""
from __future__ import annotations

import json
import math
import shutil
import tracemalloc

import numpy as np
import pytest

from cosim_mocks import MockFactory
from orchestration.engine.fmu import FMUError
from orchestration.engine.master import CSVRecorder, FMUFactory, check_system, GaussSeidel, read_csv, simulate
from orchestration.engine.system import Component, Connection, System, SystemDescriptionError

#: the two fixed-step schemes whose recurrences are written out below (what every registered
#: algorithm must keep is tests/engine/test_algorithm_contract.py)
ALGORITHMS = ["gauss-seidel", "jacobi"]


def decay_loop(k=2.0, x0=1.0, controller_first=True):
    """x' = u, u = -k x: the closed loop of an integrator and a gain; x = x0 exp(-k t)."""
    comps = [Component("controller", "Gain", {"k": -k}), Component("plant", "Integrator",
                                                                    {"x0": x0})]
    if not controller_first:
        comps.reverse()
    return System("decay", comps, [Connection("plant.x", "controller.u"),
                                   Connection("controller.y", "plant.u")])


def oscillator():
    """x_a' = x_b, x_b' = -x_a: two integrators, no feedthrough anywhere."""
    return System("osc", [Component("a", "Integrator", {"x0": 1.0}),
                          Component("b", "Integrator", {"k": -1.0})],
                  [Connection("b.x", "a.u"), Connection("a.x", "b.u")])


def run(system, stop, step, **kw):
    factory = kw.pop("factory", None) or MockFactory()
    result = simulate(system, stop, step, factory=factory, **kw)
    return result, factory


# ---------------------------------------------------------------- time grid
@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_step_times_are_start_plus_n_h(algorithm):
    start, h, n = 0.1, 0.1, 1000
    result, factory = run(decay_loop(), start + n * h, h, start_time=start, algorithm=algorithm)
    expected = [start + i * h for i in range(n)]
    for slave in factory.made:
        assert [t for t, _ in slave.steps] == expected
        assert all(step == h for _, step in slave.steps)
    assert result.time.tolist() == [start + i * h for i in range(n + 1)]
    # the check discriminates: accumulating t += h drifts off this grid
    acc, drift = start, 0
    for i in range(n):
        drift += acc != start + i * h
        acc += h
    assert drift > 0


def test_stop_time_off_the_grid_ends_on_the_grid():
    result, _ = run(decay_loop(), 1.05, 0.1)
    assert result.time[-1] == 10 * 0.1 and result.verdict == "ok"


# ---------------------------------------------------------------- Jacobi vs Gauss-Seidel
def test_jacobi_and_gauss_seidel_recurrences():
    h, n = 0.1, 12
    # Jacobi: both use the values of t_n
    xa, xb, jac = 1.0, 0.0, [(1.0, 0.0)]
    for _ in range(n):
        xa, xb = xa + h * xb, xb - h * xa
        jac.append((xa, xb))
    # Gauss-Seidel, a first (declaration order; neither has feedthrough): b uses a's new value
    xa, xb, gs = 1.0, 0.0, [(1.0, 0.0)]
    for _ in range(n):
        xa = xa + h * xb
        xb = xb - h * xa
        gs.append((xa, xb))
    for algorithm, expected in (("jacobi", jac), ("gauss-seidel", gs)):
        result, _ = run(oscillator(), n * h, h, algorithm=algorithm)
        got = np.column_stack([result.get("a.x"), result.get("b.x")])
        np.testing.assert_allclose(got, np.array(expected), rtol=1e-14, atol=1e-15)
    assert jac[2] != gs[2]  # the schemes do differ


def _calls_of_step(factory, t):
    """The (instance, call) events between the do_steps at time t and the next step."""
    out, inside = [], False
    for ev in factory.events:
        if ev[1] == "do_step":
            if ev[2] == t:
                inside = True
            elif inside:
                break
        if inside:
            out.append(ev[:2])
    return out


def test_call_order_jacobi():
    h = 0.5
    _, factory = run(oscillator(), 3 * h, h, algorithm="jacobi", record_array=False)
    calls = _calls_of_step(factory, h)
    steps = [i for i, c in enumerate(calls) if c[1] == "do_step"]
    sets = [i for i, c in enumerate(calls) if c[1] == "set_real"]
    assert len(steps) == 2 and max(steps) < min(sets)  # all step before any input changes


def test_call_order_gauss_seidel():
    h = 0.5
    _, factory = run(oscillator(), 3 * h, h, algorithm="gauss-seidel", record_array=False)
    calls = _calls_of_step(factory, h)
    i_a = calls.index(("a", "do_step"))
    i_b = calls.index(("b", "do_step"))
    assert i_a < i_b
    assert ("b", "set_real") in calls[i_a:i_b]  # b gets a's new output before stepping


def test_gauss_seidel_order_is_derived_from_the_dependencies():
    # declared controller first; the plant has no feedthrough so it steps first
    result, factory = run(decay_loop(controller_first=True), 0.3, 0.1)
    assert result.provenance["algorithm_details"]["order"] == ["plant", "controller"]
    calls = _calls_of_step(factory, 0.1)
    assert calls.index(("plant", "do_step")) < calls.index(("controller", "do_step"))


def test_explicit_order_and_bad_algorithm():
    result, _ = run(oscillator(), 0.2, 0.1, algorithm=GaussSeidel(order=["b", "a"]))
    assert result.provenance["algorithm_details"]["order"] == ["b", "a"]
    with pytest.raises(ValueError, match="unknown algorithm"):
        run(oscillator(), 0.2, 0.1, algorithm="runge-kutta")


# ---------------------------------------------------------------- initialization
def test_initialization_propagates_through_a_feedthrough_chain():
    c, k1, k2, k3 = 1.5, 2.0, -3.0, 0.5
    # declared against the flow, so one pass in declaration order would not do
    system = System("chain", [Component("g3", "Gain", {"k": k3}), Component("g2", "Gain", {"k": k2}),
                              Component("g1", "Gain", {"k": k1}), Component("src", "Constant", {"c": c})],
                    [Connection("g2.y", "g3.u"), Connection("g1.y", "g2.u"),
                     Connection("src.y", "g1.u")])
    result, factory = run(system, 0.1, 0.1)
    g3 = next(s for s in factory.made if s.name == "g3")
    assert g3.inputs_at_exit["u"] == c * k1 * k2  # set while in initialization mode
    assert result.get("g3.y")[0] == c * k1 * k2 * k3


def test_initial_output_of_a_state_reaches_the_next_block():
    result, factory = run(decay_loop(k=3.0, x0=2.0), 0.1, 0.1)
    assert result.get("controller.y")[0] == -6.0
    plant = next(s for s in factory.made if s.name == "plant")
    assert plant.inputs_at_exit["u"] == -6.0


def test_parameters_are_set_before_initialization():
    _, factory = run(decay_loop(k=3.0), 0.1, 0.1)
    params = [ev for ev in factory.events if ev[1] == "set_values"]
    assert {ev[0] for ev in params} == {"plant", "controller"}
    assert all(ev[3] == "instantiated" for ev in params)


def test_connection_gain_and_offset():
    system = System("lin", [Component("src", "Constant", {"c": 3.0}), Component("g", "Gain")],
                    [Connection("src.y", "g.u", gain=-2.0, offset=0.5)])
    result, _ = run(system, 0.2, 0.1)
    assert result.get("g.y").tolist() == [-5.5, -5.5, -5.5]


# ---------------------------------------------------------------- consistency at t_n
@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_recorded_values_are_consistent(algorithm):
    system = decay_loop()
    system.record = ["plant.x", "plant.u", "controller.u", "controller.y"]
    result, _ = run(system, 1.0, 0.1, algorithm=algorithm)
    np.testing.assert_array_equal(result.get("controller.u"), result.get("plant.x"))
    np.testing.assert_array_equal(result.get("plant.u"), result.get("controller.y"))
    np.testing.assert_array_equal(result.get("controller.y"), -2.0 * result.get("plant.x"))


# ---------------------------------------------------------------- convergence to exp(-k t)
@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_decay_converges_to_the_exponential_with_order_one(algorithm):
    k, stop = 2.0, 2.0
    errors = []
    for h in (0.01, 0.005, 0.0025):
        result, _ = run(decay_loop(k=k), stop, h, algorithm=algorithm)
        exact = np.exp(-k * result.time)
        errors.append(np.max(np.abs(result.get("plant.x") - exact)))
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert errors[0] < 0.02
    assert min(orders) >= 0.9, (errors, orders)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_oscillator_converges_with_order_one(algorithm):
    """Two integrators (no feedthrough): x_a = cos t, x_b = -sin t; here the schemes differ
    (Jacobi is explicit Euler, Gauss-Seidel symplectic Euler), both of order one."""
    errors = []
    for h in (0.01, 0.005, 0.0025):
        result, _ = run(oscillator(), 2.0, h, algorithm=algorithm)
        err_a = np.abs(result.get("a.x") - np.cos(result.time))
        err_b = np.abs(result.get("b.x") + np.sin(result.time))
        errors.append(max(err_a.max(), err_b.max()))
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert errors[0] < 0.05
    assert min(orders) >= 0.9, (errors, orders)


# ---------------------------------------------------------------- errors and discards
def faulty_loop(mode, fail_at=0.5):
    system = decay_loop()
    system.components.append(Component("faulty", "Faulty", {"fail_at": fail_at, "mode": mode}))
    system.connections.append(Connection("plant.x", "faulty.u"))
    return system


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_fmu_error_gives_a_partial_result(algorithm, tmp_path):
    csv = tmp_path / "run.csv"
    result, factory = run(faulty_loop(mode=0), 1.0, 0.1, algorithm=algorithm, csv_path=csv)
    assert result.partial and result.verdict == "error"
    assert "faulty" in result.error and "the mock model broke at t = 0.5" in result.error
    assert isinstance(result.exception, FMUError) and result.exception.instance == "faulty"
    assert result.time.tolist() == [i * 0.1 for i in range(6)]  # up to the failing step
    assert all(s.terminated and s.freed for s in factory.made) and factory.closed
    assert read_csv(csv)["time"].tolist() == result.time.tolist()
    prov = json.loads(csv.with_suffix(".json").read_text())
    assert prov["partial"] is True and "faulty" in prov["error"]


def test_fmu_error_can_raise(tmp_path):
    with pytest.raises(FMUError, match="faulty") as info:
        run(faulty_loop(mode=0), 1.0, 0.1, raise_on_error=True)
    assert info.value.result.partial


def test_discard_stops_cleanly():
    result, factory = run(faulty_loop(mode=1, fail_at=0.3), 1.0, 0.1)
    assert result.partial and "faulty" in result.error and "discard" in result.error
    assert "step rejected" in result.error  # the FMU's own message
    assert len(result.time) == 4
    assert all(s.freed for s in factory.made)


def test_keyboard_interrupt_closes_every_instance():
    factory = MockFactory()
    with pytest.raises(KeyboardInterrupt) as info:
        simulate(faulty_loop(mode=2, fail_at=0.2), 1.0, 0.1, factory=factory)
    assert all(s.terminated and s.freed for s in factory.made) and factory.closed
    assert info.value.result.partial


def test_error_in_initialization():
    system = decay_loop()
    system.components.append(Component("broken", "FailingInit"))
    system.connections.append(Connection("plant.x", "broken.u"))
    result, factory = run(system, 1.0, 0.1)
    assert result.partial and "broken" in result.error and "cannot initialize" in result.error
    assert len(result.time) == 0
    assert all(s.freed for s in factory.made) and len(factory.made) == 3


def test_description_error_before_any_instance():
    system = decay_loop()
    system.connections.append(Connection("plant.x", "controller.u"))
    factory = MockFactory()
    with pytest.raises(SystemDescriptionError, match="already connected"):
        simulate(system, 1.0, 0.1, factory=factory)
    assert factory.made == [] and factory.closed


def test_messages_are_forwarded_with_the_instance_name():
    system = System("chat", [Component("talker", "Chatty")], [])
    got = []
    run(system, 0.3, 0.1, on_message=got.append)
    assert [m.instance for m in got] == ["talker"] * 3
    assert got[0].message == "talker: stepping from 0.0" and got[0].status == "warning"


# ---------------------------------------------------------------- guard
def test_guard_bound_stops_an_unstable_run():
    # u = +k x: x = exp(k t) leaves |x| <= 1e3 at t = ln(1e3)/k
    k, h, bound = 2.0, 0.01, 1e3
    result, factory = run(decay_loop(k=-k), 100.0, h, guard={"plant.x": bound})
    assert result.verdict == "unstable" and not result.partial and result.error is None
    x = result.get("plant.x")
    assert abs(x[-1]) > bound and np.all(np.abs(x[:-1]) <= bound)
    # explicit Euler crosses at the first n with (1 + k h)^n > bound
    n_cross = math.ceil(math.log(bound) / math.log(1 + k * h))
    assert len(x) - 1 == n_cross
    assert "plant.x" in result.reason and result.end_time < 100.0
    assert all(s.freed for s in factory.made)


def test_guard_on_an_unrecorded_variable_and_a_callable():
    system = decay_loop(k=-1.0)
    system.record = ["controller.y"]
    result, _ = run(system, 50.0, 0.01, guard={"plant.x": 10.0})
    assert result.verdict == "unstable" and result.data.dtype.names == ("time", "controller.y")
    result, _ = run(decay_loop(k=-1.0), 50.0, 0.01,
                    guard=lambda t, v: t >= 0.5 and f"stop at {t}")
    assert result.verdict == "unstable" and result.time[-1] == 50 * 0.01
    result, _ = run(decay_loop(k=1.0), 5.0, 0.01, guard={"plant.x": 10.0})
    assert result.verdict == "ok"
    with pytest.raises(SystemDescriptionError, match="plant.nothing"):
        run(decay_loop(), 1.0, 0.1, guard={"plant.nothing": 1.0})


# ---------------------------------------------------------------- recording
def test_structured_array_and_csv_are_bit_identical(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    result, _ = run(decay_loop(), 1.0, 0.01, csv_path=a)
    run(decay_loop(), 1.0, 0.01, csv_path=b)
    assert a.read_bytes() == b.read_bytes()
    lines = a.read_text().splitlines()
    assert lines[0] == "time,controller.y,plant.x"
    assert result.data.dtype.names == ("time", "controller.y", "plant.x")
    back = np.array([[float(s) for s in line.split(",")] for line in lines[1:]])
    np.testing.assert_array_equal(back[:, 2], result.get("plant.x"))  # repr is exact
    c = result.to_csv(tmp_path / "c.csv")
    assert c.read_bytes() == a.read_bytes()
    prov = json.loads((tmp_path / "a.json").read_text())
    assert prov["algorithm"] == "gauss-seidel" and prov["step"] == 0.01
    assert prov["components"]["plant"] == {"model": "Integrator", "guid": "{mock-Integrator}",
                                           "parameters": {"x0": 1.0}}
    assert prov["parameters"]["controller.k"] == -2.0
    assert {"python", "fmpy", "pythonfmu", "numpy", "scipy", "control"} <= set(prov["versions"])


def test_streaming_keeps_memory_flat(tmp_path):
    def traced_peak(n):
        tracemalloc.start()
        # the mocks keep no call log here: only the master's memory is measured
        run(decay_loop(k=1e-3), n * 1e-3, 1e-3, csv_path=tmp_path / f"s{n}.csv",
            record_array=False, factory=MockFactory(log_calls=False), csv_chunk_rows=500)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    small, big = traced_peak(2_000), traced_peak(10_000)
    assert big < 1.5 * small + 200_000, (small, big)  # 5x the steps, not 5x the memory

    # 10^5 steps, untraced (fast): every row reaches the file, never more than a chunk in memory
    path = tmp_path / "long.csv"
    extra = CSVRecorder(tmp_path / "extra.csv", chunk_rows=1000)
    result, _ = run(decay_loop(k=1e-3), 100.0, 1e-3, csv_path=path, record_array=False,
                    factory=MockFactory(log_calls=False), observers=[extra])
    with open(path) as f:
        rows = sum(1 for _ in f) - 1
    assert rows == 100_001 and extra.rows_written == 100_001 and extra.max_buffered <= 1000
    assert result.data is None
    x = result.get("plant.x")  # read back from the CSV on demand
    assert len(x) == 100_001 and x[-1] == pytest.approx(math.exp(-0.1), rel=1e-5)


def test_integer_connections_and_columns(tmp_path):
    system = System("ints", [Component("c2", "Counter"), Component("c1", "Counter")],
                    [Connection("c1.n", "c2.n_in")], record=["c1.n", "c2.twice"])
    result, _ = run(system, 0.5, 0.1, csv_path=tmp_path / "ints.csv")
    assert result.data.dtype["c2.twice"].kind == "i"
    assert result.get("c2.twice").tolist() == [2 * n for n in range(6)]
    assert (tmp_path / "ints.csv").read_text().splitlines()[2] == "0.1,1,2"


def test_result_works_with_fmpy_utilities(tmp_path):
    from fmpy.util import write_csv
    result, _ = run(decay_loop(), 0.5, 0.1)
    write_csv(str(tmp_path / "fmpy.csv"), result.data)
    header = (tmp_path / "fmpy.csv").read_text().splitlines()[0]
    assert header.replace('"', "") == "time,controller.y,plant.x"


def test_progress_bar_runs():
    result, _ = run(decay_loop(), 1.0, 0.001, progress=True)
    assert result.verdict == "ok"


def test_progress_callback():
    seen = []
    run(decay_loop(), 1.0, 0.001, progress=lambda n, total: seen.append((n, total)))
    assert seen and seen[-1] == (1000, 1000) and all(total == 1000 for _, total in seen)
    assert [n for n, _ in seen] == sorted(n for n, _ in seen)


# ---------------------------------------------------------------- the real Sum FMU
@pytest.fixture(scope="module")
def sum_dir(fmu_dir, tmp_path_factory):
    """A folder with only Sum.fmu: the session's build of it (conftest.py), copied."""
    out = tmp_path_factory.mktemp("fmus")
    shutil.copy2(fmu_dir / "Sum.fmu", out)
    return out


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_loop_through_two_real_sum_fmus(sum_dir, algorithm):
    """x' = u, u = s2.y = 1 * s1.y = -2 x + 0: an integrator mock closed by two Sum FMUs."""
    system = System("sums", [Component("s2", "Sum", {"k1": 1.0, "k2": 0.0}),
                             Component("s1", "Sum", {"k1": -2.0, "k2": 0.0}),
                             Component("plant", "Integrator", {"x0": 1.0})],
                    [Connection("plant.x", "s1.u1"), Connection("s1.y", "s2.u1"),
                     Connection("s2.y", "plant.u")],
                    record=["plant.x", "s1.y", "s2.y"])
    factory = MockFactory(real=FMUFactory(sum_dir))
    result = simulate(system, 1.0, 0.1, algorithm=algorithm, factory=factory)
    assert result.verdict == "ok", result.error
    assert result.provenance["algorithm_details"].get("order", ["plant", "s1", "s2"]) == \
        ["plant", "s1", "s2"]
    x = result.get("plant.x")
    np.testing.assert_allclose(x, 0.8 ** np.arange(11), rtol=1e-13)  # explicit Euler, k h = 0.2
    np.testing.assert_array_equal(result.get("s2.y"), -2.0 * x)
    guid = result.provenance["components"]["s1"]["guid"]
    assert guid.startswith("{") and len(result.provenance["components"]["s1"]["sha256"]) == 64
    # every instance, real ones included, was terminated and freed
    real = [m for m in factory.made if m.name in ("s1", "s2")]
    assert len(real) == 2 and all(not m._alive for m in real)


def test_check_system_against_fmu_files(sum_dir):
    system = System("s", [Component("s1", "Sum"), Component("s2", "Sum")],
                    [Connection("s1.y", "s2.u1")])
    assert len(check_system(system, sum_dir)) == 5  # the unconnected inputs
    with pytest.raises(FileNotFoundError, match="NoSuch.fmu"):
        check_system(System("n", [Component("x", "NoSuch")], []), sum_dir)


def test_real_fmu_error_reaches_the_result(sum_dir):
    """y = 1e308 + 1e308 overflows: the Sum FMU refuses the step; its message reaches us."""
    system = System("bad", [Component("src", "Constant", {"c": 1.0}), Component("s", "Sum")],
                    [Connection("src.y", "s.u1", gain=1e308),
                     Connection("src.y", "s.u2", gain=1e308)], record=["src.y"])
    factory = MockFactory(real=FMUFactory(sum_dir))
    result = simulate(system, 1.0, 0.1, factory=factory)
    assert result.verdict == "error" and result.partial
    assert "FMU instance 's'" in result.error and "output 'y' became inf" in result.error
    assert result.time.tolist() == [0.0]
    assert all(not m._alive for m in factory.made if m.name == "s")
