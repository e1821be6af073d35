"""Lay out the results of the paper's scenarios: plots and ``report.md``.

* :func:`plot_scenario` draws one PNG per scenario in the manner of the paper's figures (the
  hysteresis loops x(u) for a scenario whose ``plot`` is ``"loops"``);
* :func:`write_report` writes ``report.md``: the paper's numbers and ours side by side, each
  scenario's choices and its explanation of the differences (the scenario's own ``summary`` and
  ``explain``, :mod:`orchestration.paper.scenarios`), the facts of the analyses.

Running and measuring is :mod:`orchestration.tools.runner`'s; this module only reads its
:class:`~orchestration.tools.runner.RunResult` objects.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, List, Mapping, Optional, Tuple, Union

import numpy as np

from orchestration.paper.metrics import fmt as _f
from orchestration.tools.runner import OUTPUT, agrees_with_reference
from orchestration.paper.scenarios import UNIT, Scenario, get
from orchestration.engine.master import read_csv
from orchestration.paper.scenarios import readings as RD
from orchestration.paper import readings_table
from orchestration.engine.master import package_versions
from orchestration.util.output import atomic_path, atomic_write_text

__all__ = ["plot_scenario", "plot_loops", "write_report"]


def plot_loops(scn: Scenario, runs: Mapping[str, Any], out_dir: Union[str, Path]) -> Path:
    """The hysteresis loops: x against u for every run (the last second of each).

    Parameters
    ----------
    scn : Scenario
    runs : mapping
        Run name -> :class:`~orchestration.tools.runner.RunResult` (its ``csv`` is read).
    out_dir : path
        Where ``<scenario>.png`` is written.

    Returns
    -------
    pathlib.Path
        The PNG.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 5), dpi=110)
    for run, info in runs.items():
        d = read_csv(info.csv)
        last = d["time"] >= d["time"][-1] - 1.0
        ax.plot(d["reference.y"][last], d["plant.x"][last] / UNIT, lw=1.2, label=run)
    ax.set_xlabel("voltage u [V]")
    ax.set_ylabel("displacement x [um]")
    ax.set_title(f"{scn.id}: {scn.title}", fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = Path(out_dir) / f"{scn.id}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


# ====================================================================== plots
def plot_scenario(scn: Scenario, runs: Mapping[str, Any], out_dir: Union[str, Path],
                  data: Optional[Mapping[str, Tuple[np.ndarray, np.ndarray]]] = None) -> Path:
    """One PNG: every run's measured output on one axis (um), the disturbance marked.

    Parameters
    ----------
    scn : Scenario
    runs : mapping
        Run name -> :class:`~orchestration.tools.runner.RunResult` (its ``metrics``, and its ``csv``
        unless ``data`` has the run).
    out_dir : path
        Where ``<scenario>.png`` is written.
    data : mapping, optional
        Run name -> ``(t, y)`` to plot instead of the CSV's.

    Returns
    -------
    pathlib.Path
        The PNG.
    """
    if scn.plot_fn is not None and data is None:  # a scenario's own plot (issue 14)
        return scn.plot_fn(scn, runs, out_dir)
    if scn.plot == "loops" and data is None:
        return plot_loops(scn, runs, out_dir)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    out_dir = Path(out_dir)
    if scn.spectrum_panel:  # the difference is in the spectrum, not in the time plot
        fig, (ax, ax_s) = plt.subplots(1, 2, figsize=(12, 4.5), dpi=110,
                                       gridspec_kw={"width_ratios": [3, 2]})
    else:
        fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
        ax_s = None
    styles = ["-", "--", "-.", ":"]
    scale, unit = scn.time_unit
    dist = None
    for k, (run, info) in enumerate(runs.items()):
        if data is not None and run in data:
            t, y = data[run]
        else:
            d = read_csv(info.csv)
            t, y = d["time"], d[OUTPUT]
            if "disturbance.y" in d.dtype.names and dist is None:
                dist = (t, d["disturbance.y"])
        m = info.metrics
        label = run
        if m.get("settling_time") is not None:
            label += f" (settles {m['settling_time']:.3g} s)"
        if m.get("stable") is False:
            label += " (unstable)"
        elif m.get("stable") is None and "stable" in m:
            label += " (undecided)"
        if RD.is_reading(scn.id, run):  # the other readings: thin, so the main runs stay clear
            ax.plot(t / scale, y / UNIT, styles[k % 4], lw=0.9, alpha=0.85,
                    label=label + " [reading]")
        else:
            ax.plot(t / scale, y / UNIT, styles[k % 4], lw=1.4, label=label)
    if dist is not None and np.any(dist[1] != 0):
        ax.plot(dist[0], dist[1] / UNIT, color="0.6", lw=0.8, label="disturbance d", zorder=0)
    for te in scn.events:
        ax.axvline(te / scale, color="0.8", lw=0.6, ls=":")
    ax.set_xlabel(f"time [{unit}]")
    ax.set_ylabel(scn.ylabel)
    ax.set_title(f"{scn.id}: {scn.title}", fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, loc="best")
    if ax_s is not None:
        _plot_attenuation(ax_s, runs)
    fig.tight_layout()
    path = out_dir / f"{scn.id}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def _plot_attenuation(ax, runs: Mapping[str, Any]) -> None:
    """fig12's difference where it is: |Y/D| from Welch spectra of the recorded output and
    disturbance (scipy.signal.welch), beside the sensitivities |S(j omega)| of eq. 6 (M-IMC,
    alpha s/(alpha s + 1)) and of Fig. 1 with n = 2 (1 - 1/(alpha s + 1)^2)."""
    from scipy.signal import welch

    alpha = 2.0
    for run, info in runs.items():
        if not getattr(info, "csv", None):
            continue
        d = read_csv(info.csv)
        t = d["time"]
        if len(t) < 8:  # a run the guard stopped at once has no spectrum to speak of
            ax.plot([], [], " ", label=f"{run}: {len(t)} sample(s), no spectrum")
            continue
        fs = 1.0 / float(np.median(np.diff(t)))
        nper = min(len(t), int(round(20.0 * fs)))  # 20 s segments: 0.05 Hz resolution
        f, pyy = welch(d[OUTPUT], fs=fs, nperseg=nper)
        _, pdd = welch(d["disturbance.y"], fs=fs, nperseg=nper)
        keep = (f > 0) & (f <= 2.0) & (pdd > 0)
        ax.loglog(f[keep], np.sqrt(pyy[keep] / pdd[keep]), lw=1.2, label=f"{run} |Y/D| (Welch)")
    f = np.logspace(-2, np.log10(2.0), 200)
    s = 2j * np.pi * f
    ax.loglog(f, np.abs(alpha * s / (alpha * s + 1)), "k--", lw=0.8, label="|S| M-IMC (eq. 6)")
    ax.loglog(f, np.abs(1 - 1 / (alpha * s + 1) ** 2), "k:", lw=0.8, label="|S| IMC, n = 2")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("attenuation |Y/D|")
    ax.set_title("attenuation of the noise (lower is better)", fontsize=10)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7, loc="lower right")


# ====================================================================== report
def _times_text(scn: Scenario, runs: Mapping[str, Any]) -> str:
    """The stop time(s), communication step(s) and coupling of a scenario's runs."""
    stops = {rn: scn.stop_of(rn) for rn in runs}
    used = {rn: info.metrics.get("step") for rn, info in runs.items()}
    own = {rn: scn.step_of(rn) for rn in runs}
    if len(set(stops.values())) > 1 or len(set(own.values())) > 1 or \
            len(set(used.values())) > 1:  # runs of their own
        per = "; ".join(f"{rn} {stops[rn]:g} s at {used[rn] or own[rn]:g} s" for rn in runs)
        text = f"Stop times and communication steps: {per}"
    else:
        steps = sorted(set(used.values()) - {None})
        step_text = ", ".join(f"{h:g} s" for h in steps) or f"{scn.step:g} s"
        if steps and steps != [scn.step]:
            step_text += f" (the scenario's own step is {scn.step:g} s)"
        text = f"Stop time {scn.stop_time:g} s, communication step {step_text}"
    if scn.coupling:
        text += f", coupling {scn.coupling} unless another is chosen"
    return text + f", metric window of the summary: '{scn.primary}'."


def _summary(p: Mapping[str, Any], m: Mapping[str, Any],
             ref: Mapping[str, Any]) -> Tuple[str, str, str]:
    """The summary cells of a run whose scenario has no ``summary`` of its own: the paper's
    settling time, overshoot and stability, and ours."""
    bits = []
    if "settling_time" in p:
        bits.append(f"settles {p['settling_time']} s")
    if "overshoot" in p:
        bits.append(f"OS {p['overshoot']} %")
    if "stable" in p:
        bits.append("stable" if p["stable"] else "unstable")
    return (", ".join(bits) or "-",
            f"settles {_f(m.get('settling_time'), '{:.2f}', 'not settled')} s, OS "
            f"{_f(m.get('overshoot'), '{:.1f}')} %",
            f"settles {_f(ref.get('settling_time'), '{:.2f}', 'not settled')} s, OS "
            f"{_f(ref.get('overshoot'), '{:.1f}')} %")


def write_report(out_dir: Union[str, Path], results: Mapping[str, Mapping[str, Any]],
                 facts: Mapping[str, Any], timing: Mapping[str, Any]) -> Path:
    """``report.md``: the paper's numbers and ours side by side, the choices, the differences.

    Parameters
    ----------
    out_dir : path
        Where ``report.md`` is written (beside the PNGs and CSVs it links).
    results : mapping
        Scenario id -> run name -> :class:`~orchestration.tools.runner.RunResult`, in report order.
    facts : mapping
        :func:`orchestration.tools.runner.analysis` of these scenarios.
    timing : mapping
        ``total_wall_s``, ``simulation_wall_s``, ``workers``, ``cpus``.

    Returns
    -------
    pathlib.Path
        The report.
    """

    out_dir = Path(out_dir)
    L: List[str] = ["# pza-cosim: reproduction of the paper's section 5", ""]
    L.append("Paper: *Model-based control for second-order piezo actuator system with hysteresis "
             "in time-delay environment* (section 5, Fig. 7, 11-17).  Every number below is "
             "from this run's co-simulation (FMUs on fmpy, Gauss-Seidel unless stated) and from "
             "an independent monolithic reference of the same diagram (linear, hysteresis off, "
             "exact delays; `orchestration/paper/references.py`).  Settling time: absolute time after "
             f"which the output stays within {timing.get('band', 0.02) * 100:g} % of the event "
             "size around the value the loop converges to: the set point for the loops with "
             "integral action (tracking and disturbance windows alike), the analytic steady "
             "state of the monolithic reference for the open loop (fig7) and for the fig13 "
             "reading IMC-model-varied; never the window's last sample.  Overshoot is "
             "measured from the same value.  'not settled' when the output has not stayed "
             "in the band for the last 5 % of the window before its (or the run's) last "
             "sample, or the loop is unstable (`orchestration/paper/metrics.py`; `--band`)"
             + (".  The reference facts of the explanations (delay margins, alternative "
                "designs) keep the paper's 2 %." if timing.get("band", 0.02) != 0.02 else "."))
    L.append("")
    L.append(f"Wall time of `pza-cosim reproduce`: {timing['total_wall_s']:.1f} s "
             f"(co-simulations {timing['simulation_wall_s']:.1f} s on {timing['workers']} "
             f"worker processes, {timing['cpus']} CPUs).")
    L.append("")
    L.append("Versions: " + ", ".join(f"{k} {v}" for k, v in package_versions().items()))
    L.append("")

    L.append("## Summary")
    L.append("")
    L.append("A max abs(co-sim - ref) marked **outside** is above the 2 % settling band of its "
             "event, or its settling time differs from the reference's by more than "
             "max(1 % of the time after the event, 0.05 s).")
    L.append("")
    L.append("| scenario | run | paper | ours (co-sim) | reference | stable | "
             "max abs(co-sim - ref) [um] |")
    L.append("|---|---|---|---|---|---|---|")
    for sid, runs in results.items():
        scn = get(sid)
        for rn, info in runs.items():
            m, ref = info.metrics, info.reference_metrics
            p = scn.paper_numbers.get(rn, {})
            reading = RD.reading_of(sid, rn)
            if reading is not None:  # a reading run: the paper's numbers of the run it reads
                p = scn.paper_numbers.get(reading.of, {})
            paper, ours, refc = (scn.summary or _summary)(p, m, ref)
            if reading is not None:
                paper = f"(reading of {reading.of}) {paper}"
            flag = "" if agrees_with_reference(scn, info) is not False else " **outside**"
            L.append(f"| {sid} | {rn} | {paper} | {ours} | {refc} | {_f(m.get('stable'))} | "
                     f"{_f(ref.get('max_abs_diff_units'), '{:.2e}')}{flag} |")
    L.append("")
    L += readings_table.readings_table(readings_table.readings_rows(results))
    for sid, runs in results.items():
        scn = get(sid)
        L.append(f"## {sid}: {scn.title}")
        L.append("")
        L.append(f"Paper ({scn.paper}): {scn.paper_claim}")
        L.append("")
        L.append(f"![{sid}]({sid}.png)")
        L.append("")
        L.append(_times_text(scn, runs))
        L.append("")
        L.append("| run | window | settling [s] | overshoot [%] | IAE [um s] | final [um] | "
                 "reference settling [s] | wall [s] |")
        L.append("|---|---|---|---|---|---|---|---|")
        for rn, info in runs.items():
            m, ref = info.metrics, info.reference_metrics
            for wn, w in m["windows"].items():
                rw = (ref.get("windows") or {}).get(wn, {})
                L.append(f"| {rn} | {wn} {w['window']} | {_f(w.get('settling_time'), '{:.3f}')} | "
                         f"{_f(w.get('overshoot'), '{:.2f}')} | "
                         f"{_f((w.get('iae') or 0) / UNIT, '{:.4f}')} | "
                         f"{_f((w.get('final_value') or 0) / UNIT, '{:.5f}')} | "
                         f"{_f(rw.get('settling_time'), '{:.3f}')} | "
                         f"{_f(m.get('wall_time_s'), '{:.1f}')} |")
        L.append("")
        L.append("Choices:")
        L.append("")
        for c in scn.choices:
            L.append(f"- **{c.key}**: {c.value}.  *Why*: {c.why}")
        L.append("")
        L.append("Differences with the paper, explained:")
        L.append("")
        if scn.explain is not None:
            L += scn.explain({rn: info.metrics for rn, info in runs.items()}, facts)
        L += readings_table.readings_explain(sid, runs)
        L.append("")
        L.append("Provenance: " + ", ".join(
            f"`{Path(info.csv).with_suffix('.json').name}`" for info in runs.values()
            if info.csv) + " (FMU names, GUIDs, SHA-256, parameters, step, algorithm, "
            "seeds, package versions).")
        L.append("")
    L.append("## Co-simulation notes (found while reproducing; see tests/test_scenarios.py)")
    L.append("")
    L.append("- Gauss-Seidel and the TransportDelay: in the plain feedthrough order the delay "
             "steps after the plant and stores the plant's value at t + h as its sample at t: "
             "the delay is one communication step short, which at 10 ms moves settling times "
             "by up to 0.25 s.  The master's Gauss-Seidel therefore steps in the exact-delay "
             "order (every TransportDelay before the instance that feeds it, the sources last): "
             "no delay is shortened and no edge comes early, as under Jacobi.")
    L.append("- Zero-order hold of derivative kicks: at a set-point or disturbance edge a "
             "controller with a derivative filter Tf outputs Kd/Tf times the jump; the "
             "continuous kick lasts ~Tf, the plant holds it for a whole step h.  For the M-IMC "
             "of eq. 8 (Tf = 0.1 ms) at h = 1 ms this is a transient error of a few 1e-3 of "
             "the step in the first milliseconds, growing with h; for the eq. 19 M-IMC with its "
             "second-derivative term it wrecks the run, hence Tf = 10 ms there (see the "
             "choices).  The jagged eq. 19 curves of fig15-17 are real: the controller's "
             "first- and second-derivative terms answer every edge and, a plant delay later, "
             "its echo in the measured output (the plant follows the voltage within ms).  "
             "Held over a 10 ms step such a kick is an error of about 0.1 um; the main job "
             "(steps of 10 or 20 ms) therefore takes 2.5 ms substeps for 30 ms after every "
             "edge and echo "
             "(`refined-step`), which keeps every closed-loop run within its 2 % band of the "
             "reference.")
    L.append("- Hysteresis: the scenario runs have the Dahl force on, the references are linear; "
             "the difference, together with the co-simulation's coupling error, is the "
             "summary's last column (max abs(co-sim - ref)).  Said plainly: with the paper's "
             "parameters (eq. 26-28) its hysteresis has no visible effect on any figure; the "
             "Dahl force is 8.2e-4 of the spring force at fig7's 21 um and ~4e-5 at the 1 um "
             "of the closed loops.  Eq. 25 as printed has no steady loop with any parameters "
             "(its state contracts to one fixed point: a loop fades, or x ratchets).  "
             "Hysteresis that matters is in the scenarios beyond the paper: 'hysteresis' (x(u) "
             "and F_h(x) of two 30 um stack presets with a steady 12 % loop), 'compensation', "
             "and the paper's loops on a stack driven around 50 V (fig11-bouc-wen, "
             "fig13-bouc-wen, fig17-bouc-wen; docs/hysteresis.md).")
    L.append("")
    L.append("## Delay margins from the references (exact delay, frequency response)")
    L.append("")
    L.append("| loop | delay [s] | crossover [rad/s] | phase margin [deg] | largest stable delay [s] |")
    L.append("|---|---|---|---|---|")
    for name, d in facts.get("delay_margins", {}).items():
        L.append(f"| {name} | {_f(d.get('delay'))} | {_f(d.get('crossover'), '{:.4f}')} | "
                 f"{_f(d.get('phase_margin_deg'), '{:.2f}')} | {_f(d.get('critical_delay'), '{:.3f}')} |")
    L.append("")

    path = atomic_write_text(out_dir / "report.md", "\n".join(L) + "\n")
    return path
