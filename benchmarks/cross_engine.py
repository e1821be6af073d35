"""Every exported SSP of `pza-cosim list` in libcosim, ecos and a minimal fmpy master, from a
clean virtual environment, against this project's master (docs/ssp.md).

Each run is exported at h = 0.01 s over ``--stop`` seconds (or the scenario's stop time if
shorter) and run by each engine in one clean process (tests/clean_host/run_ssp_*.py); our
master runs it with the engines' transfer convention (jacobi-single-transfer).  Printed per
engine and run: the largest |difference| over the recorded outputs that the engine's sampling
convention makes comparable (all of them for libcosim and the fmpy master; the outputs without
direct feedthrough for ecos, which samples feedthrough outputs after its input transfer),
relative to each signal's range, and the engine's wall time for the run.

Run: ``python benchmarks/cross_engine.py --clean-python PATH [--stop 30] [--fmu-dir fmus]``
(PATH: the python of a venv with fmpy, numpy, scipy, libcosimpy, ecospy, such as the one
tests/test_portable.py caches under ~/.cache/pza-cosim).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
ENGINES = {"libcosim": "run_ssp_libcosim.py", "fmpy-minimal": "run_ssp_fmpy.py",
           "ecos": "run_ssp_ecos.py"}


def main(argv=None):
    from fmpy import read_model_description

    from orchestration.engine.master import simulate
    from orchestration.engine.ssp import export_ssp
    from orchestration.engine.system import output_dependencies
    from orchestration.paper import scenarios as sc

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clean-python", required=True)
    ap.add_argument("--stop", type=float, default=30.0)
    ap.add_argument("--step", type=float, default=0.01)
    ap.add_argument("--fmu-dir", default=str(ROOT / "fmus"))
    args = ap.parse_args(argv)
    fmu_dir = Path(args.fmu_dir)
    work = Path(tempfile.mkdtemp(prefix="pza_cross_engine_"))
    runs = [(s.id, r) for s in sc.SCENARIOS.values() for r in s.run_names]
    jobs, ours, states = [], {}, {}
    for scenario, run in runs:
        system = sc.get(scenario).system(run)
        stop = min(args.stop, sc.get(scenario).stop_time)
        path = export_ssp(system, work / f"{scenario}_{run}.ssp", args.step, stop,
                          fmu_dir=fmu_dir)
        jobs.append({"ssp": str(path), "stop": stop, "step": args.step,
                     "names": list(system.record)})
        t0 = time.perf_counter()
        ours[(scenario, run)] = (simulate(system, stop, args.step, fmu_dir=fmu_dir,
                                          algorithm="jacobi-single-transfer", on_message=None),
                                 time.perf_counter() - t0)
        deps = {c.name: output_dependencies(read_model_description(
            str(fmu_dir / f"{c.model}.fmu"))) for c in system.components}
        states[(scenario, run)] = [n for n in system.record
                                   if deps[n.split(".")[0]].get(n.split(".", 1)[1]) == []]
    (work / "jobs.json").write_text(json.dumps(jobs))
    results = {}
    for engine, script in ENGINES.items():
        proc = subprocess.run([args.clean_python, str(ROOT / "tests" / "clean_host" / script),
                               str(work / "jobs.json")], capture_output=True, text=True,
                              cwd=work)
        results[engine] = (json.loads(proc.stdout.splitlines()[-1]) if proc.returncode == 0
                           else proc.stderr.strip().splitlines()[-1:])
    print(f"h = {args.step} s, stop = min({args.stop} s, the scenario's); ours: "
          f"jacobi-single-transfer")
    print(f"{'run':<22} {'ours [s]':>8} " + " ".join(f"{e + ' diff':>17} {'[s]':>6}"
                                                     for e in ENGINES))
    for k, key in enumerate(runs):
        result, wall = ours[key]
        cells = []
        for engine in ENGINES:
            got = results[engine]
            if not isinstance(got, list) or not isinstance(got[0], dict):
                cells.append(f"{'fails':>17} {'-':>6}")
                continue
            got = got[k]
            names = states[key] if engine == "ecos" else jobs[k]["names"]
            m = len(got["time"])
            worst = max(float(np.max(np.abs(np.asarray(got[n]) - result.get(n)[:m])))
                        / max(float(np.ptp(result.get(n)[:m])), 1e-300) for n in names)
            cells.append(f"{worst:17.1e} {got['wall']:6.2f}")
        print(f"{key[0] + '/' + key[1]:<22} {wall:8.2f} " + " ".join(cells))
    for engine, got in results.items():
        if not isinstance(got, list) or not isinstance(got[0], dict):
            print(f"{engine}: {got}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
