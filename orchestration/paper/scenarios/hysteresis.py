"""The scenarios beyond the paper that make the Dahl hysteresis matter (issue 14).

``hysteresis`` (x(u) and F_h(x) loops of slow and fast sines, paper's and realistic
parameters) and the realistic-actuator copies of fig11, fig13 and fig17.  The realistic actuator is the preset of
orchestration/paper/presets (see there).  :func:`scenarios` makes them as new objects from the
base scenarios, which it reads and does not change; the registry
(:data:`orchestration.paper.scenarios.SCENARIOS`) adds them.
"""
from __future__ import annotations

import dataclasses

from typing import Callable, Dict, List, Mapping, Tuple

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt, loop_closure, loop_opening
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import (HYSTERESIS_CHOICE, PLANT_VARIATION,
                                                   SINE_COUPLING, UNIT)
from orchestration.engine.system import System
from orchestration.paper.presets import load
from orchestration.paper.presets import voltage_range
from orchestration.engine.master import read_csv
from orchestration.util.output import atomic_path

def realistic_plant() -> Dict[str, float]:
    """The PiezoActuator parameters of the realistic actuator preset."""

    return load("realistic_actuator")


REALISTIC = "realistic_actuator"


def with_stack_range(system: System, preset: str = REALISTIC) -> System:
    """``system`` with its controller (if any) limited to the stack's voltage range (issue 23
    item 5: a realistic actuator is never driven outside it by the controller)."""
    if not any(c.name == "controller" for c in system.components):
        return system
    lo, hi = voltage_range(preset)
    return system.with_parameters({"controller.u_min": lo, "controller.u_max": hi})


def limit_metrics(system: System, result, preset: str = REALISTIC) -> Dict[str, object]:
    """Time the controller's output spends at a limit of the stack's range, and the range of
    the voltage the plant receives (``plant.u`` comes from the compensator when there is one,
    which is not limited)."""
    import numpy as np

    lo, hi = voltage_range(preset)
    t = np.asarray(result.time)
    dt = np.diff(t)
    out: Dict[str, object] = {"u_range_V": [lo, hi]}
    names = {c.name for c in system.components}
    if "controller" in names:
        u = np.asarray(result.get("controller.u"))[:-1]
        at_lo, at_hi = u <= lo, u >= hi
        out["time_at_u_min_s"] = float(np.sum(dt[at_lo]))
        out["time_at_u_max_s"] = float(np.sum(dt[at_hi]))
        out["time_at_limit_fraction"] = float(np.sum(dt[at_lo | at_hi]) / (t[-1] - t[0]))
    src = ("compensator.u_c" if "compensator" in names else
           "controller.u" if "controller" in names else "reference.y")
    up = np.asarray(result.get(src))
    out["plant_u_min_V"], out["plant_u_max_V"] = float(up.min()), float(up.max())
    return out


def _last_period(result, f: float):
    import numpy as np

    t = result.time
    keep = t >= t[-1] - 1.0 / f + 1e-9
    return np.asarray(result.get("reference.y"))[keep], np.asarray(result.get("plant.x"))[keep]


def _hysteresis_metrics(f: float) -> Callable:
    def metrics(run, system, result, again):

        u, x = _last_period(result, f)
        lin = again({"plant.hysteresis": False})
        u0, x0 = _last_period(lin, f)
        # issue 23 item 4: the opening at equal u inside the stroke, and the closure apart,
        # so that a ratchet's creep is not counted as hysteresis
        return {"hysteresis_width": abs(loop_opening(u, x)),
                "hysteresis_opening_signed": loop_opening(u, x),
                "closure": loop_closure(x),
                "phase_lag_width": abs(loop_opening(u0, x0)),
                "x_peak_to_peak": float(x.max() - x.min()),
                "frequency": f}
    return metrics


def _plot_hysteresis(scn, runs, out_dir):
    """x(u) and F_h(x) of the last period of every run (Fig. 8's loop)."""
    from pathlib import Path

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.8), dpi=110)
    for run, info in runs.items():
        d = read_csv(info.csv if hasattr(info, "csv") else info["csv"])
        f = float(run.split("-")[-1].rstrip("Hz"))
        t = d["time"]
        last = t >= t[-1] - 1.0 / f + 1e-9
        style = "-" if run.startswith("realistic") else "--"
        ax1.plot(d["reference.y"][last], d["plant.x"][last] / UNIT, style, lw=1.1, label=run)
        ax2.plot(d["plant.x"][last] / UNIT, d["plant.F_h"][last], style, lw=1.1, label=run)
    ax1.set_xlabel("voltage u [V]")
    ax1.set_ylabel("displacement x [um]")
    ax1.set_title("x(u): hysteresis and phase lag (last period)", fontsize=10)
    ax2.set_xlabel("displacement x [um]")
    ax2.set_ylabel("Dahl force F_h [N]")
    ax2.set_title("F_h(x): the Dahl loop (Fig. 8b), last period", fontsize=10)
    for ax in (ax1, ax2):
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{scn.id}: {scn.title}", fontsize=10)
    fig.tight_layout()
    path = Path(out_dir) / f"{scn.id}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


HYSTERESIS_FREQUENCIES = (0.1, 1.0, 10.0)
#: periods of each sine from rest (the loop is the last one's) and communication steps in one
PERIODS = 2
STEPS_PER_PERIOD = 1000


def _hysteresis() -> Scenario:
    import math

    stop = PERIODS / min(HYSTERESIS_FREQUENCIES)
    sets = (("paper", lambda: {}), ("realistic", realistic_plant))

    def build(f: float, params: Callable[[], Dict[str, float]], label: str):
        u = dg.signal(waveform=4, amplitude=50.0, offset=50.0, frequency=f,
                      phase=-math.pi / 2, start_time=0.0)

        def make() -> System:
            p = {"hysteresis": True}
            p.update(params())
            return dg.open_loop(u, plant=p, description=f"open-loop {label} actuator, "
                                f"{f:g} Hz sine 0-100 V from rest")
        return make

    runs = []
    for label, params in sets:
        for f in HYSTERESIS_FREQUENCIES:
            runs.append(Run(f"{label}-{f:g}Hz", build(f, params, label),
                            f"u = 50 (1 - cos 2 pi {f:g} t) V, {label} parameters",
                            stop_time=PERIODS / f, step=1.0 / (STEPS_PER_PERIOD * f)))
    metrics = {r.name: _hysteresis_metrics(float(r.name.split("-")[-1].rstrip("Hz")))
               for r in runs}
    return Scenario(
        id="hysteresis", title="Hysteresis loops x(u) and F_h(x): 0.1, 1, 10 Hz sines from rest",
        paper="section 4, Fig. 8 (beyond the paper: it shows no loop)", stop_time=stop,
        step=1.0 / (STEPS_PER_PERIOD * min(HYSTERESIS_FREQUENCIES)), runs=runs,
        coupling="linear+rates",
        windows=[EventWindow("sine", 0.0, stop, "noise", None, 0.0)],
        primary="sine", paper_numbers={},
        paper_claim="The paper models the hysteresis by eq. 22-25 but shows no loop.",
        choices=[Choice("drive", "u = 50 (1 - cos 2 pi f t) V, f = 0.1, 1, 10 Hz, from rest, "
                        f"{PERIODS} periods of each at {STEPS_PER_PERIOD} steps per period; "
                        "loops of the last period",
                        "A stack is driven unipolar over its 0-100 V range; the slowest sine "
                        "is quasi-static, so its loop is hysteresis alone.  The Dahl model is "
                        "rate independent: its loop depends on the periods driven, not on the "
                        "seconds, so every frequency gets the same number of periods (the "
                        "realistic preset is the steady Dahl law 1: its loop closes, "
                        "docs/hysteresis.md 6)."),
                 SINE_COUPLING,
                 Choice("metric", "hysteresis_width: largest opening of x(u) at equal u "
                        "inside the stroke (the inner 90 % of the u range) on the last period "
                        "/ its peak-to-peak x (hysteresis_opening_signed: > 0 "
                        "counter-clockwise); closure: x(end) - x(start) of that period / its "
                        "peak-to-peak (a ratchet's creep, not hysteresis); phase_lag_width: "
                        "the opening with hysteresis off (the linear dynamics' share)",
                        "The linear part alone opens an elliptic loop from its phase lag, "
                        "growing with f; the Dahl loop is rate independent.  The difference "
                        "of the two is the hysteresis.")],
        guard_bound=1e-2, growth_test=False, events=[],  # a loop, not a decay
        run_metrics=lambda run, system, result, again: metrics[run](run, system, result, again),
        plot_fn=_plot_hysteresis)


def _on_realistic(base: Scenario) -> Scenario:
    """``base`` (fig11, fig13, fig17) with the realistic actuator: the same runs and windows;
    fig13's 10 % variation applied to the realistic parameters."""

    def wrap(run: Run) -> Run:
        def make() -> System:
            s = run.build()
            p = realistic_plant()
            if base.id == "fig13":
                for k, factor in PLANT_VARIATION.items():
                    p[k] *= factor
            return with_stack_range(s.with_parameters({f"plant.{k}": v for k, v in p.items()}))
        return Run(run.name, make, run.note)

    def metrics(run, system, result, again):
        import numpy as np

        lin = again({"plant.hysteresis": False})
        y = np.asarray(result.get("output.y"))
        y0 = np.interp(result.time, lin.time, np.asarray(lin.get("output.y")))
        return {"hysteresis_error_rms": float(np.sqrt(np.mean((y - y0) ** 2))),
                "hysteresis_error_max": float(np.max(np.abs(y - y0))),
                **limit_metrics(system, result)}

    return dataclasses.replace(
        base, id=f"{base.id}-realistic", title=f"{base.title}, realistic actuator",
        runs=[wrap(r) for r in base.runs], run_metrics=metrics, in_reproduce=False,
        reproduce_step=None,
        choices=[c for c in base.choices if c is not HYSTERESIS_CHOICE] + [Choice(
            "actuator", "the realistic preset (orchestration/paper/presets/realistic_actuator.json)"
            + (" with the 10 % variation of fig13 applied to it" if base.id == "fig13" else ""),
            "Issue 14: the paper's controllers on an actuator with 12 % hysteresis; the "
            "controllers keep the paper's model (eq. 9)."), Choice(
            "voltage range", "the controller's output limited to the stack's 0-100 V "
            "(u_min, u_max, with anti-windup; the preset's _meta.voltage_range if it has one)",
            "Issue 23: no stack takes voltage outside its range; metrics.json reports the time "
            "spent at a limit.")])


def _hysteresis_summary(p, m, ref) -> Tuple[str, str, str]:
    return ("(no loop shown)", f"width {fmt(m.get('hysteresis_width'), '{:.4f}')}, phase lag "
            f"{fmt(m.get('phase_lag_width'), '{:.4f}')}", "-")


def _hysteresis_explain(m, facts) -> List[str]:
    L = []
    for rn, mm in m.items():
        w, lag = mm.get("hysteresis_width"), mm.get("phase_lag_width")
        if w is None or lag is None:
            continue
        L.append(f"- {rn}: loop width {w:.2%} of the travel; the linear part alone (phase lag, "
                 f"hysteresis off) {lag:.2%}: hysteresis about {max(w - lag, 0):.2%} (the two "
                 "widths add only roughly).")
    L.append("- Slow sines separate the two: the phase-lag loop grows with f, the Dahl loop does "
             "not.  With the paper's parameters the loop is phase lag alone.  The realistic "
             "preset is the steady Dahl law (hysteresis_law = 1) fitted to a Bouc-Wen "
             "stack: its loop closes (closure in metrics.json; docs/hysteresis.md 6).")
    return L


def scenarios(base: Mapping[str, Scenario]) -> List[Scenario]:
    """The hysteresis scenario and the realistic-actuator copies of fig11, fig13 and fig17
    (new Scenario objects: ``base`` is read, not changed)."""
    hysteresis = dataclasses.replace(_hysteresis(), summary=_hysteresis_summary,
                                     explain=_hysteresis_explain)
    return [hysteresis] + [_on_realistic(base[i])
                                         for i in ("fig11", "fig13", "fig17")]
