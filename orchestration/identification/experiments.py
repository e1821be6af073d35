"""The paper's identification experiments (section 4) run on the PiezoActuator FMU.

Single-FMU runs: the voltage ``u`` is given per communication step (held over the step, as the
FMU holds its input; the record says so, ``meta["input_hold"] = "zoh"``, and
:func:`~orchestration.identification.fit.write_record` writes that beside the CSV) and ``x`` is sampled at every communication point ``t_n = start + n h``.
Each experiment returns an :class:`orchestration.identification.fit.Record` (``time`` [s], ``u`` [V],
``x`` [m]) that :func:`orchestration.identification.fit.write_record` writes as the CSV the
``pza-cosim identify`` command reads.

* :func:`sine_experiment`: ``u = offset + Vpp/2 sin(2 pi f t + phase)``; the default
  (``offset = Vpp/2``, ``phase = -pi/2``) is the unipolar ``Vpp/2 (1 - cos 2 pi f t)``, which
  starts at 0 V with zero slope, as a piezo amplifier drives an actuator;
* :func:`paper_sine_experiments`: the paper's 1 Hz and 10 Hz, 10 V and 50 V peak to peak;
* :func:`step_experiment`: the open-loop step of Fig. 7 (75 V), with a short pre-step segment so
  that the record shows the level before the step;
* :func:`chirp_experiment`: a richer experiment (linear chirp up past the resonance) that
  identifies ``tau_prod`` where the paper's low-frequency sines cannot;
* :func:`add_measurement_noise`: white sensor noise of a stated fraction of the range, seeded;
* :func:`plot_hysteresis_loop`: x against u for the sinusoidal records (PNG, matplotlib Agg).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, List, Mapping, Optional, Sequence, Union

import numpy as np

from orchestration.engine.fmu import FMUPackage
from orchestration.identification.fit import Record
from orchestration.engine.master import DEFAULT_FMU_DIR
from pza_fmu_src.core import paper
from orchestration.util.output import atomic_path

__all__ = ["run_plant", "sine_experiment", "paper_sine_experiments", "step_experiment",
           "chirp_experiment", "add_measurement_noise", "plot_hysteresis_loop",
           "PAPER_SINES"]

#: (frequency [Hz], peak-to-peak [V]) of the paper's sinusoidal tests
PAPER_SINES = paper.SINE_TESTS

FMULike = Union[FMUPackage, str, Path, None]


def _package(fmu: FMULike) -> FMUPackage:
    if isinstance(fmu, FMUPackage):
        return fmu
    return FMUPackage(Path(fmu) if fmu is not None else DEFAULT_FMU_DIR / "PiezoActuator.fmu")


def run_plant(u: Sequence[float], step: float, parameters: Optional[Mapping[str, object]] = None,
              fmu: FMULike = None, start: float = 0.0, name: str = "record",
              instance_name: str = "plant") -> Record:
    """Drive one PiezoActuator instance with ``u[n]`` over ``[t_n, t_n + step)``.

    Returns the record of the ``len(u)`` communication points ``t_n = start + n step``
    (``x[n]`` is the displacement at ``t_n``, before ``u[n]`` acts; the plant has no direct
    feedthrough).  ``parameters`` are set before initialization (names as in the FMU).
    """
    u = np.asarray(u, dtype=float)
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"the communication step must be finite and > 0, not {step!r}")
    pkg = _package(fmu)
    close_pkg = not isinstance(fmu, FMUPackage)
    n = len(u)
    t = start + step * np.arange(n)
    x = np.empty(n)
    try:
        inst = pkg.instantiate(instance_name)
        try:
            inst.initialize(start_time=start, stop_time=float(t[-1] + step),
                            parameters=dict(parameters or {}))
            (_, vr_u), (_, vr_x) = inst.vr("u"), inst.vr("x")
            for i in range(n):
                inst.set_real([vr_u], [float(u[i])])
                x[i] = inst.get_real([vr_x])[0]
                if i < n - 1:
                    inst.do_step(float(t[i]), step)
            guid = pkg.guid
        finally:
            inst.close()
    finally:
        if close_pkg:
            pkg.cleanup()
    meta = {"fmu": pkg.model_name, "guid": guid, "step": step, "start": start,
            "parameters": dict(parameters or {}),
            "input_hold": "zoh", "input_hold_source": "run_plant: u[n] held over each step"}
    return Record(t, u, x, name=name, meta=meta)


def _grid(duration: float, step: float, start: float = 0.0) -> np.ndarray:
    n = int(round(duration / step))
    if n < 1 or not math.isclose(n * step, duration, rel_tol=1e-9, abs_tol=1e-15):
        raise ValueError(f"the duration {duration!r} s must be a whole number of steps "
                         f"{step!r} s")
    return start + step * np.arange(n + 1)


def sine_experiment(frequency: float, vpp: float, periods: float = 1.0, step: float = 1e-4,
                    offset: Optional[float] = None, phase: float = -math.pi / 2,
                    parameters: Optional[Mapping[str, object]] = None, fmu: FMULike = None,
                    name: Optional[str] = None) -> Record:
    """One sinusoidal test: ``u = offset + vpp/2 sin(2 pi frequency t + phase)``.

    Default offset ``vpp/2`` and phase ``-pi/2`` give ``vpp/2 (1 - cos 2 pi f t)`` (0 V to
    ``vpp``, starting at rest).  ``periods`` periods, communication step ``step``.
    """
    if not (frequency > 0 and vpp > 0):
        raise ValueError(f"frequency and vpp must be > 0 (got {frequency!r} Hz, {vpp!r} V)")
    off = vpp / 2.0 if offset is None else offset
    t = _grid(periods / frequency, step)
    u = off + vpp / 2.0 * np.sin(2 * math.pi * frequency * t + phase)
    rec = run_plant(u, step, parameters, fmu, name=name or f"sine_{frequency:g}Hz_{vpp:g}Vpp")
    rec.meta.update(kind="sine", frequency=frequency, vpp=vpp, offset=off, phase=phase)
    return rec


def paper_sine_experiments(parameters: Optional[Mapping[str, object]] = None,
                           fmu: FMULike = None, periods: Optional[Mapping[float, float]] = None,
                           steps: Optional[Mapping[float, float]] = None) -> List[Record]:
    """The paper's four sinusoidal tests (1 Hz and 10 Hz; 10 V and 50 V peak to peak).

    Per frequency: ``periods`` (default 1 period at 1 Hz, 2 at 10 Hz) and communication
    ``steps`` (default 5e-4 s at 1 Hz, 1e-4 s at 10 Hz: 2000 samples per record).
    """
    periods = {1.0: 1.0, 10.0: 2.0, **(periods or {})}
    steps = {1.0: 5e-4, 10.0: 1e-4, **(steps or {})}
    pkg = _package(fmu)
    try:
        return [sine_experiment(f, vpp, periods=periods[f], step=steps[f],
                                parameters=parameters, fmu=pkg) for f, vpp in PAPER_SINES]
    finally:
        if not isinstance(fmu, FMUPackage):
            pkg.cleanup()


def step_experiment(amplitude: float = paper.STEP_VOLTAGE, duration: float = 0.06, step: float = 2e-5,
                    t_step: float = 1e-3, parameters: Optional[Mapping[str, object]] = None,
                    fmu: FMULike = None, name: str = "step") -> Record:
    """The open-loop step of Fig. 7: 0 V until ``t_step``, then ``amplitude`` V."""
    t = _grid(duration, step)
    u = np.where(t >= t_step - 1e-12 * step, float(amplitude), 0.0)
    rec = run_plant(u, step, parameters, fmu, name=name)
    rec.meta.update(kind="step", amplitude=amplitude, t_step=t_step)
    return rec


def chirp_experiment(f0: float = 1.0, f1: float = 500.0, duration: float = 0.5,
                     vpp: float = 50.0, step: float = 1e-4,
                     parameters: Optional[Mapping[str, object]] = None, fmu: FMULike = None,
                     name: str = "chirp") -> Record:
    """Linear chirp ``vpp/2 (1 - cos phi(t))``, instantaneous frequency ``f0 -> f1``.

    Sweeping through the resonance (about 130 Hz for eq. 31) makes ``tau_prod`` visible.
    """
    if not (0 < f0 < f1 < 0.5 / step):
        raise ValueError(f"need 0 < f0 < f1 < Nyquist 1/(2 step) (got {f0!r}, {f1!r}, "
                         f"step {step!r})")
    t = _grid(duration, step)
    phi = 2 * math.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t ** 2)
    u = vpp / 2.0 * (1.0 - np.cos(phi))
    rec = run_plant(u, step, parameters, fmu, name=name)
    rec.meta.update(kind="chirp", f0=f0, f1=f1, vpp=vpp)
    return rec


def add_measurement_noise(record: Record, level: float, seed: int = 0) -> Record:
    """A copy of ``record`` with white Gaussian noise on ``x`` of standard deviation
    ``level * range(x)`` (numpy ``default_rng(seed)``)."""
    rng = np.random.default_rng(seed)
    sigma = float(level) * float(np.ptp(record.x))
    x = record.x + rng.normal(0.0, sigma, len(record.x))
    meta = dict(record.meta, noise_level=level, noise_sigma=sigma, noise_seed=seed)
    return Record(record.time.copy(), record.u.copy(), x, name=record.name, meta=meta)


def plot_hysteresis_loop(records: Iterable[Record], path: Union[str, Path],
                         title: str = "PiezoActuator: x against u (sinusoidal tests)",
                         last_period_only: bool = True) -> Path:
    """Plot x [um] against u [V] for each record (one curve per record) into a PNG.

    With ``last_period_only`` a sine record (``meta['frequency']``) shows only its last period,
    the settled loop.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    try:
        for rec in records:
            t, u, x = rec.time, rec.u, rec.x
            f = rec.meta.get("frequency") if isinstance(rec.meta, dict) else None
            if last_period_only and f:
                keep = t >= t[-1] - 1.0 / float(f) - 1e-12
                u, x = u[keep], x[keep]
            ax.plot(u, x * 1e6, label=rec.name, lw=1.2)
        ax.set_xlabel("u [V]")
        ax.set_ylabel("x [um]")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
    finally:
        plt.close(fig)
    return path
