"""Numerical cores of TransportDelay and SignalSource against their definitions (no FMI).

The references are independent of the cores: the delayed input is ``numpy.interp`` of the
piecewise-linear input at ``t - delay``; the pulse edges are decided in integer arithmetic on the
step index; the noise is checked by its statistics.
"""
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from pza_fmu_src.core.delay import TransportDelayCore, snap_tolerance
from pza_fmu_src.core.signals import SignalSourceCore, Waveform


# ---------------------------------------------------------------------------- helpers
def master_times(t0, steps):
    """Communication points t0, t0 + h0, ... as a master computes them (cumulative sums)."""
    return t0 + np.concatenate([[0.0], np.cumsum(steps)])


def piecewise_linear_input(times, rng, n_breaks=12):
    """A piecewise-linear u(t) whose kinks are at (a random subset of) the communication points."""
    idx = np.unique(np.concatenate([[0, len(times) - 1],
                                    rng.choice(len(times), size=min(n_breaks, len(times)))]))
    tb, ub = times[idx], rng.normal(size=len(idx)) * 3.0
    return lambda t: np.interp(t, tb, ub)


def run_delay(core, times, u):
    """Drive ``core`` as a master does: set u(t_n); get y(t_n); doStep(t_n, h_n)."""
    ys = []
    for n, t in enumerate(times):
        ys.append(core.output(t, float(u(t))))
        if n + 1 < len(times):
            core.step(t, times[n + 1] - t, float(u(t)))
    return np.array(ys)


def delayed_reference(times, u, delay, y_start):
    """y(t) = u(t - delay), y_start before t0 + delay: the definition, evaluated by numpy."""
    tau = times - delay
    return np.where(tau >= times[0], u(np.maximum(tau, times[0])), y_start)


# ---------------------------------------------------------------------------- delay
STEP_CASES = {
    "fixed h=0.1": lambda rng: np.full(300, 0.1),
    "fixed h=0.013": lambda rng: np.full(400, 0.013),
    "variable h": lambda rng: rng.uniform(0.004, 0.2, size=400),
    "variable h, wide range": lambda rng: np.exp(rng.uniform(np.log(1e-4), np.log(0.5), size=400)),
}


@pytest.mark.parametrize("steps", STEP_CASES.values(), ids=STEP_CASES.keys())
@pytest.mark.parametrize("delay", [0.0, 0.003, 0.03, 0.37, 1.5, 2.0],
                         ids=lambda d: f"delay={d}")
def test_delay_is_exact_for_piecewise_linear_inputs(delay, steps):
    rng = np.random.default_rng(42)
    times = master_times(3.0, steps(rng))
    u = piecewise_linear_input(times, rng)
    y_start = float(u(times[0]))  # continuous at t0 + delay: the edge is tested separately
    core = TransportDelayCore(delay, y_start)
    y = run_delay(core, times, u)
    ref = delayed_reference(times, u, delay, y_start)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-11)
    # the delay was really exercised: some outputs already follow the input
    assert np.count_nonzero(times - delay >= times[0]) > 10


def test_delay_zero_is_direct_feedthrough_bit_for_bit():
    core = TransportDelayCore(0.0, y_start=7.0)
    assert core.output(0.0, 1.25) == 1.25  # even before the first step
    rng = np.random.default_rng(3)
    t = 0.0
    for _ in range(50):
        h = rng.uniform(1e-3, 0.1)
        u_now = rng.normal()
        assert core.output(t, u_now) == u_now
        core.step(t, h, u_now)
        t += h


def test_delay_shorter_than_the_step_needs_the_current_input():
    """With delay < h, y at the step's end interpolates towards the *new* input sample."""
    core = TransportDelayCore(0.02, y_start=0.0)
    core.step(0.0, 0.1, 1.0)  # u(0) = 1
    # u(0.1) = 3: y(0.1) = u(0.08) = 1 + (3 - 1) * 0.8
    assert core.output(0.1, 3.0) == pytest.approx(2.6, abs=1e-15)
    assert core.output(0.1, 5.0) == pytest.approx(4.2, abs=1e-15)


def test_delay_output_before_and_at_t0_plus_delay():
    core = TransportDelayCore(0.3, y_start=-5.0)
    assert core.output(0.0, 2.0) == -5.0
    times = [0.0, 0.1, 0.2]
    for t in times:
        core.step(t, 0.1, 2.0 + t)
    assert core.output(0.3 - 1e-6, 2.3) == -5.0  # clearly before t0 + delay
    # at t0 + delay computed in floating point (0.1 + 0.1 + 0.1 - 0.3 = 5.6e-17, or slightly
    # below): the delayed input u(t0), not y_start
    for t_edge in (0.1 + 0.1 + 0.1, 3 * 0.1, 0.3, 0.3 - 1e-15):
        assert core.output(t_edge, 2.3) == pytest.approx(2.0, abs=1e-12)
    assert snap_tolerance(0.0) == 1e-9 and snap_tolerance(40.0) == pytest.approx(4e-8)


@pytest.mark.parametrize("accumulate", [False, True], ids=["t=n*h", "t+=h"])
def test_delay_multiple_of_the_step_is_a_clean_shift(accumulate):
    """delay = m h: y(t_n) is the input sample u(t_n-m) itself, whatever the float times."""
    h, m, n_steps = 1e-3, 1500, 6000
    times = np.cumsum(np.full(n_steps, h)) - h if accumulate else np.arange(n_steps) * h
    rng = np.random.default_rng(1)
    samples = np.where(np.arange(n_steps) >= 1000, 1.0, 0.0) + rng.normal(size=n_steps)
    core = TransportDelayCore(m * h, y_start=0.25)
    y = []
    for n, t in enumerate(times):
        y.append(core.output(t, samples[n]))
        core.step(t, h, samples[n])
    assert y[:m] == [0.25] * m
    assert y[m:] == samples[:-m].tolist()


def test_delay_memory_stays_bounded_over_1e5_steps():
    delay, h_min, h_max = 1.5, 0.01, 0.05
    rng = np.random.default_rng(11)
    steps = rng.uniform(h_min, h_max, size=100_000)
    core = TransportDelayCore(delay)
    bound = delay / h_min + 2
    t, longest = 0.0, 0
    for n, h in enumerate(steps):
        u = math.sin(t)
        core.output(t, u)
        core.step(t, h, u)
        longest = max(longest, len(core))
        t += h
    assert longest <= bound
    assert len(core) >= delay / h_max  # it does keep what the delay needs


def test_delay_state_round_trip_through_json():
    rng = np.random.default_rng(5)
    times = master_times(0.0, rng.uniform(0.01, 0.1, size=200))
    u = piecewise_linear_input(times, rng)
    a = TransportDelayCore(0.77, 1.0)
    run_delay(a, times[:100], u)
    a.step(times[99], times[100] - times[99], float(u(times[99])))
    b = TransportDelayCore(0.77, 1.0)
    b.set_state(json.loads(json.dumps(a.get_state())))
    ya = run_delay(a, times[100:], u)
    yb = run_delay(b, times[100:], u)
    assert ya.tolist() == yb.tolist()



def test_delay_state_is_flat_float_lists_and_reads_the_older_pairs():
    """The buffer is saved as two flat float lists (the FMU copies them in one slice each, a
    master that rolls back saves the state at every step); a state saved as the older list of
    ``[t, u]`` pairs still restores the same delay."""
    a = TransportDelayCore(0.05, 0.0)
    times = [0.01 * k for k in range(20)]
    for t in times:
        a.step(t, 0.01, math.sin(t))
    state = a.get_state()
    assert all(type(v) is float for v in state["times"] + state["values"])
    pairs = {"t_start": state["t_start"],
             "samples": [[t, u] for t, u in zip(state["times"], state["values"])]}
    b = TransportDelayCore(0.05, 0.0)
    b.set_state(pairs)
    assert b.get_state() == state
    assert b.output(0.2, 1.0) == a.output(0.2, 1.0)

@settings(max_examples=40, deadline=None)
@given(delay=st.floats(0.0, 1.0),
       steps=st.lists(st.floats(1e-3, 0.3), min_size=5, max_size=80),
       seed=st.integers(0, 2**32 - 1))
def test_delay_exact_for_any_steps_and_delay(delay, steps, seed):
    rng = np.random.default_rng(seed)
    times = master_times(0.0, np.array(steps))
    u = piecewise_linear_input(times, rng, n_breaks=5)
    y_start = float(u(0.0))
    y = run_delay(TransportDelayCore(delay, y_start), times, u)
    # round-off, plus the documented snapping of a delayed time that lies within
    # 1e-9 * max(1 s, t) of a sample: at most the steepest slope times that window
    fine = np.linspace(0.0, times[-1], 20001)
    slope = np.max(np.abs(np.diff(u(fine)) / np.diff(fine)))
    window = 1e-9 * max(1.0, times[-1])
    np.testing.assert_allclose(y, delayed_reference(times, u, delay, y_start), rtol=0,
                               atol=1e-11 + slope * window)


@pytest.mark.parametrize("delay", [-1e-3, math.nan, math.inf])
def test_delay_rejects_bad_delay(delay):
    with pytest.raises(ValueError, match="delay"):
        TransportDelayCore(delay)


def test_delay_rejects_time_going_back_and_non_finite_input():
    core = TransportDelayCore(1.0)
    core.step(1.0, 0.1, 0.0)
    with pytest.raises(ValueError, match="time must increase"):
        core.step(1.0, 0.1, 0.0)
    with pytest.raises(ValueError, match="u = nan"):
        core.step(1.1, 0.1, math.nan)


# ---------------------------------------------------------------------------- signals
def fmu_times(h, n_steps, t0=0.0):
    """The times an FMU sees after each doStep(t0 + n h, h): (t0 + n h) + h, plus t0."""
    n = np.arange(n_steps)
    return np.concatenate([[t0], (t0 + n * h) + h])


def test_constant_is_offset_plus_amplitude_always():
    s = SignalSourceCore(Waveform.CONSTANT, amplitude=2.5, offset=-1.0, start_time=10.0)
    assert {s(t) for t in (-5.0, 0.0, 10.0, 1e6)} == {1.5}


def test_step_switches_at_start_time_right_continuous():
    s = SignalSourceCore(Waveform.STEP, amplitude=2.0, offset=0.5, start_time=1.0)
    assert s(0.0) == 0.5 and s(1.0 - 1e-6) == 0.5
    assert s(1.0) == 2.5 and s(1.0 - 1e-13) == 2.5 and s(50.0) == 2.5


TIME_SCHEMES = {
    "master t0 + n*h": lambda h, n: np.arange(n + 1) * h,
    "FMU t_n-1 + h": lambda h, n: fmu_times(h, n),
    "accumulated t += h": lambda h, n: np.concatenate([[0.0], np.cumsum(np.full(n, h))]),
}


@pytest.mark.parametrize("scheme", TIME_SCHEMES.values(), ids=TIME_SCHEMES.keys())
@pytest.mark.parametrize("h", [0.1, 0.05, 0.025, 0.02, 0.001], ids=lambda h: f"h={h}")
def test_pulse_of_width_20_at_20(h, scheme):
    """The paper's pulse: on exactly at the communication points n*h in [20, 40), decided in
    integer arithmetic, whatever the floating-point error of the times (the accumulated times
    fall just below 20 or 40 for several of these steps)."""
    per_20 = round(20 / h)
    times = scheme(h, 3 * per_20)
    s = SignalSourceCore(Waveform.PULSE, amplitude=1.0, offset=0.0, start_time=20.0, width=20.0)
    y = np.array([s(t) for t in times])
    n = np.arange(len(times))
    expected = np.where((n >= per_20) & (n < 2 * per_20), 1.0, 0.0)
    assert y.tolist() == expected.tolist()


def test_pulse_edges_and_zero_width():
    s = SignalSourceCore(Waveform.PULSE, amplitude=3.0, offset=1.0, start_time=20.0, width=20.0)
    assert [s(t) for t in (20 - 1e-6, 20 - 1e-12, 20.0, 39.999999, 40 - 1e-12, 40.0, 40 + 1e-12)] \
        == [1.0, 4.0, 4.0, 4.0, 1.0, 1.0, 1.0]
    z = SignalSourceCore(Waveform.PULSE, start_time=1.0, width=0.0)
    assert {z(t) for t in np.linspace(0, 2, 201)} == {0.0}


def test_sine_against_its_definition():
    s = SignalSourceCore(Waveform.SINE, amplitude=0.7, offset=0.2, start_time=1.5,
                         frequency=3.3, phase=0.4)
    t = np.linspace(0.0, 5.0, 1001)
    y = np.array([s(x) for x in t])
    ref = np.where(t >= 1.5, 0.2 + 0.7 * np.sin(2 * np.pi * 3.3 * (t - 1.5) + 0.4), 0.2)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-14)


def noise_core(**kw):
    args = dict(waveform=Waveform.NOISE, noise_power=0.02, sample_time=0.1, seed=5, offset=0.0)
    args.update(kw)
    return SignalSourceCore(**args)


def test_noise_statistics():
    """Band-limited white noise: N(0, noise_power / sample_time), uncorrelated samples."""
    power, ts, n = 0.02, 0.1, 20_000
    s = noise_core(noise_power=power, sample_time=ts)
    x = np.array([s((k + 0.5) * ts) for k in range(n)])
    var = power / ts
    assert np.var(x) == pytest.approx(var, rel=0.05)  # standard error sqrt(2/n) = 1 %
    assert abs(np.mean(x)) < 5 * math.sqrt(var / n)
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 5 / math.sqrt(n)
    assert stats.kstest(x / math.sqrt(var), "norm").pvalue > 1e-4


def test_noise_is_held_for_sample_time_from_start_time():
    s = noise_core(start_time=2.0, sample_time=0.25, offset=1.0)
    assert s(0.0) == 1.0 and s(2.0 - 1e-6) == 1.0
    for k in range(40):
        edge = 2.0 + k * 0.25
        held = {s(edge + f * 0.25) for f in (0.0, 0.1, 0.5, 0.9, 0.999)}
        assert len(held) == 1
        assert s(edge + 0.25) != s(edge)


def test_noise_index_from_master_times():
    """With h = 0.01 and sample_time 0.1, step n holds sample n // 10, whatever the float error."""
    s = noise_core(sample_time=0.1)
    for times in (np.arange(2001) * 0.01, fmu_times(0.01, 2000)):
        got = [s.noise_index(t) for t in times]
        assert got == [n // 10 for n in range(len(times))]


def test_noise_seed():
    a, b, c = noise_core(seed=1), noise_core(seed=1), noise_core(seed=2)
    t = np.arange(500) * 0.1
    ya, yb, yc = ([s(x) for x in t] for s in (a, b, c))
    assert ya == yb
    assert sum(p != q for p, q in zip(ya, yc)) == len(t)


def test_noise_power_zero_is_offset():
    s = noise_core(noise_power=0.0, offset=0.3)
    assert {s(t) for t in np.arange(100) * 0.1} == {0.3}


@pytest.mark.parametrize("kwargs, name", [
    (dict(waveform=5), "waveform"), (dict(waveform=-1), "waveform"),
    (dict(sample_time=0.0), "sample_time"), (dict(sample_time=-0.1), "sample_time"),
    (dict(width=-1.0), "width"), (dict(noise_power=-0.1), "noise_power"),
    (dict(frequency=-1.0), "frequency"), (dict(amplitude=math.nan), "amplitude"),
    (dict(start_time=math.inf), "start_time"), (dict(seed=-1), "seed"),
], ids=lambda v: str(v) if isinstance(v, dict) else None)
def test_signal_rejects_bad_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SignalSourceCore(**kwargs)
