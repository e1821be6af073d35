"""TransportDelay, SignalSource and Sum built and run through fmpy.

The FMUs must give what their cores give (and the definitions), validate clean, restore their
state bit for bit (also serialized), and reject bad values with an FMI error naming the
instance, the variable and the value, leaving the host alive.
"""
import math

import numpy as np
import pytest

from orchestration.components.build import validate
from orchestration.engine.fmu import FMUError
from pza_fmu_src.core.delay import TransportDelayCore
from pza_fmu_src.core.signals import SignalSourceCore, Waveform


def run_delay_fmu(inst, times, u):
    """Master sequence: set u(t_n); get y(t_n); doStep(t_n, h_n)."""
    ys = []
    for n, t in enumerate(times):
        inst.set(u=float(u(t)))
        ys.append(inst.get("y")[0])
        if n + 1 < len(times):
            assert inst.do_step(t, times[n + 1] - t) == 0
    return ys


def run_delay_core_as_fmu(core, times, u):
    """The core driven with the times the FMU sees (t_n + h_n after a step)."""
    ys, now = [], times[0]
    for n, t in enumerate(times):
        ys.append(core.output(now, float(u(t))))
        if n + 1 < len(times):
            h = times[n + 1] - t
            core.step(t, h, float(u(t)))
            now = t + h
    return ys


def piecewise_linear(times, rng, n_breaks=10):
    idx = np.unique(np.concatenate([[0, len(times) - 1], rng.choice(len(times), n_breaks)]))
    tb, ub = times[idx], rng.normal(size=len(idx))
    return lambda t: np.interp(t, tb, ub)


@pytest.fixture
def source(fmu_package):
    """``source(name, t0=0.0, **parameters)``: an initialized SignalSource instance.

    The fixture ``fmu_instance`` cannot be used here: its keyword ``start_time`` (the experiment's
    start) shadows the SignalSource parameter of the same name.
    """
    made = []

    def make(name, t0=0.0, **parameters):
        inst = fmu_package("SignalSource").instantiate(name)
        made.append(inst)
        inst.initialize(start_time=t0, parameters=parameters)
        return inst

    yield make
    for inst in made:
        inst.close()


# ---------------------------------------------------------------------------- model descriptions
@pytest.mark.parametrize("model", ["TransportDelay", "SignalSource", "Sum"])
def test_validates_clean(fmu_dir, model):
    assert validate(fmu_dir / f"{model}.fmu") == []


def test_model_descriptions(fmu_package):
    def info(model):
        md = fmu_package(model).model_description
        deps = {o.variable.name: sorted(d.name for d in o.dependencies) for o in md.outputs}
        return {v.name: v for v in md.modelVariables}, deps

    v, deps = info("TransportDelay")
    assert deps == {"y": ["u"]}
    assert v["delay"].unit == "s" and float(v["delay"].min) == 0.0
    assert v["u"].unit is None and v["y"].unit is None
    v, deps = info("SignalSource")
    assert deps == {"y": []}
    assert v["y"].unit is None and v["y"].causality == "output"
    assert {n: v[n].unit for n in ("start_time", "width", "sample_time", "frequency", "phase")} \
        == {"start_time": "s", "width": "s", "sample_time": "s", "frequency": "Hz", "phase": "rad"}
    assert v["waveform"].type == "Integer" and (int(v["waveform"].min), int(v["waveform"].max)) == (0, 4)
    assert v["seed"].type == "Integer"
    assert float(v["sample_time"].start) == 0.1
    v, deps = info("Sum")
    assert deps == {"y": ["u1", "u2", "u3"]}


# ---------------------------------------------------------------------------- TransportDelay
@pytest.mark.parametrize("delay", [0.0, 0.004, 0.37, 1.5], ids=lambda d: f"delay={d}")
def test_delay_fmu_matches_core_and_definition(fmu_instance, delay):
    rng = np.random.default_rng(8)
    t0 = 2.0
    times = t0 + np.concatenate([[0.0], np.cumsum(rng.uniform(0.002, 0.05, size=300))])
    u = piecewise_linear(times, rng)
    y_start = float(u(t0))
    inst = fmu_instance("TransportDelay", "delay", t0=t0, delay=delay, y_start=y_start)
    y = run_delay_fmu(inst, times, u)
    assert y == run_delay_core_as_fmu(TransportDelayCore(delay, y_start), times, u)
    tau = times - delay
    ref = np.where(tau >= t0, u(np.maximum(tau, t0)), y_start)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-11)


def test_delay_fmu_output_at_initialization(fmu_instance):
    d = fmu_instance("TransportDelay", "delay", delay=0.5, y_start=-2.0)
    d.set(u=3.0)
    assert d.get("y") == [-2.0]
    z = fmu_instance("TransportDelay", "no_delay", delay=0.0, y_start=-2.0)
    z.set(u=3.0)
    assert z.get("y") == [3.0]  # delay 0: direct feedthrough from the start


def test_delay_fmu_with_the_scenario_step(fmu_instance):
    """Plant-side delay of 1.5 s at h = 1 ms: a unit step at t = 1 s arrives at 2.5 s."""
    inst = fmu_instance("TransportDelay", "delay", delay=1.5)
    h, y = 1e-3, []
    for n in range(3001):
        t = n * h
        inst.set(u=1.0 if n >= 1000 else 0.0)
        y.append(inst.get("y")[0])
        inst.do_step(t, h)
    y = np.array(y)
    assert np.all(y[:2500] == 0.0) and np.all(y[2500:] == 1.0)


# ---------------------------------------------------------------------------- SignalSource
def run_source(inst, h, n_steps, t0=0.0):
    ys = [inst.get("y")[0]]
    for n in range(n_steps):
        assert inst.do_step(t0 + n * h, h) == 0
        ys.append(inst.get("y")[0])
    return ys


SOURCES = {
    "constant": dict(waveform=0, amplitude=2.0, offset=0.5),
    "step": dict(waveform=1, amplitude=-1.5, offset=0.25, start_time=3.0),
    "pulse": dict(waveform=2, amplitude=1.0, start_time=20.0, width=20.0),
    "noise": dict(waveform=3, noise_power=0.01, sample_time=0.1, seed=17, start_time=1.0),
    "sine": dict(waveform=4, amplitude=0.3, offset=0.1, frequency=0.2, phase=0.5, start_time=2.0),
}


@pytest.mark.parametrize("params", SOURCES.values(), ids=SOURCES.keys())
def test_source_fmu_matches_core(source, params):
    h, n = 0.1, 600
    inst = source("disturbance", **params)
    core = SignalSourceCore(**params)
    times = np.concatenate([[0.0], np.arange(n) * h + h])  # what the FMU sees
    assert run_source(inst, h, n) == [core(t) for t in times]


def test_source_fmu_pulse_of_the_paper(source):
    inst = source("disturbance", waveform=2, start_time=20.0, width=20.0)
    y = run_source(inst, 0.1, 600)
    n = np.arange(601)
    assert y == np.where((n >= 200) & (n < 400), 1.0, 0.0).tolist()


def test_source_fmu_initial_value_at_start_time(source):
    """At t0 the output is the signal at t0, before any doStep."""
    assert source("reference", t0=5.0, waveform=1, start_time=5.0).get("y") == [1.0]
    assert source("early", t0=4.0, waveform=1, start_time=5.0).get("y") == [0.0]
    assert source("late", t0=6.0, waveform=2, start_time=5.0, width=1.0).get("y") == [0.0]
    y = run_source(source("from_t0", t0=4.0, waveform=1, start_time=5.0), 0.25, 8, t0=4.0)
    assert y == [0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0]


def test_source_fmu_noise_is_independent_of_the_step(source):
    params = SOURCES["noise"]
    fine = run_source(source("fine", **params), 0.01, 1000)
    coarse = run_source(source("coarse", **params), 0.05, 200)
    assert fine[::5] == coarse
    # variable steps: the values at the same (snapped) times
    inst = source("variable", **params)
    rng = np.random.default_rng(2)
    t, ys, ts = 0.0, [], []
    for h in rng.choice([0.01, 0.02, 0.05], size=300):
        inst.do_step(t, h)
        t = t + h
        ys.append(inst.get("y")[0])
        ts.append(t)
    core = SignalSourceCore(**params)
    assert ys == [core(x) for x in ts]
    assert len(set(fine)) > 80  # about one new value per sample time


def test_source_fmu_noise_seed(source):
    params = dict(SOURCES["noise"], start_time=0.0)
    a = run_source(source("a", **params), 0.1, 100)
    b = run_source(source("b", **params), 0.1, 100)
    c = run_source(source("c", **dict(params, seed=18)), 0.1, 100)
    assert a == b and all(p != q for p, q in zip(a, c))


# ---------------------------------------------------------------------------- state round trip
ROUND_TRIP = {
    "TransportDelay": (dict(delay=0.37, y_start=0.5), ["u"]),
    "SignalSource noise": (dict(waveform=3, noise_power=0.02, seed=4), []),
    "SignalSource pulse": (dict(waveform=2, start_time=2.0, width=0.5), []),
    "Sum": (dict(k1=1.0, k2=-2.0, k3=0.5), ["u1", "u2", "u3"]),
}


@pytest.mark.parametrize("case", ROUND_TRIP, ids=ROUND_TRIP.keys())
def test_state_round_trip_bit_exact(fmu_package, case):
    params, inputs = ROUND_TRIP[case]
    model = case.split()[0]
    rng = np.random.default_rng(9)
    u = rng.normal(size=(200, len(inputs)))
    steps = rng.uniform(0.005, 0.05, size=200)
    times = np.concatenate([[0.0], np.cumsum(steps)])
    pkg = fmu_package(model)

    def run(inst, n0, n1):
        out = []
        for n in range(n0, n1):
            inst.set_values(dict(zip(inputs, u[n])))
            out.append(inst.get("y")[0])
            assert inst.do_step(times[n], steps[n]) == 0
        return out

    inst = pkg.instantiate("rt")
    other = pkg.instantiate("rt_other")
    try:
        inst.initialize(parameters=params)
        run(inst, 0, 60)
        state = inst.get_state()
        first = run(inst, 60, 120)
        inst.set_state(state)
        again = run(inst, 60, 120)
        data = inst.serialize_state(state)
        inst.set_state(inst.deserialize_state(data))
        serialized = run(inst, 60, 120)
        # the serialized state restored into another instance of the same FMU
        other.initialize(parameters=params)
        other.set_state(other.deserialize_state(data))
        elsewhere = run(other, 60, 120)
        inst.free_state(state)
    finally:
        inst.close()
        other.close()
    assert first == again == serialized == elsewhere
    assert len(set(first)) > 1


# ---------------------------------------------------------------------------- bad values
BAD_PARAMETERS = [
    ("TransportDelay", "delay", -0.1), ("TransportDelay", "delay", math.nan),
    ("TransportDelay", "delay", math.inf), ("TransportDelay", "y_start", math.nan),
    ("TransportDelay", "y_start", -math.inf),
    ("SignalSource", "waveform", 5), ("SignalSource", "waveform", -1),
    ("SignalSource", "sample_time", 0.0), ("SignalSource", "sample_time", -0.1),
    ("SignalSource", "width", -1.0), ("SignalSource", "noise_power", -0.5),
    ("SignalSource", "frequency", -1.0), ("SignalSource", "seed", -3),
] + [("SignalSource", p, bad) for p in ("amplitude", "offset", "start_time", "width", "frequency",
                                         "phase", "noise_power", "sample_time")
     for bad in (math.nan, math.inf)] + [
    ("Sum", k, bad) for k in ("k1", "k2", "k3") for bad in (math.inf, -math.inf)]


def assert_names(error, instance, variable, value):
    text = str(error)
    assert f"FMU instance '{instance}'" in text
    assert f"{instance}: " in text and f"'{variable}' = {value!r}" in text, text


def assert_host_alive(fmu_instance, model):
    inst = fmu_instance(model, "fresh")
    assert inst.do_step(0.0, 0.1) == 0 and math.isfinite(inst.get("y")[0])


@pytest.mark.parametrize("model, name, value", BAD_PARAMETERS,
                         ids=[f"{m}.{n}={v}" for m, n, v in BAD_PARAMETERS])
def test_bad_parameter_is_an_fmi_error_naming_it(fmu_package, fmu_instance, model, name, value):
    instance = f"bad_{name}"
    inst = fmu_package(model).instantiate(instance)
    try:
        with pytest.raises(FMUError) as info:
            inst.initialize(parameters={name: value})
    finally:
        inst.close()
    assert_names(info.value, instance, name, value)
    assert_host_alive(fmu_instance, model)


@pytest.mark.parametrize("model, name", [("TransportDelay", "u"), ("Sum", "u1"), ("Sum", "u3")])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf], ids=repr)
def test_non_finite_input_is_an_fmi_error_naming_it(fmu_instance, model, name, value):
    inst = fmu_instance(model, "measurement", **({"delay": 0.2} if model == "TransportDelay" else {}))
    for n in range(5):
        inst.do_step(n * 0.1, 0.1)
    with pytest.raises(FMUError) as info:
        inst.set(**{name: value})
    assert_names(info.value, "measurement", name, value)
    assert_host_alive(fmu_instance, model)


# ---------------------------------------------------------------------------- Sum
def test_sum_defaults_and_output_at_initialization(fmu_instance):
    s = fmu_instance("Sum", "output")  # k1 = k2 = 1, k3 = 0: plant output + disturbance
    s.set(u1=2.0, u2=0.5, u3=100.0)
    assert s.get("y") == [2.5]  # before any doStep: direct feedthrough at t0


def test_sum_is_independent_of_the_step(fmu_instance):
    s = fmu_instance("Sum", "output", k1=0.5, k2=-1.0, k3=3.0)
    t = 0.0
    for h in (1e-4, 0.3, 1e-3, 2.0):
        s.set(u1=1.0, u2=2.0, u3=-1.0)
        assert s.do_step(t, h) == 0
        t += h
        assert s.get("y") == [0.5 - 2.0 - 3.0]
