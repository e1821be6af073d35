"""The main job's algorithm options side by side (issue 15, item 2).

For every closed-loop run of ``reproduce`` (fig11-fig17) at the main job's step of its run
(``reproduce.REPRODUCE_STEPS``: 20 ms for fig11, fig13, fig17, 12.5 ms for fig14-fig16 but
fig14/SP-MIMC, 10 ms for it and fig12; ``--step`` for one step everywhere), with hysteresis as
in the scenarios: the co-simulation's wall time and whether it agrees with its
monolithic reference (max |co-sim - ref| within the 2 % settling band of the event, settling
time within max(1 % of the time after the event, 0.05 s)).  The options are run one after
the other for each run, so that the machine's load falls on all of them alike; the cost is the
CPU time of the co-simulation alone (``time.process_time``, a second run without reference),
which the other processes of a shared machine change less than the wall time.

    PYTHONPATH=. python3 benchmarks/bench_main_job.py [--fmu-dir fmus] [--out FILE.json]
        [--options "gauss-seidel;gauss-seidel:coupling=linear+rates;refined-step"] [--step H]
"""
from __future__ import annotations

import argparse
import json
import os
import time

OPTIONS = ("gauss-seidel", "gauss-seidel:coupling=linear+rates", "refined-step",
           "refined-step:coupling=zoh")
LOOPS = ("fig11", "fig13", "fig14", "fig15", "fig16", "fig17")


def main() -> None:
    from orchestration.engine.master import DEFAULT_FMU_DIR, simulate
    from orchestration.paper.scenarios import get
    from orchestration.tools.reproduce import reproduce_step
    from orchestration.tools.runner import OUTPUT, agrees_with_reference
    from orchestration.tools.runner import run as run_scenario
    from orchestration.util.threads import limit_blas_threads

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    ap.add_argument("--out", help="write the figures as JSON")
    ap.add_argument("--options", default=";".join(OPTIONS))
    ap.add_argument("--step", type=float, default=None,
                    help="one communication step for every run (default: reproduce's)")
    args = ap.parse_args()
    options = args.options.split(";")
    limit_blas_threads()  # as reproduce's workers
    out = {"step": args.step, "options": options, "loadavg_start": os.getloadavg(),
           "runs": {}}
    totals = {o: {"sim_cpu_s": 0.0, "sim_wall_s": 0.0, "outside": [],
                  "worst_diff_over_band": 0.0}
              for o in options}
    for sid in LOOPS:
        scn = get(sid)
        for run in scn.run_names:
            h = reproduce_step(scn, args.step, run)
            row = {"step": h}
            for opt in options:
                t0 = time.perf_counter()
                info = run_scenario(scn, run, None, step=h, algorithm=opt,
                                    fmu_dir=args.fmu_dir)
                wall = time.perf_counter() - t0
                m, ref = info.metrics, info.reference_metrics
                system = scn.system(run)
                c0 = time.process_time()
                simulate(system, scn.stop_time, h, algorithm=opt, fmu_dir=args.fmu_dir,
                         guard={OUTPUT: scn.guard_bound}, on_message=None)
                cpu = time.process_time() - c0
                band = m["windows"][scn.primary]["band"]
                ok = agrees_with_reference(scn, info)
                row[opt] = {"sim_cpu_s": cpu, "sim_wall_s": m["wall_time_s"],
                            "wall_with_reference_s": wall,
                            "max_abs_diff_um": ref["max_abs_diff_units"],
                            "diff_over_band": ref["max_abs_diff"] / band,
                            "settling_time": m["settling_time"],
                            "reference_settling_time": ref["settling_time"], "agrees": ok}
                tot = totals[opt]
                tot["sim_wall_s"] += m["wall_time_s"]
                tot["sim_cpu_s"] += cpu
                tot["worst_diff_over_band"] = max(tot["worst_diff_over_band"],
                                                  ref["max_abs_diff"] / band)
                if ok is False:
                    tot["outside"].append(f"{sid}/{run}")
                print(f"{sid}/{run:8s} {opt:36s} cpu {cpu:6.2f} s  max diff "
                      f"{ref['max_abs_diff'] / band:6.3f} bands  settling {m['settling_time']} "
                      f"(ref {ref['settling_time']})  {'ok' if ok is not False else 'OUTSIDE'}",
                      flush=True)
            out["runs"][f"{sid}/{run}"] = row
    out["totals"] = totals
    out["loadavg_end"] = os.getloadavg()
    for opt, tot in totals.items():
        print(f"{opt:36s} cpu total {tot['sim_cpu_s']:7.2f} s, worst {tot['worst_diff_over_band']:.3f}"
              f" bands, outside: {', '.join(tot['outside']) or 'none'}")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
