"""The scenarios beyond the paper that make the Dahl hysteresis matter (issues 14 and 23).

``hysteresis`` (x(u) and F_h(x) loops of slow and fast sines: the paper's parameters, the
realistic preset and the Bouc-Wen stack) and the stack copies of fig11, fig13 and fig17 on both
presets (``fig11-realistic``, ``fig11-bouc-wen``, ...), driven around the middle of the stack's
voltage range (:func:`on_stack`).  The presets are those of orchestration/paper/presets (see
there).  :func:`scenarios` makes them as new objects from the base scenarios, which it reads and
does not change; the registry (:data:`orchestration.paper.scenarios.SCENARIOS`) adds them.
"""
from __future__ import annotations

import dataclasses

from typing import Callable, Dict, List, Mapping, Optional, Tuple

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import (EventWindow, fmt, loop_closure, loop_opening,
                                         window_metrics)
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import (HYSTERESIS_CHOICE, PLANT_VARIATION,
                                                   SINE_COUPLING, UNIT)
from orchestration.components import catalogue
from orchestration.engine.system import Component, Connection, System
from orchestration.paper.presets import load
from orchestration.paper.presets import voltage_range
from orchestration.engine.master import read_csv
from orchestration.util.output import atomic_path
from pza_fmu_src.core.hysteresis_laws import BOUC_WEN, bouc_wen_advance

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


def _controller_limits(system: System) -> Optional[Tuple[float, float]]:
    """The controller's own ``(u_min, u_max)`` [V] where the system sets both, else None."""
    for c in system.components:
        if c.name == "controller" and "u_min" in c.parameters and "u_max" in c.parameters:
            return float(c.parameters["u_min"]), float(c.parameters["u_max"])
    return None


def limit_metrics(system: System, result, preset: str = REALISTIC) -> Dict[str, object]:
    """Time the controller's output spends at a limit, and the range of the voltage the plant
    receives (whatever feeds ``plant.u``: the controller, the bias sum of :func:`on_stack`, or
    a compensator, which is not limited).  The limits are the controller's own ``u_min``,
    ``u_max`` where the system sets them (around a bias they are the stack's range minus the
    bias), else the preset's voltage range; ``u_range_V`` is the preset's range, the one the
    plant's input must keep to."""
    import numpy as np

    lo, hi = voltage_range(preset)
    t = np.asarray(result.time)
    dt = np.diff(t)
    out: Dict[str, object] = {"u_range_V": [lo, hi]}
    names = {c.name for c in system.components}
    if "controller" in names:
        clo, chi = _controller_limits(system) or (lo, hi)
        u = np.asarray(result.get("controller.u"))[:-1]
        at_lo, at_hi = u <= clo, u >= chi
        out["controller_u_range_V"] = [clo, chi]
        out["time_at_u_min_s"] = float(np.sum(dt[at_lo]))
        out["time_at_u_max_s"] = float(np.sum(dt[at_hi]))
        out["time_at_limit_fraction"] = float(np.sum(dt[at_lo | at_hi]) / (t[-1] - t[0]))
    src = next((c.src for c in system.connections if c.dst == "plant.u"), "reference.y")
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
        style = ":" if run.startswith("paper") else "-" if run.startswith("realistic") else "--"
        ax1.plot(d["reference.y"][last], d["plant.x"][last] / UNIT, style, lw=1.1, label=run)
        ax2.plot(d["plant.x"][last] / UNIT, d["plant.F_h"][last], style, lw=1.1, label=run)
    ax1.set_xlabel("voltage u [V]")
    ax1.set_ylabel("displacement x [um]")
    ax1.set_title("x(u): hysteresis and phase lag (last period)", fontsize=10)
    ax2.set_xlabel("displacement x [um]")
    ax2.set_ylabel("hysteresis force F_h [N]")
    ax2.set_title("F_h(x) (Fig. 8b; Bouc-Wen: K h), last period", fontsize=10)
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
    sets = (("paper", lambda: {}), ("realistic", realistic_plant),
            ("bouc-wen", lambda: load("bouc_wen_stack")))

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
        id="hysteresis", title="Hysteresis loops x(u) and F_h(x): 0.1, 1, 10 Hz sines from rest, the paper's "
        "parameters and both stack presets",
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
                        "is quasi-static, so its loop is hysteresis alone.  The Dahl and "
                        "Bouc-Wen models are rate independent: its loop depends on the periods driven, not on the "
                        "seconds, so every frequency gets the same number of periods (both "
                        "stack presets close their loop within the second period: closure in "
                        "metrics.json; docs/hysteresis.md 3)."),
                 SINE_COUPLING,
                 Choice("metric", "hysteresis_width: largest opening of x(u) at equal u "
                        "inside the stroke (the inner 90 % of the u range) on the last period "
                        "/ its peak-to-peak x (hysteresis_opening_signed: > 0 "
                        "counter-clockwise); closure: x(end) - x(start) of that period / its "
                        "peak-to-peak (a ratchet's creep, not hysteresis); phase_lag_width: "
                        "the opening with hysteresis off (the linear dynamics' share)",
                        "The linear part alone opens an elliptic loop from its phase lag, "
                        "growing with f; a hysteresis loop is rate independent.  The difference "
                        "of the two is the hysteresis.")],
        guard_bound=1e-2, growth_test=False, events=[],  # a loop, not a decay
        run_metrics=lambda run, system, result, again: metrics[run](run, system, result, again),
        plot_fn=_plot_hysteresis)


#: the stack presets the paper's closed loops are copied onto: label (the copies' id suffix)
#: -> preset name (orchestration/paper/presets)
STACKS = {"realistic": REALISTIC, "bouc-wen": "bouc_wen_stack"}
#: the copies in ``reproduce``'s default set: the Bouc-Wen stack's.  Its loop and the realistic
#: preset's agree to 2.5e-4 of the stroke (the one is fitted to the other), and so do the
#: conclusions; law 1's closed loops run on its integrator (strong coupling), about 4 times the
#: Bouc-Wen copies' cost: with them the main job took twice its time (measured side by side,
#: docs/hysteresis.md 7).  ``pza-cosim reproduce fig11-realistic fig13-realistic
#: fig17-realistic`` runs the others.
IN_REPRODUCE = ("bouc-wen",)


def bias_voltage(preset: str) -> float:
    """The operating point of the copies [V]: the middle of the stack's voltage range."""
    lo, hi = voltage_range(preset)
    return 0.5 * (lo + hi)


def operating_point(plant: Mapping[str, float], u0: float) -> float:
    """The stack's rest position [m] under the bias ``u0`` [V], where the copies start.

    Law 2 (Bouc-Wen): the plant's voltage memory starts at 0 V, so its first step moves ``h``
    along 0 -> u0 (the virgin branch): ``x = T u0/K - h(u0)``.  Laws 0 and 1 start with the
    Dahl state at zero wherever x starts: F_h = 0 there, ``x = T u0/K`` (the stack at rest at
    the bias with its hysteresis state relaxed, as after a decaying oscillation around it)."""
    x_lin = plant["T"] * u0 / plant["K"]
    if plant.get("hysteresis", True) and int(plant.get("hysteresis_law", 0)) == BOUC_WEN:
        return x_lin - bouc_wen_advance(0.0, u0, plant["bw_d"], plant["bw_alpha"],
                                        plant["bw_beta"], plant["bw_gamma"])
    return x_lin


def biased(system: System, u0: float, preset: str) -> System:
    """``system`` (a closed loop) around the bias ``u0`` [V]: ``plant.u = u0 + controller.u``
    (a Sum ``drive`` and a constant SignalSource ``bias``: the master does no arithmetic), the
    controller limited to the stack's range minus the bias, the plant starting at rest at its
    operating point (:func:`operating_point`) and the measured output zeroed there
    (``disturbance.offset = -x_op``: y = x - x_op + d; a delay's line starts full of x_op).
    The controllers' models are linear,
    so with hysteresis off the loop is the paper's loop shifted by (u0, x_op) exactly."""
    names = {c.name for c in system.components}
    if not {"controller", "plant", "disturbance"} <= names:
        raise ValueError(f"system {system.name!r}: biased() needs a closed loop with a "
                         f"controller, a plant and a disturbance (it has {sorted(names)})")
    comps = list(system.components) + [
        Component("bias", catalogue.model_for_role("source"), dg.constant(u0)),
        Component("drive", catalogue.model_for_role("sum"), {"k1": 1.0, "k2": 1.0, "k3": 0.0})]
    cons = []
    for c in system.connections:
        if c.src == "controller.u" and c.dst == "plant.u":
            cons += [Connection("controller.u", "drive.u1"), Connection("bias.y", "drive.u2"),
                     Connection("drive.y", "plant.u")]
        else:
            cons.append(c)
    out = System(system.name, comps, cons, record=list(system.record) + ["drive.y"],
                 description=system.description + f"; around a {u0:g} V bias (plant.u = "
                 f"{u0:g} V + controller.u, y zeroed at the rest position there)")
    plant = next(c for c in out.components if c.name == "plant").parameters
    x_op = operating_point(plant, u0)
    lo, hi = voltage_range(preset)
    values = {"plant.x0": x_op, "disturbance.offset": -x_op,
              "controller.u_min": lo - u0, "controller.u_max": hi - u0}
    if "delay" in names:  # the measurement line holds the rest position, not 0 m
        values["delay.y_start"] = x_op
    return out.with_parameters(values)


def _linear_overrides(system: System) -> Dict[str, object]:
    """The parameters that make ``system`` (a :func:`biased` loop) the same loop with hysteresis
    off, at rest at its own operating point (T u0/K)."""
    plant = dict(next(c for c in system.components if c.name == "plant").parameters)
    u0 = float(next(c for c in system.components if c.name == "bias").parameters["amplitude"])
    plant["hysteresis"] = False
    x_lin = operating_point(plant, u0)
    out = {"plant.hysteresis": False, "plant.x0": x_lin, "disturbance.offset": -x_lin}
    if any(c.name == "delay" for c in system.components):
        out["delay.y_start"] = x_lin
    return out


def _stack_metrics(preset: str, window: EventWindow) -> Callable:
    def metrics(run, system, result, again):
        import numpy as np

        lin = again(_linear_overrides(system))
        y = np.asarray(result.get("output.y"))
        y_lin = np.asarray(lin.get("output.y"))
        y0 = np.interp(result.time, lin.time, y_lin)
        # the same loop with hysteresis off, measured in the primary window as the run is
        off = window_metrics(np.asarray(lin.time), y_lin, window)
        return {"settling_time_hysteresis_off": off.get("settling_time"),
                "overshoot_hysteresis_off": off.get("overshoot"),
                "hysteresis_error_rms": float(np.sqrt(np.mean((y - y0) ** 2))),
                "hysteresis_error_max": float(np.max(np.abs(y - y0))),
                "bias_V": bias_voltage(preset),
                **limit_metrics(system, result, preset)}
    return metrics


def on_stack(base: Scenario, label: str = "realistic") -> Scenario:
    """``base`` (fig11, fig13, fig17) on the stack preset :data:`STACKS` ``[label]``, driven
    around the middle of its voltage range (:func:`biased`): the same runs, windows and paper
    numbers; fig13's 10 % variation applied to the preset's parameters."""
    preset = STACKS[label]
    u0 = bias_voltage(preset)
    lo, hi = voltage_range(preset)

    def wrap(run: Run) -> Run:
        def make() -> System:
            s = run.build()
            p = load(preset)
            if base.id == "fig13":
                for k, factor in PLANT_VARIATION.items():
                    p[k] *= factor
            return biased(s.with_parameters({f"plant.{k}": v for k, v in p.items()}), u0, preset)
        return Run(run.name, make, run.note)

    def summary(p, m, ref) -> Tuple[str, str, str]:
        paper, ours, _ = (base.summary or _settling_summary)(p, m, ref)
        off = m.get("settling_time_hysteresis_off")
        ours += (f" (hysteresis off: {fmt(off, '{:.2f} s', 'not settled')}); hysteresis error "
                 f"RMS {fmt((m.get('hysteresis_error_rms') or 0) / UNIT, '{:.4f}')} um, at a "
                 f"limit {fmt(100 * (m.get('time_at_limit_fraction') or 0), '{:.1f}')} %")
        return paper, ours, "- (no linear reference: the controller is limited)"

    law = {REALISTIC: "the steady Dahl law (hysteresis_law = 1) fitted to a Bouc-Wen stack",
           "bouc_wen_stack": "the Bouc-Wen stack itself (hysteresis_law = 2)"}[preset]
    # reproduce_step stays the base's (20 ms, refined-step): checked against 5 ms on the
    # stacks, settling within 0.2 s and the hysteresis error within 0.2 % (docs/hysteresis.md 7)
    return dataclasses.replace(
        base, id=f"{base.id}-{label}", title=f"{base.title}, on the {label} stack around {u0:g} V",
        runs=[wrap(r) for r in base.runs], run_metrics=_stack_metrics(preset, base.window(base.primary)),
        in_reproduce=label in IN_REPRODUCE, summary=summary,
        explain=_stack_explain(base, label),
        analysis=None,
        choices=[c for c in base.choices if c is not HYSTERESIS_CHOICE] + [Choice(
            "actuator", f"the {preset} preset (orchestration/paper/presets/{preset}.json): {law}"
            + (", with the 10 % variation of fig13 applied to it" if base.id == "fig13" else ""),
            "Issues 14 and 23: the paper's controllers on a 30 um stack with a 12 % loop; the "
            "controllers keep the paper's model (eq. 9)."), Choice(
            "operating point", f"plant.u = {u0:g} V + controller.u (a constant SignalSource "
            "'bias' and a Sum 'drive'); the plant starts at rest at its rest position x_op under "
            f"{u0:g} V (plant.x0; law 2 on the virgin branch, its voltage memory starting at "
            "0 V) and the measured output is zeroed there (disturbance.offset = -x_op: "
            "y = x - x_op + d; a measurement delay's line starts holding x_op, "
            "delay.y_start); the paper's r and d unchanged",
            "The paper's loops regulate around x = 0 with disturbances of both signs' effect, "
            f"but a stack only pushes one way ({lo:g}-{hi:g} V): at 0 V the M-IMC of fig11 sat "
            "at its lower limit for 59.98 of 60 s.  A piezo stage is operated around the middle "
            "of its stroke, with the sensor zeroed there; the bias gives the controller "
            f"+-{0.5 * (hi - lo):g} V of authority both ways.  The controllers are linear, so "
            "with hysteresis off the loop is the paper's loop shifted by (u0, x_op) exactly: "
            "the paper's numbers stay the comparison, and what differs is the hysteresis.  A "
            "reference offset instead (r = x_op + r_paper from x = 0) would start every run "
            "with a 15-17 um step at the limit, on top of fig13's and fig17's step at t = 0."),
            Choice("voltage range", f"the controller's output limited to {lo - u0:g} ... "
                   f"{hi - u0:g} V around the bias (u_min, u_max, with anti-windup), so that the "
                   f"plant receives {lo:g}-{hi:g} V (_meta.voltage_range)",
                   "Issue 23: no stack takes voltage outside its range; metrics.json reports "
                   "the time spent at a limit and the voltage the plant received."),
            Choice("metric", "hysteresis_error_rms (max): RMS (largest) over the run of y minus "
                   "y of the same loop with hysteresis off (plant.hysteresis = false, at rest "
                   "at its own T u0/K)", "The part of the response that hysteresis causes, "
                   "apart from the loop's own transient; the settling times stay comparable "
                   "with the paper's.")])


def _settling_summary(p, m, ref) -> Tuple[str, str, str]:
    """The report's default summary cells (settling time and overshoot), for the copies."""
    bits = [f"settles {p['settling_time']} s"] if "settling_time" in p else []
    if "overshoot" in p:
        bits.append(f"OS {p['overshoot']} %")
    return (", ".join(bits) or "-",
            ("not settled" if m.get("settling_time") is None
             else f"settles {m['settling_time']:.2f} s") +
            f", OS {fmt(m.get('overshoot'), '{:.1f}')} %", "-")


def _stack_explain(base: Scenario, label: str) -> Callable:
    def explain(m, facts) -> List[str]:
        rows = [(rn, mm) for rn, mm in m.items() if mm.get("hysteresis_error_rms") is not None]
        L = [f"- The paper's loop around a {bias_voltage(STACKS[label]):g} V bias on the "
             f"{label} stack (see the choices): with hysteresis off it is the paper's loop "
             "with the preset's linear part (its T/K differs from eq. 31's: the settling times "
             "move by that too), so the hysteresis is the difference of the two columns."]
        if not rows:
            return L
        L += [f"- Window '{base.primary}' (settling [s], overshoot [%]) and the hysteresis "
              "error over the whole run:", "",
             "| run | paper | hysteresis off: settling, OS | settling | OS | "
             "hysteresis error RMS [um] | max [um] | time at a limit [%] | plant u [V] |",
             "|---|---|---|---|---|---|---|---|---|"]
        for rn, mm in rows:
            p = base.paper_numbers.get(rn, {})
            L.append(f"| {rn} | {p.get('settling_time', p.get('final_value_um', '-'))} | "
                     f"{fmt(mm.get('settling_time_hysteresis_off'), '{:.2f}', 'not settled')}, "
                     f"{fmt(mm.get('overshoot_hysteresis_off'), '{:.1f}')} | "
                     f"{fmt(mm.get('settling_time'), '{:.2f}', 'not settled')} | "
                     f"{fmt(mm.get('overshoot'), '{:.1f}')} | "
                     f"{mm['hysteresis_error_rms'] / UNIT:.4f} | "
                     f"{mm['hysteresis_error_max'] / UNIT:.4f} | "
                     f"{100 * (mm.get('time_at_limit_fraction') or 0):.2f} | "
                     f"{fmt(mm.get('plant_u_min_V'), '{:.1f}')} ... "
                     f"{fmt(mm.get('plant_u_max_V'), '{:.1f}')} |")
        L.append("")
        worst = max(rows, key=lambda r: r[1]["hysteresis_error_rms"])
        best = min(rows, key=lambda r: r[1]["hysteresis_error_rms"])
        L.append(f"- Suffers most from the hysteresis: {worst[0]} (RMS "
                 f"{worst[1]['hysteresis_error_rms'] / UNIT:.4f} um, "
                 f"{worst[1]['hysteresis_error_rms'] / best[1]['hysteresis_error_rms']:.2g} "
                 f"times {best[0]}'s, the least).  The hysteresis error is the difference with "
                 "the same loop with hysteresis off; settling times compare with the paper's "
                 "directly (the bias only shifts the operating point).")
        return L
    return explain


def _hysteresis_summary(p, m, ref) -> Tuple[str, str, str]:
    return ("(no loop shown)", f"width {fmt(m.get('hysteresis_width'), '{:.4f}')}, phase lag "
            f"{fmt(m.get('phase_lag_width'), '{:.4f}')}", "-")


def _hysteresis_explain(m, facts) -> List[str]:
    rows = [(rn, mm) for rn, mm in m.items() if mm.get("hysteresis_width") is not None]
    L = ["", "| run | loop width (opening at equal u) | with hysteresis off (phase lag) | "
         "closure (x end - start, last period) | x peak to peak [um] |", "|---|---|---|---|---|"]
    for rn, mm in rows:
        L.append(f"| {rn} | {mm['hysteresis_opening_signed']:+.2%} | "
                 f"{mm['phase_lag_width']:.2%} | {fmt(mm.get('closure'), '{:.1e}')} | "
                 f"{mm['x_peak_to_peak'] / UNIT:.2f} |")
    L.append("")
    L.append("- Widths relative to the last period's peak to peak, positive counter-clockwise "
             "(x falling above x rising, as a stack's loop turns).  The phase-lag loop of the "
             "linear part grows tenfold per decade of f; a hysteresis loop does not (rate "
             "independent), so the 0.1 Hz width is hysteresis alone.")
    L.append("- paper: eq. 22-25 as printed (hysteresis_law = 0) with the paper's parameters: "
             "the loop is the linear part's phase lag; the Dahl force is invisible.  Eq. 25 as "
             "printed has one fixed point (u_p/a2, 0) for both directions, which the state "
             "approaches over every period: with any parameters it has no steady loop (it "
             "fades, or with small a2 x ratchets, a creep, not a loop; docs/hysteresis.md 2).")
    L.append("- realistic: the steady Dahl law (hysteresis_law = 1) fitted to the Bouc-Wen "
             "stack; bouc-wen: that stack itself (hysteresis_law = 2).  Both loops close "
             "(closure) and open 12-13 % at 0.1 and 1 Hz; the x(u) and F_h(x) loops are in the "
             "plot (docs/hysteresis.md 5 and 6).")
    return L


def scenarios(base: Mapping[str, Scenario]) -> List[Scenario]:
    """The hysteresis scenario and the realistic-actuator copies of fig11, fig13 and fig17
    (new Scenario objects: ``base`` is read, not changed)."""
    hysteresis = dataclasses.replace(_hysteresis(), summary=_hysteresis_summary,
                                     explain=_hysteresis_explain)
    return [hysteresis] + [on_stack(base[i], label) for label in STACKS
                           for i in ("fig11", "fig13", "fig17")]
