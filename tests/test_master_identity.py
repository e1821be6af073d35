"""The master's results do not change when its code is reorganized.

This is a regression fixture of *behaviour*, not a reference of correctness: the requirement
it checks is "unchanged results" (issue 13: the master split into a package must give
bit-identical results), so the expected values are, on purpose, SHA-256 digests of what the
master computed before the change, stored in ``tests/data/master_identity.json``.  Accuracy
against independent references is tested elsewhere (test_convergence, test_input_rates,
test_scenarios, test_libcosim).

Each case runs one closed loop of the paper (short stop times, 10 ms steps) with one algorithm
and coupling; the digest covers the recorded field names and every byte of every recorded
array.  A case whose behaviour is meant to change (a new default) keeps its old digest by
asking for the old behaviour explicitly, and the new behaviour gets a case of its own.

``PZA_WRITE_IDENTITY=1 pytest tests/test_master_identity.py`` rewrites the fixture (only when a
change of results is intended and explained in the commit).
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

from orchestration.master import GaussSeidel, Jacobi, VariableStep, simulate
from orchestration.scenarios import get

FIXTURE = Path(__file__).parent / "data" / "master_identity.json"

#: (scenario, run, stop time [s]) of the loops; the stop times cover an event and, with a
#: delay, its replay
LOOPS = {
    "fig11/PID": ("fig11", "PID", 25.0),
    "fig11/IMC": ("fig11", "IMC", 25.0),
    "fig11/MIMC": ("fig11", "MIMC", 25.0),
    "fig13/IMC": ("fig13", "IMC", 22.0),
    "fig13/MIMC": ("fig13", "MIMC", 22.0),
    "fig14/SP-MIMC": ("fig14", "SP-MIMC", 27.0),
    "fig14/IMC": ("fig14", "IMC", 27.0),
    "fig15/SP-MIMC": ("fig15", "SP-MIMC", 10.0),
    "fig15/MIMC": ("fig15", "MIMC", 10.0),
    "fig17/PID": ("fig17", "PID", 10.0),
    "fig17/IMC": ("fig17", "IMC", 10.0),
    "fig17/MIMC": ("fig17", "MIMC", 10.0),
    "fig17/SP-MIMC": ("fig17", "SP-MIMC", 10.0),
}

#: the loops that every coupling runs on (one per kind: no delay, TransportDelay, Smith
#: predictor, delay-compensated M-IMC)
SOME = ["fig11/MIMC", "fig14/IMC", "fig15/MIMC", "fig17/SP-MIMC"]

STEP = 0.01


def _algorithms():
    """name -> (factory of the algorithm, simulate keyword arguments, loops)."""
    return {
        "gauss-seidel": (lambda: GaussSeidel(order="feedthrough"), {}, list(LOOPS)),
        "jacobi": (lambda: "jacobi", {}, SOME),
        "jacobi-single-transfer": (lambda: "jacobi-single-transfer", {}, SOME),
        "gs-linear": (lambda: GaussSeidel(order="feedthrough", coupling="linear"), {}, SOME),
        "gs-quadratic": (lambda: GaussSeidel(order="feedthrough", coupling="quadratic"), {},
                         SOME),
        "gs-rates": (lambda: GaussSeidel(order="feedthrough", coupling="linear+rates"), {},
                     SOME),
        "jacobi-linear": (lambda: "jacobi", {"extrapolation": "linear"}, SOME),
        "jacobi-rates": (lambda: "jacobi", {"extrapolation": "linear", "input_rates": True},
                         SOME),
        "variable-step": (lambda: VariableStep(tolerance=1e-3), {},
                          ["fig11/MIMC", "fig17/SP-MIMC", "fig14/IMC"]),
    }


CASES = [(algo, loop) for algo, (_, _, loops) in _algorithms().items() for loop in loops]


def _digest(result) -> str:
    data = result.data
    h = hashlib.sha256()
    h.update(json.dumps(list(data.dtype.names)).encode())
    for name in data.dtype.names:
        h.update(data[name].tobytes())
    return h.hexdigest()


def _run(fmu_dir, algo: str, loop: str):
    make, kwargs, _ = _algorithms()[algo]
    scenario, run, stop = LOOPS[loop]
    system = get(scenario).system(run)
    out_step = 0.05 if algo == "variable-step" else STEP
    return simulate(system, stop, out_step, fmu_dir=fmu_dir, algorithm=make(),
                    on_message=None, **kwargs)


@pytest.fixture(scope="module")
def expected():
    if os.environ.get("PZA_WRITE_IDENTITY") == "1":
        return {}
    return json.loads(FIXTURE.read_text(encoding="utf-8"))


_WRITTEN: dict = {}


@pytest.mark.parametrize("algo,loop", CASES, ids=[f"{a}:{l}" for a, l in CASES])
def test_results_are_unchanged(fmu_dir, expected, algo, loop):
    res = _run(fmu_dir, algo, loop)
    assert res.verdict == "ok", res.error
    key = f"{algo}:{loop}"
    digest = _digest(res)
    if os.environ.get("PZA_WRITE_IDENTITY") == "1":
        _WRITTEN[key] = digest
        FIXTURE.parent.mkdir(parents=True, exist_ok=True)
        FIXTURE.write_text(json.dumps(dict(sorted(_WRITTEN.items())), indent=1) + "\n",
                           encoding="utf-8")
        return
    assert key in expected, f"no stored digest for {key}: rerun with PZA_WRITE_IDENTITY=1"
    assert digest == expected[key], f"{key}: the results changed"


def test_every_stored_case_is_run(expected):
    """A fixture entry without a case would never be checked."""
    if os.environ.get("PZA_WRITE_IDENTITY") == "1":
        pytest.skip("writing the fixture")
    assert sorted(expected) == sorted(f"{a}:{l}" for a, l in CASES)
