"""Lay out the results of the paper's scenarios: plots and ``report.md``.

* :func:`plot_scenario` draws one PNG per scenario in the manner of the paper's figures (the
  hysteresis loops x(u) for a scenario whose ``plot`` is ``"loops"``);
* :func:`write_report` writes ``report.md``: the paper's numbers and ours side by side, each
  scenario's choices and its explanation of the differences (the scenario's own ``summary`` and
  ``explain``, :mod:`orchestration.scenarios`), the facts of the analyses.

Running and measuring is :mod:`orchestration.runner`'s; this module only reads its
:class:`~orchestration.runner.RunResult` objects.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, List, Mapping, Optional, Tuple, Union

import numpy as np

from orchestration.metrics import fmt as _f
from orchestration.runner import OUTPUT
from orchestration.scenarios import UNIT, Scenario, get

__all__ = ["plot_scenario", "plot_loops", "write_report"]


def plot_loops(scn: Scenario, runs: Mapping[str, Any], out_dir: Union[str, Path]) -> Path:
    """The hysteresis loops: x against u for every run (the last second of each).

    Parameters
    ----------
    scn : Scenario
    runs : mapping
        Run name -> :class:`~orchestration.runner.RunResult` (its ``csv`` is read).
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
    from orchestration.master import read_csv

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
    fig.savefig(path)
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
        Run name -> :class:`~orchestration.runner.RunResult` (its ``metrics``, and its ``csv``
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
    from orchestration.master import read_csv

    out_dir = Path(out_dir)
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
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
        if not m.get("stable", True):
            label += " (unstable)"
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
    fig.tight_layout()
    path = out_dir / f"{scn.id}.png"
    fig.savefig(path)
    plt.close(fig)
    return path


# ====================================================================== report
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
        Scenario id -> run name -> :class:`~orchestration.runner.RunResult`, in report order.
    facts : mapping
        :func:`orchestration.runner.analysis` of these scenarios.
    timing : mapping
        ``total_wall_s``, ``simulation_wall_s``, ``workers``, ``cpus``.

    Returns
    -------
    pathlib.Path
        The report.
    """
    from orchestration.master import package_versions

    out_dir = Path(out_dir)
    L: List[str] = ["# pza-cosim: reproduction of the paper's section 5", ""]
    L.append("Paper: *Model-based control for second-order piezo actuator system with hysteresis "
             "in time-delay environment* (section 5, Fig. 7, 11-17).  Every number below is "
             "from this run's co-simulation (FMUs on fmpy, Gauss-Seidel unless stated) and from "
             "an independent monolithic reference of the same diagram (linear, hysteresis off, "
             "exact delays; `orchestration/references.py`).  Settling time: absolute time after "
             "which the output stays within 2 % of the event size around its final value "
             "(`orchestration/metrics.py`).")
    L.append("")
    L.append(f"Wall time of `pza-cosim reproduce`: {timing['total_wall_s']:.1f} s "
             f"(co-simulations {timing['simulation_wall_s']:.1f} s on {timing['workers']} "
             f"worker processes, {timing['cpus']} CPUs).")
    L.append("")
    L.append("Versions: " + ", ".join(f"{k} {v}" for k, v in package_versions().items()))
    L.append("")
    L.append("## Summary")
    L.append("")
    L.append("| scenario | run | paper | ours (co-sim) | reference | stable | max |co-sim - ref| [um] |")
    L.append("|---|---|---|---|---|---|---|")
    for sid, runs in results.items():
        scn = get(sid)
        for rn, info in runs.items():
            m, ref = info.metrics, info.reference_metrics
            p = scn.paper_numbers.get(rn, {})
            paper, ours, refc = (scn.summary or _summary)(p, m, ref)
            L.append(f"| {sid} | {rn} | {paper} | {ours} | {refc} | {_f(m.get('stable'))} | "
                     f"{_f(ref.get('max_abs_diff_units'), '{:.2e}')} |")
    L.append("")
    for sid, runs in results.items():
        scn = get(sid)
        L.append(f"## {sid}: {scn.title}")
        L.append("")
        L.append(f"Paper ({scn.paper}): {scn.paper_claim}")
        L.append("")
        L.append(f"![{sid}]({sid}.png)")
        L.append("")
        used = sorted({info.metrics.get("step") for info in runs.values()} - {None})
        step_text = ", ".join(f"{h:g} s" for h in used) or f"{scn.step:g} s"
        if used and used != [scn.step]:
            step_text += f" (the scenario's own step is {scn.step:g} s)"
        L.append(f"Stop time {scn.stop_time:g} s, communication step {step_text}, metric "
                 f"window of the summary: '{scn.primary}'.")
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
        L.append("")
        L.append("Provenance: " + ", ".join(
            f"`{Path(info.csv).with_suffix('.json').name}`" for info in runs.values()
            if info.csv) + " (FMU names, GUIDs, SHA-256, parameters, step, algorithm, "
            "seeds, package versions).")
        L.append("")
    L.append("## Co-simulation notes (found while reproducing; see tests/test_scenarios.py)")
    L.append("")
    L.append("- Gauss-Seidel and the TransportDelay: the master hands the delay its input at "
             "t + h (the plant has already stepped) before the delay steps from t, and the "
             "delay stores it as its sample at t, so under Gauss-Seidel the delay is one "
             "communication step short (exact under Jacobi).  An O(h) error: one step h on delays "
             "of 1.5-5 s, invisible in the settling times, visible as the largest pointwise "
             "difference to the reference right after a delayed edge.")
    L.append("- Zero-order hold of derivative kicks: at a set-point or disturbance edge a "
             "controller with a derivative filter Tf outputs Kd/Tf times the jump; the "
             "continuous kick lasts ~Tf, the plant holds it for a whole step h.  For the M-IMC "
             "of eq. 8 (Tf = 0.1 ms) at h = 1 ms this is a transient error of a few 1e-3 of "
             "the step in the first milliseconds, growing with h; for the eq. 19 M-IMC with its "
             "second-derivative term it wrecks the run, hence Tf = 10 ms there (see the "
             "choices).")
    L.append("- Hysteresis: the scenario runs have the Dahl force on, the references are linear; "
             "the difference, together with the co-simulation's coupling error, is the "
             "summary's last column (max |co-sim - ref|).")
    L.append("")
    L.append("## Delay margins from the references (exact delay, frequency response)")
    L.append("")
    L.append("| loop | delay [s] | crossover [rad/s] | phase margin [deg] | largest stable delay [s] |")
    L.append("|---|---|---|---|---|")
    for name, d in facts.get("delay_margins", {}).items():
        L.append(f"| {name} | {_f(d.get('delay'))} | {_f(d.get('crossover'), '{:.4f}')} | "
                 f"{_f(d.get('phase_margin_deg'), '{:.2f}')} | {_f(d.get('critical_delay'), '{:.3f}')} |")
    L.append("")
    path = out_dir / "report.md"
    path.write_text("\n".join(L) + "\n", encoding="utf-8")
    return path
