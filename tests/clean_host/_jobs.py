"""The job loop the run_ssp_*.py engine scripts share (imported from their own folder, which
Python puts first on sys.path: nothing of pza-cosim is needed in the clean environment)."""
import json
import sys
import time


def main(run):
    """Run ``run(ssp, stop, step, names)`` for every job of the JSON file ``sys.argv[1]`` and
    print the results as a JSON list, each with its wall time ``"wall"`` [s]."""
    with open(sys.argv[1]) as f:
        jobs = json.load(f)
    results = []
    for j in jobs:
        t0 = time.perf_counter()
        results.append(run(j["ssp"], j["stop"], j["step"], j["names"]))
        results[-1]["wall"] = time.perf_counter() - t0
    print(json.dumps(results))
