"""Speed-up of a fixed sweep on 2 Dask worker processes over 1, on this machine.

16 points of fig15/MIMC (design_delay 0, hysteresis off; plant delay 1..4 s x alpha 2, 3,
1.5, 2.5), 60 s at a 0.01 s step.  Each cluster is started first and its start-up is not
timed; the sweep itself (submission, co-simulations, CSV) is.  Run:
``python benchmarks/bench_sweep.py [FMU_DIR]`` (default: fmus/).
"""
from __future__ import annotations

import os
import sys
import tempfile
import time


def run_bench(fmu_dir=None, workers=(1, 2)):
    from distributed import LocalCluster

    from orchestration.engine.master import DEFAULT_FMU_DIR
    from orchestration.tools import sweep as S

    fmu_dir = str(fmu_dir or DEFAULT_FMU_DIR)
    spec = S.SweepSpec("fig15", "MIMC", {"controller.design_delay": 0.0,
                                         "plant.hysteresis": False},
                       stop=60.0, step=0.01, quiet_from=20.0, fmu_dir=fmu_dir)
    points = S.grid_points([S.parse_grid("delay.delay=1:4:4"),
                            S.parse_grid("controller.alpha=2,3,1.5,2.5")])
    times = {}
    for n in workers:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None, silence_logs=40)
        try:
            with tempfile.TemporaryDirectory() as out:
                t0 = time.perf_counter()
                done = S.sweep(spec, points, out, scheduler=cluster.scheduler_address,
                               progress=False, plot=False)
                times[n] = time.perf_counter() - t0
                assert done["run"] == len(points)
        finally:
            cluster.close()
    return {"points": len(points), "cpus": os.cpu_count(), "times": times,
            "speedup": times[workers[0]] / times[workers[-1]]}


def main():
    res = run_bench(sys.argv[1] if len(sys.argv) > 1 else None)
    print(f"sweep of {res['points']} co-simulations, {res['cpus']} CPUs")
    print(f"{'workers':>8} {'wall [s]':>10} {'points/s':>10}")
    for n, t in res["times"].items():
        print(f"{n:>8} {t:>10.2f} {res['points'] / t:>10.2f}")
    print(f"speed-up 2 workers over 1: {res['speedup']:.2f}x (ideal 2.00x)")


if __name__ == "__main__":
    main()
