"""FMU ``SignalSource``: constant, step, pulse, band-limited white noise or sine.

``waveform`` (Integer): 0 constant, 1 step, 2 pulse, 3 band-limited white noise, 4 sine; the
definitions are in :mod:`pza_fmu_src.core.signals`.  The output at a communication point is the
signal at that time exactly; a time within 1e-9 * max(1 s, |edge|) of an event edge counts as at
the edge (right-continuous).  The signal is a function of time only, so the FMU state is the time.
"""
from .core.paper import NOISE_SAMPLE_TIME, NOISE_SEED
from .core.signals import SignalSourceCore
from .slave import PzaSlave, Var, positive


class SignalSource(PzaSlave):
    description = ("Test signal y(t), waveform: 0 constant (offset + amplitude), 1 step at "
                   "start_time, 2 pulse on [start_time, start_time + width), 3 band-limited white "
                   "noise (Simulink-like: sqrt(noise_power/sample_time) * N(0,1) held for "
                   "sample_time from start_time, reproducible from seed), 4 sine from start_time")
    variables = (
        Var.parameter("waveform", 1, description="0 constant, 1 step, 2 pulse, 3 band-limited "
                      "white noise, 4 sine", type="Integer", min=0, max=4),
        Var.parameter("amplitude", 1.0, description="level added to offset when on; sine "
                      "amplitude; unused by the noise (unit as connected)"),
        Var.parameter("offset", 0.0, description="output level when off (unit as connected)"),
        Var.parameter("start_time", 0.0, "s", "step time, pulse start, start of noise and sine"),
        Var.parameter("width", 1.0, "s", "pulse width: on for start_time <= t < start_time + "
                      "width", min=0.0),
        Var.parameter("frequency", 1.0, "Hz", "sine frequency", min=0.0),
        Var.parameter("phase", 0.0, "rad", "sine phase at start_time"),
        Var.parameter("noise_power", 0.1, description="noise power: height of the power spectral "
                      "density, as in Simulink's Band-Limited White Noise (unit as connected, "
                      "squared, times s)", min=0.0),
        Var.parameter("sample_time", NOISE_SAMPLE_TIME, "s", "noise sample time (each sample held this long)",
                      min=0.0, checks=(positive,)),
        Var.parameter("seed", NOISE_SEED, description="noise seed (same seed, same noise)",
                      type="Integer", min=0, max=2147483647),
        Var.output("y", description="the signal at the communication point (unit as connected)",
                   getter="output_y"),
    )

    core_parameters = ("waveform", "amplitude", "offset", "start_time", "width", "frequency",
                       "phase", "noise_power", "sample_time", "seed")

    def make_core(self) -> SignalSourceCore:
        return SignalSourceCore(self.waveform, self.amplitude, self.offset, self.start_time,
                                self.width, self.frequency, self.phase, self.noise_power,
                                self.sample_time, self.seed)

    def step(self, t: float, h: float) -> None:
        pass  # a function of time only

    def get_state(self):
        return {}  # nothing but the time, which the base class keeps in the FMU state

    def set_state(self, state) -> None:
        pass

    def output_y(self) -> float:
        return self._core(self.time)
