"""Run the paper's scenarios, measure them, compare them with the paper and the references.

* :func:`run_scenario` co-simulates one run of a scenario (CSV ``<scenario>_<run>.csv`` with
  its provenance ``<scenario>_<run>.json`` beside it), measures it (:mod:`orchestration.metrics`)
  and compares it with its monolithic reference (:mod:`orchestration.references`);
* :func:`plot_scenario` draws one PNG per scenario in the manner of the paper's figures;
* :func:`reproduce` does every run of every scenario (spread over worker processes: pythonfmu
  FMUs share one interpreter lock per process) and writes ``metrics.json`` and ``report.md``.
"""
from __future__ import annotations

import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from orchestration import metrics as M
from orchestration import references as R
from orchestration.scenarios import SCENARIOS, UNIT, Scenario, get

__all__ = ["run_scenario", "measure", "plot_scenario", "reproduce", "write_report",
           "analysis", "OUTPUT"]

#: the variable the paper plots and the metrics are measured on
OUTPUT = "output.y"


def _clean(obj):
    """JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


# ====================================================================== measuring
def _peaks(t: np.ndarray, y: np.ndarray) -> List[Tuple[float, float]]:
    i = np.where((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]))[0] + 1
    return [(float(t[k]), float(y[k])) for k in i]


def _loop_metrics(t: np.ndarray, x: np.ndarray) -> Dict[str, Any]:
    """Peak-to-peak displacement over the last second (a whole number of periods of the 1 and
    10 Hz sines): how far the actuator travels."""
    last = t >= t[-1] - 1.0
    return {"x_peak_to_peak": float(np.ptp(x[last])) if np.any(last) else None}


def plot_loops(scn: Scenario, runs: Mapping[str, Dict[str, Any]], out_dir: Union[str, Path]) -> Path:
    """The hysteresis loops: x against u for every run (the last second of each)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from orchestration.master import read_csv

    fig, ax = plt.subplots(figsize=(6.5, 5), dpi=110)
    for run, info in runs.items():
        d = read_csv(info["csv"])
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


def measure(scn: Scenario, t: np.ndarray, y: np.ndarray, verdict: str = "ok") -> Dict[str, Any]:
    """The metrics of one run: every window, the primary window's at the top level."""
    windows = {w.name: M.window_metrics(t, y, w) for w in scn.windows}
    prim = windows[scn.primary]
    target_end = scn.windows[-1].target
    scale = max([abs(w.size) for w in scn.windows if w.size] + [UNIT])
    stab = M.is_stable(t, y, verdict=verdict, t_from=scn.quiet_from, target=target_end,
                       scale=scale, growth_test=scn.growth_test)
    out: Dict[str, Any] = {
        "settling_time": prim.get("settling_time"),
        "overshoot": prim.get("overshoot"),
        "stable": bool(stab["stable"]),
        "iae": prim.get("iae"),
        "final_value": prim.get("final_value"),
        "verdict": verdict,
        "stability": stab,
        "windows": windows,
    }
    if prim.get("kind") == "noise":
        out["rms"] = prim.get("rms")
    if scn.id == "sine":
        out.update(_loop_metrics(t, y))
    if scn.id == "fig7":
        pk = _peaks(t, y)
        out["peaks"] = pk[:3]
        if len(pk) >= 2:
            out["peak_period"] = pk[1][0] - pk[0][0]
    if verdict == "unstable":
        out.update(settling_time=None, overshoot=None)
    return out


# ====================================================================== one run
def _reference_step(system, scn: Scenario, h_run: Optional[float] = None) -> float:
    """1 ms (or the scenario's step if finer); the run's own step for a diagram without a
    delay, whose reference is then exact on the run's grid already (exact discretization,
    sources' edges on the grid) and needs no finer one."""
    h = min(scn.step, 1e-3)
    if h_run is not None and h_run > h:
        try:
            if not R.system_lti(system).delays:
                return float(h_run)
        except (ValueError, NotImplementedError):
            pass
    return h


def _reference_for(system, scn: Scenario, stop: float, h_run: Optional[float] = None):
    h = _reference_step(system, scn, h_run)
    try:
        return R.reference(system, stop, h)
    except (ValueError, NotImplementedError) as exc:  # a diagram the reference cannot do
        return exc


def run_scenario(scenario: Union[str, Scenario], run: str, out_dir: Union[str, Path, None] = None,
                 *, step: Optional[float] = None, stop: Optional[float] = None,
                 overrides: Optional[Mapping[str, object]] = None,
                 algorithm: str = "gauss-seidel", fmu_dir=None, progress=False,
                 with_reference: bool = True, factory=None,
                 extrapolation: Optional[str] = None,
                 input_rates: bool = False) -> Dict[str, Any]:
    """Co-simulate one run; return its metrics, reference comparison and provenance."""
    from orchestration.master import DEFAULT_FMU_DIR, simulate

    scn = get(scenario) if isinstance(scenario, str) else scenario
    system = scn.system(run, overrides)
    h = float(step or scn.step)
    stop = float(stop or scn.stop_time)
    csv_path = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        csv_path = out_dir / f"{scn.id}_{run}.csv"
    t0 = time.perf_counter()
    res = simulate(system, stop, h, algorithm=algorithm, fmu_dir=fmu_dir or DEFAULT_FMU_DIR,
                   csv_path=csv_path, guard={OUTPUT: scn.guard_bound}, progress=progress,
                   factory=factory, extrapolation=extrapolation, input_rates=input_rates)
    wall = time.perf_counter() - t0
    if res.verdict == "error":
        raise RuntimeError(f"{scn.id}/{run}: {res.error}")
    t = res.time
    y = res.get(OUTPUT)
    met = measure(scn, t, y, res.verdict)
    met["wall_time_s"] = wall
    met["step"] = h
    met["algorithm"] = res.provenance.get("algorithm")
    ref_info: Dict[str, Any] = {}
    if with_reference:
        t1 = time.perf_counter()
        ref = _reference_for(system, scn, stop, h)
        if isinstance(ref, Exception):
            ref_info = {"error": str(ref)}
        else:
            yr = ref[OUTPUT]
            rm = measure(scn, ref.time, yr, "ok")
            n = len(t)
            diff = np.abs(np.interp(t, ref.time, yr) - y) if n else np.array([np.nan])
            ref_info = {"max_abs_diff": float(np.max(diff)),
                        "max_abs_diff_units": float(np.max(diff) / UNIT),
                        "settling_time": rm["settling_time"], "overshoot": rm["overshoot"],
                        "stable": rm["stable"], "iae": rm["iae"],
                        "final_value": rm["final_value"], "rms": rm.get("rms"),
                        "windows": rm["windows"], "step": _reference_step(system, scn, h),
                        "wall_time_s": time.perf_counter() - t1}
            if out_dir is not None:
                np.savetxt(out_dir / f"{scn.id}_{run}_reference.csv",
                           np.column_stack([ref.time, yr]), delimiter=",",
                           header=f"time,{OUTPUT}", comments="")
    prov = dict(res.provenance)
    return _clean({"scenario": scn.id, "run": run, "metrics": met, "reference": ref_info,
                   "csv": str(csv_path) if csv_path else None, "provenance": prov,
                   "time": t.tolist() if out_dir is None else None,
                   "y": y.tolist() if out_dir is None else None})


def _task(args) -> Dict[str, Any]:
    from orchestration.master import shared_factory

    sid, run, out_dir, step, algorithm, fmu_dir = args
    # one extraction and load of each FMU per worker process, not per run
    return run_scenario(sid, run, out_dir, step=step, algorithm=algorithm, fmu_dir=fmu_dir,
                        factory=shared_factory(fmu_dir))


def _in_run_order(sid: str, runs: Mapping[str, Dict[str, Any]]) -> Dict[str, Dict[str, Any]]:
    return {rn: runs[rn] for rn in get(sid).run_names}


def _plot_task(sid: str, runs: Mapping[str, Dict[str, Any]], out_dir: str) -> str:
    return str(plot_scenario(get(sid), runs, out_dir))


# ====================================================================== plots
def plot_scenario(scn: Scenario, runs: Mapping[str, Dict[str, Any]], out_dir: Union[str, Path],
                  data: Optional[Mapping[str, Tuple[np.ndarray, np.ndarray]]] = None) -> Path:
    """One PNG: every run's measured output on one axis (um), the disturbance marked."""
    if scn.id == "sine" and data is None:
        return plot_loops(scn, runs, out_dir)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from orchestration.master import read_csv

    out_dir = Path(out_dir)
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    styles = ["-", "--", "-.", ":"]
    dist = None
    for k, (run, info) in enumerate(runs.items()):
        if data is not None and run in data:
            t, y = data[run]
        else:
            d = read_csv(info["csv"])
            t, y = d["time"], d[OUTPUT]
            if "disturbance.y" in d.dtype.names and dist is None:
                dist = (t, d["disturbance.y"])
        m = info["metrics"]
        label = run
        if m.get("settling_time") is not None:
            label += f" (settles {m['settling_time']:.3g} s)"
        if not m.get("stable", True):
            label += " (unstable)"
        scale = 1e-3 if scn.id == "fig7" else 1.0
        ax.plot(t / scale, y / UNIT, styles[k % 4], lw=1.4, label=label)
    if dist is not None and np.any(dist[1] != 0):
        ax.plot(dist[0], dist[1] / UNIT, color="0.6", lw=0.8, label="disturbance d", zorder=0)
    for te in scn.events:
        ax.axvline(te / (1e-3 if scn.id == "fig7" else 1.0), color="0.8", lw=0.6, ls=":")
    ax.set_xlabel("time [ms]" if scn.id == "fig7" else "time [s]")
    ax.set_ylabel("displacement x [um]" if scn.id == "fig7" else "measured output y [um]")
    ax.set_title(f"{scn.id}: {scn.title}", fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = out_dir / f"{scn.id}.png"
    fig.savefig(path)
    plt.close(fig)
    return path


# ====================================================================== analysis for the report
def analysis() -> Dict[str, Any]:
    """Facts from the references that explain the differences with the paper."""
    from orchestration import diagrams as dg
    from orchestration.scenarios import PID_TUNING, TF_DELAY_DESIGN

    out: Dict[str, Any] = {"delay_margins": {}, "alternatives": {}}
    plant = {"hysteresis": False}
    for name, kind, ctrl in [("IMC (n = 2)", "IMC", {}),
                             ("M-IMC, design_delay = 0", "MIMC", {}),
                             ("PID (Rivera, theta = 1.5 s)", "PID", PID_TUNING)]:
        s = dg.closed_loop(kind, controller=ctrl, delay=5.0, plant=plant)
        out["delay_margins"][name] = R.delay_margin(s)
    for d in (1.5, 2.0, 5.0):
        s = dg.closed_loop("MIMC", controller={"design_delay": d, "Tf": TF_DELAY_DESIGN},
                           delay=d, plant=plant)
        out["delay_margins"][f"M-IMC, design_delay = {d:g} s"] = R.delay_margin(s)
    for d in (1.5, 2.0, 5.0):
        s = dg.closed_loop("IMC", delay=d, plant=plant)
        out["delay_margins"][f"IMC (n = 2) at {d:g} s"] = R.delay_margin(s)

    def settle(system, stop, window):
        ref = R.reference(system, stop, 1e-3)
        return M.window_metrics(ref.time, ref[OUTPUT], window)

    alt = out["alternatives"]
    w15 = get("fig15").window("step")
    alt["fig15 MIMC design_delay = 0"] = settle(
        dg.closed_loop("MIMC", delay=2.0, reference=dg.step(UNIT), plant=plant), 40.0, w15)
    w16 = get("fig16").window("step disturbance")
    alt["fig16 MIMC design_delay = 2.5 s (+0.5 s)"] = settle(
        dg.closed_loop("MIMC", controller={"design_delay": 2.5, "Tf": TF_DELAY_DESIGN},
                       delay=2.0,
                       disturbance=dg.step(UNIT), plant=plant), 50.0, w16)
    alt["fig16 MIMC design_delay = 2 s (matched)"] = settle(
        dg.closed_loop("MIMC", controller={"design_delay": 2.0, "Tf": TF_DELAY_DESIGN},
                       delay=2.0,
                       disturbance=dg.step(UNIT), plant=plant), 50.0, w16)
    scn16 = get("fig16")
    for tf in (1e-4, 1e-3, 1e-2):
        alt[f"fig16 MIMC Tf = {tf:g} s"] = settle(
            scn16.system("MIMC", {"controller.Tf": tf, "plant.hysteresis": False}), 50.0, w16)
    w11 = get("fig11").window("disturbance onset")
    alt["fig11 PID tuned on the delay-free plant (theta = 0): = M-IMC"] = settle(
        dg.closed_loop("MIMC", disturbance=dg.pulse(UNIT, 20, 20), plant=plant), 60.0, w11)
    s = dg.closed_loop("IMC", delay=5.0, disturbance=dg.pulse(UNIT, 20, 20), plant=plant)
    ref = R.reference(s, 400.0, 1e-2)
    g = M.growth_ratio(ref.time, ref[OUTPUT], 45.0)
    out["fig14 IMC 400 s"] = {"amplitude 45-400 s quarters": g}
    return _clean(out)


# ====================================================================== reproduce
#: the communication step of ``reproduce`` for the closed loops (s of loop time constants):
#: docs/performance.md gives its error against the monolithic references next to 1 ms
#: (the scenarios' own step, kept by ``reproduce --step scenario``); fig7 (the plant alone, a
#: 10 ms period) keeps its 10 us
REPRODUCE_STEP = 0.01
#: the closed-loop scenarios that ``reproduce`` runs at :data:`REPRODUCE_STEP`
REPRODUCE_FAST = ("fig11", "fig12", "fig13", "fig14", "fig15", "fig16", "fig17")


def reproduce_step(scn: Scenario, step: Union[None, float, str] = None) -> float:
    """The step ``reproduce`` uses for ``scn``: ``step`` when a number, the scenario's own
    with ``"scenario"``, else :data:`REPRODUCE_STEP` for the closed loops
    (:data:`REPRODUCE_FAST`) and the scenario's own for the others."""
    if isinstance(step, (int, float)):
        return float(step)
    if step == "scenario" or scn.id not in REPRODUCE_FAST:
        return scn.step
    return max(scn.step, REPRODUCE_STEP)


def _expected_cost(scn: Scenario, step: Union[None, float, str] = None) -> float:
    n_runs = len(scn.runs)
    return scn.stop_time / reproduce_step(scn, step) * n_runs


def reproduce(out_dir: Union[str, Path], *, workers: int = 2, fmu_dir=None,
              scenarios: Optional[Sequence[str]] = None, step: Union[None, float, str] = None,
              algorithm: str = "gauss-seidel", progress: bool = True) -> Dict[str, Any]:
    """Every run of every scenario; ``metrics.json``, ``report.md``, PNGs and CSVs in ``out_dir``.

    ``step``: a number for every scenario, ``"scenario"`` for each scenario's own step, or
    ``None`` for :func:`reproduce_step` (:data:`REPRODUCE_STEP` for the closed loops)."""
    from orchestration.master import DEFAULT_FMU_DIR

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_dir = str(fmu_dir or DEFAULT_FMU_DIR)
    ids = list(scenarios or SCENARIOS)
    tasks = [(sid, r, str(out_dir), reproduce_step(get(sid), step), algorithm, fmu_dir)
             for sid in ids for r in get(sid).run_names]

    def cost(a) -> float:  # rough seconds: co-simulation steps and reference steps
        scn = get(a[0])
        h_ref = _reference_step(scn.system(a[1]), scn, a[3])
        return scn.stop_time * (90e-6 / a[3] + 12e-6 / h_ref)

    tasks.sort(key=lambda a: -cost(a))  # longest first: the two workers end together
    t0 = time.perf_counter()
    results: Dict[str, Dict[str, Dict[str, Any]]] = {sid: {} for sid in ids}
    bar = None
    if progress:
        try:
            from tqdm import tqdm
            bar = tqdm(total=len(tasks), desc="reproduce", unit="run")
        except ImportError:  # pragma: no cover
            bar = None
    facts = None
    if workers <= 1:
        for a in tasks:
            r = _task(a)
            results[r["scenario"]][r["run"]] = r
            if bar:
                bar.update(1)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            # the analysis (references only) runs beside the co-simulations, first
            facts_future = pool.submit(analysis)
            futures = {pool.submit(_task, a): a for a in tasks}
            plots = []
            for fut in as_completed(futures):
                r = fut.result()
                sid = r["scenario"]
                results[sid][r["run"]] = r
                if len(results[sid]) == len(get(sid).run_names):
                    # a scenario complete: its plot is drawn by a worker while the others run
                    plots.append(pool.submit(_plot_task, sid, _in_run_order(sid, results[sid]),
                                             str(out_dir)))
                if bar:
                    bar.update(1)
                    bar.set_postfix_str(f"{r['scenario']}/{r['run']}")
            facts = facts_future.result()
            for fut in plots:
                fut.result()
    if bar:
        bar.close()
    sim_wall = time.perf_counter() - t0
    # keep the declared run order
    results = {sid: _in_run_order(sid, results[sid]) for sid in ids}
    if workers <= 1:
        for sid in ids:
            plot_scenario(get(sid), results[sid], out_dir)
    if facts is None:
        facts = analysis()
    metrics = {sid: {rn: info["metrics"] for rn, info in runs.items()}
               for sid, runs in results.items()}
    for sid, runs in results.items():
        for rn, info in runs.items():
            metrics[sid][rn]["reference"] = {k: v for k, v in info["reference"].items()
                                             if k != "windows"}
    (out_dir / "metrics.json").write_text(json.dumps(_clean(metrics), indent=2) + "\n")
    total = time.perf_counter() - t0
    write_report(out_dir, results, facts, {"simulation_wall_s": sim_wall, "total_wall_s": total,
                                           "workers": workers, "cpus": os.cpu_count()})
    return {"results": results, "analysis": facts, "wall_time_s": total}


# ====================================================================== report
def _f(v, fmt="{:.3g}", none="-"):
    if v is None:
        return none
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return fmt.format(v)
    return str(v)


def _paper_cell(p: Mapping[str, object], key: str) -> str:
    v = p.get(key)
    return _f(v) if v is not None else "-"


def _ranked(m: Mapping[str, Mapping[str, Any]], runs: Sequence[str]) -> bool:
    """True when the runs settle in this order (each one settled)."""
    ts = [m[r].get("settling_time") for r in runs]
    return all(v is not None for v in ts) and all(a < b for a, b in zip(ts, ts[1:]))


def _explain(sid: str, runs: Mapping[str, Dict[str, Any]], facts: Mapping[str, Any]) -> List[str]:
    """The explanation of the differences, from this run's numbers."""
    m = {rn: info["metrics"] for rn, info in runs.items()}
    dm = facts.get("delay_margins", {})
    alt = facts.get("alternatives", {})
    st = lambda rn: _f(m[rn].get("settling_time"), "{:.2f}")  # noqa: E731
    L: List[str] = []
    if sid == "fig7":
        mm = m["open-loop"]
        pk = mm.get("peaks") or []
        L.append(f"- Final value {mm['final_value'] / UNIT:.2f} um = T u/K = 0.0336*75/119206.85 "
                 "= 21.14 um: eq. 31 reproduces the paper's 21.1 um.")
        if pk:
            L.append(f"- First peak {pk[0][1] / UNIT:.2f} um at {pk[0][0] * 1e3:.2f} ms"
                     + (f", period {mm.get('peak_period', float('nan')) * 1e3:.2f} ms" if
                        mm.get("peak_period") else "")
                     + ".  The paper's measured Fig. 7 has peaks 28.6 and 26.4 um 6 ms apart: the "
                     "linear model of eq. 31 (zeta = 0.644, omega_n = 807.6 rad/s, 7 % overshoot, "
                     "10.2 ms damped period) was identified from sine tests (section 4) and does "
                     "not reproduce the measured step's 36 % overshoot; the Dahl force with the "
                     "parameters of eq. 28 is ~1e-4 of the spring force at 21 um, so the "
                     "hysteresis cannot add it.  This is a property of the paper's model, not "
                     "of the co-simulation.")
    elif sid == "fig11":
        L.append(f"- M-IMC settles at {st('MIMC')} s: the loop is L = 1/(alpha s) (eq. 6), the "
                 "output returns as e^{-(t-20)/alpha}, 20 + 2 ln 50 = 27.82 s (paper 28 s).")
        L.append(f"- IMC settles at {st('IMC')} s: with the proper filter n = 2 the output "
                 "returns as (1 + t'/alpha) e^{-t'/alpha}, 2 % at t' = 11.67 s -> 31.67 s "
                 "(paper 31 s).  With n = 1 the classical IMC would equal the M-IMC (27.8 s).")
        L.append(f"- PID settles at {st('PID')} s (paper 36 s).  The paper's PID gains are "
                 "unknown; ours come from a named rule (see the choices).  With the same rule "
                 "on the delay-free plant (theta = 0) the PID *is* the M-IMC: "
                 f"{_f(alt.get('fig11 PID tuned on the delay-free plant (theta = 0): = M-IMC', {}).get('settling_time'), '{:.2f}')} s.  "
                 + ("The ranking M-IMC < IMC < PID is reproduced" if _ranked(m, ["MIMC", "IMC", "PID"])
                    else "The paper's ranking M-IMC < IMC < PID is NOT reproduced")
                 + "; the PID number is a consequence of the rule, not a check of the paper.")
    elif sid == "fig12":
        L.append(f"- RMS of y: IMC {_f((m['IMC'].get('rms') or 0) / UNIT, '{:.3f}')} um, M-IMC "
                 f"{_f((m['MIMC'].get('rms') or 0) / UNIT, '{:.3f}')} um for a 1 um-RMS noise.  "
                 "The noise held for 0.1 s is mostly faster than either loop (alpha = 2 s), so "
                 "both pass most of it; the slow part is attenuated about twice as well by the "
                 "M-IMC, whose sensitivity alpha s/(alpha s + 1) is half of the IMC's "
                 "(~2 alpha s) at low frequency.  The paper's 'quicker nullification' is "
                 "reproduced as a lower RMS and IAE; the difference is small.")
    elif sid == "fig13":
        fi = m["IMC"]["windows"]["step"]["final_value"] / UNIT
        fm = m["MIMC"]["windows"]["step"]["final_value"] / UNIT
        L.append(f"- Final values before the pulse: IMC {fi:.5f}, M-IMC {fm:.5f} (set point 1).  "
                 "Both reach 1: a classical IMC with G_f(0) = 1 and Q(0) = 1/k_model has "
                 "T(0) = G(0)Q(0)/(1 + Q(0)(G(0) - G_model(0))) = 1 for *any* stable plant "
                 "gain (the IMC structure has integral action), so the paper's 'IMC steadies at "
                 "a slightly shifted value' cannot be reproduced by the structure of Fig. 1.  "
                 "A shifted value appears only if the run ends before the IMC has settled, or "
                 "with a steady-state gain error in G_f or in the inverse.")
        L.append(f"- Settling of the step: IMC {st('IMC')} s, M-IMC {st('MIMC')} s; the +22 % "
                 "plant gain makes both faster than nominally; M-IMC is still the faster one.")
    elif sid == "fig14":
        dmi = dm.get("IMC (n = 2) at 5 s", {})
        L.append(f"- SP-M-IMC settles at {st('SP-MIMC')} s with "
                 f"{_f(m['SP-MIMC'].get('overshoot'), '{:.1f}')} % overshoot: with an exact "
                 "delay model the loop is eq. 21, the delay-free response shifted by 5 s: "
                 "25 + 2 ln 50 = 32.82 s, no overshoot.  The paper's 36.5 s and 13 % need a "
                 "predictor whose model differs from the plant (for instance a Pade "
                 "approximation of the delay inside the predictor); Fig. 6c shows an exact delay.")
        L.append(f"- IMC (n = 2, delay-free model): {'stable' if m['IMC']['stable'] else 'UNSTABLE'}"
                 f" in the co-simulation.  Its loop at the delay cut is "
                 "L = e^{-theta s}/(alpha s (alpha s + 2)); crossover "
                 f"{_f(dmi.get('crossover'), '{:.4f}')} rad/s, phase margin at 5 s "
                 f"{_f(dmi.get('phase_margin_deg'), '{:.2f}')} deg, largest stable delay "
                 f"{_f(dmi.get('critical_delay'), '{:.3f}')} s.  So at 5 s it is stable but "
                 "barely (a slowly decaying oscillation, overshoot "
                 f"{_f(m['IMC'].get('overshoot'), '{:.0f}')} %), and it becomes unstable beyond "
                 f"{_f(dmi.get('critical_delay'), '{:.2f}')} s.  The paper's 'unstable' is "
                 "reproduced by the M-IMC without delay compensation (critical delay pi s) or "
                 "by an IMC with n = 1 (the same loop), not by our n = 2 IMC at exactly 5 s.")
    elif sid == "fig15":
        a = alt.get("fig15 MIMC design_delay = 0", {})
        L.append(f"- SP-M-IMC settles at {st('SP-MIMC')} s (2 + 2 ln 50 = 9.82 s, no overshoot; "
                 "paper 11 s with a slight overshoot: the exact-delay predictor has none).")
        L.append(f"- M-IMC with the eq. 19 design settles at {st('MIMC')} s, *faster* than the "
                 "Smith predictor: eq. 19 makes the design loop (1 - theta s/2)/(alpha s + 1), "
                 "whose inverse response is absent with a real delay, and the real delay loop "
                 f"keeps {_f(dm.get('M-IMC, design_delay = 2 s', {}).get('phase_margin_deg'), '{:.0f}')}"
                 " deg of phase margin.  Without delay compensation (design_delay = 0) "
                 f"the M-IMC settles at {_f(a.get('settling_time'), '{:.2f}')} s with "
                 f"{_f(a.get('overshoot'), '{:.0f}')} % overshoot.  The paper's 16 s lies between "
                 "the two; which controller the paper ran is not stated precisely enough to say.")
    elif sid == "fig16":
        a = alt.get("fig16 MIMC design_delay = 2.5 s (+0.5 s)", {})
        b = alt.get("fig16 MIMC design_delay = 2 s (matched)", {})
        L.append(f"- M-IMC (design 1.5 s, plant 2 s) settles at {st('MIMC')} s; with the other "
                 f"sign (design 2.5 s) {_f(a.get('settling_time'), '{:.2f}')} s, matched "
                 f"{_f(b.get('settling_time'), '{:.2f}')} s.  This settling time is "
                 "ill-conditioned: the response overshoots by about 3 %, just beyond the 2 % band, "
                 "and with the derivative filter Tf = 0.1 / 1 / 10 ms the reference gives "
                 + " / ".join(_f(alt.get(f"fig16 MIMC Tf = {tf:g} s", {}).get("settling_time"),
                                 "{:.2f}") for tf in (1e-4, 1e-3, 1e-2))
                 + " s.  "
                 + (lambda v: "The paper's 8.5 s is within that spread" if v and min(v) <= 8.5 <= max(v)
                    else "The paper's 8.5 s is outside that spread")(
                     [x for x in (alt.get(f"fig16 MIMC Tf = {tf:g} s", {}).get("settling_time")
                                  for tf in (1e-4, 1e-3, 1e-2)) if x is not None])
                 + "; no single number should be read as a confirmation or a refutation.")
        L.append(f"- IMC settles at {st('IMC')} s with {_f(m['IMC'].get('overshoot'), '{:.0f}')} % "
                 "overshoot (an uneven, oscillatory return: phase margin "
                 f"{_f(dm.get('IMC (n = 2) at 2 s', {}).get('phase_margin_deg'), '{:.1f}')} deg); "
                 "the paper says 30 s.  "
                 + ("The ranking M-IMC faster than IMC is reproduced." if _ranked(m, ["MIMC", "IMC"])
                    else "The paper's ranking (M-IMC faster) is NOT reproduced."))
    elif sid == "fig17":
        L.append(f"- After the pulse at 60 s: PID {st('PID')}, IMC {st('IMC')}, M-IMC "
                 f"{st('MIMC')}, SP-M-IMC {st('SP-MIMC')} s (paper 84 / 75 / 71 / 69.5).")
        L.append("- SP-M-IMC: 60 + 1.5 + 2 ln 50 = 69.32 s expected from eq. 21 (paper 69.5 s).  "
                 f"IMC (n = 2 filter, delay-free model, phase margin "
                 f"{_f(dm.get('IMC (n = 2) at 1.5 s', {}).get('phase_margin_deg'), '{:.0f}')} deg at "
                 f"1.5 s): {st('IMC')} s with {_f(m['IMC'].get('overshoot'), '{:.0f}')} % overshoot "
                 "(paper 75 s).  M-IMC with the eq. 19 design: "
                 f"{st('MIMC')} s (paper 71 s); as in fig15 it is not slower than the Smith "
                 f"predictor here.  PID: {st('PID')} s (paper 84 s): its gains are ours (see the "
                 "choices), so its number is a consequence of the rule.  "
                 + ("The paper's 'PID slowest' is reproduced." if all(
                     _ranked(m, [r, "PID"]) for r in ("IMC", "MIMC", "SP-MIMC"))
                    else "The paper's 'PID slowest' is NOT reproduced with this rule: a PID "
                         "tuned for lambda = 2 s and the 1.5 s delay rejects the disturbance "
                         "about as fast as the IMC designs, as it must when all are designed "
                         "for the same closed-loop time constant."))
    return L


def write_report(out_dir: Union[str, Path], results: Mapping[str, Mapping[str, Dict[str, Any]]],
                 facts: Mapping[str, Any], timing: Mapping[str, Any]) -> Path:
    """``report.md``: the paper's numbers and ours side by side, the choices, the differences."""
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
            m, ref = info["metrics"], info["reference"]
            p = scn.paper_numbers.get(rn, {})
            if sid == "fig7":
                paper = f"final {p.get('final_value_um')} um, peak {p.get('first_peak_um')} um"
                ours = f"final {m['final_value'] / UNIT:.2f} um, peak " + (
                    f"{m['peaks'][0][1] / UNIT:.2f} um" if m.get("peaks") else "-")
                refc = f"final {_f((ref.get('final_value') or 0) / UNIT, '{:.2f}')} um"
            elif sid == "fig12":
                paper = str(p.get("claim", "-"))
                ours = f"RMS {_f((m.get('rms') or 0) / UNIT, '{:.3f}')} um, IAE {_f((m.get('iae') or 0) / UNIT, '{:.3f}')} um s"
                refc = f"RMS {_f((ref.get('rms') or 0) / UNIT, '{:.3f}')} um"
            elif sid == "sine":
                paper = "(no loop shown)"
                ours = f"x peak to peak {_f((m.get('x_peak_to_peak') or 0) / UNIT, '{:.3f}')} um"
                refc = "linear model"
            elif sid == "fig13":
                paper = f"final value {p.get('final_value_um')}"
                fv = m["windows"]["step"]["final_value"] / UNIT
                ours = (f"final {fv:.5f}, settles {_f(m.get('settling_time'), '{:.2f}')} s, "
                        f"OS {_f(m.get('overshoot'), '{:.1f}')} %")
                refc = f"final {_f((ref.get('final_value') or 0) / UNIT, '{:.5f}')}, settles {_f(ref.get('settling_time'), '{:.2f}')} s"
            else:
                bits = []
                if "settling_time" in p:
                    bits.append(f"settles {p['settling_time']} s")
                if "overshoot" in p:
                    bits.append(f"OS {p['overshoot']} %")
                if "stable" in p:
                    bits.append("stable" if p["stable"] else "unstable")
                paper = ", ".join(bits) or "-"
                ours = (f"settles {_f(m.get('settling_time'), '{:.2f}', 'not settled')} s, OS "
                        f"{_f(m.get('overshoot'), '{:.1f}')} %")
                refc = (f"settles {_f(ref.get('settling_time'), '{:.2f}', 'not settled')} s, OS "
                        f"{_f(ref.get('overshoot'), '{:.1f}')} %")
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
        used = sorted({info["metrics"].get("step") for info in runs.values()} - {None})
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
            m, ref = info["metrics"], info["reference"]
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
        L += _explain(sid, runs, facts)
        L.append("")
        L.append("Provenance: " + ", ".join(
            f"`{Path(info['csv']).with_suffix('.json').name}`" for info in runs.values()
            if info.get("csv")) + " (FMU names, GUIDs, SHA-256, parameters, step, algorithm, "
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
             "the difference is 0.02 um on the 21 um of fig7 and below 1e-4 um in the "
             "closed loops (checked on fig13/MIMC and fig17/IMC).")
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
