"""The master's results do not change when its code is reorganized.

This is a regression fixture of *behaviour*, not a reference of correctness: the requirement
it checks is "unchanged results" (issue 13: the master split into a package gives the same
results; issue 22: the folders moved, nothing else), so the expected values are, on purpose,
what the master computed before a change, stored in ``tests/data/master_identity.json``.
Accuracy against independent references is tested elsewhere (test_convergence,
test_input_rates, test_scenarios, test_libcosim).

Each case runs one closed loop of the paper (short stop times, 10 ms steps) with one algorithm
and coupling. Two comparisons, one stored record per case:

* **tolerant** (the default, what CI runs): every recorded array agrees with its stored summary
  to ``RTOL`` = 1e-9 of the array's range. The summary is the array's minimum and maximum, its
  values at ``SAMPLES`` evenly spaced rows, and four weighted sums over every row, so a change
  anywhere in the array moves it: a change carried from one row on (what a changed step does to
  a closed loop) is seen from RTOL, a change of one row alone from n * RTOL. A different BLAS
  kernel, numpy or scipy release changes the last bits of a product (1e-16 relative), which a closed loop may carry up to
  1e-12 (see RTOL); that passes. A change of the master's arithmetic (1e-6 and up) does not.
* **strict** (``PZA_IDENTITY_STRICT=1``): the SHA-256 digest of the field names and every byte
  of every array, for a refactoring checked on the machine that recorded the fixture. On any
  other machine the digests differ in the last bit, which is why CI does not use them.

A case whose behaviour is meant to change (a new default) keeps its old record by asking for the
old behaviour explicitly, and the new behaviour gets a case of its own.

``PZA_WRITE_IDENTITY=1 pytest tests/test_master_identity.py`` rewrites the fixture (only when a
change of results is intended and explained in the commit).
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from orchestration.engine.master import GaussSeidel, VariableStep, simulate
from orchestration.paper.scenarios import get

FIXTURE = Path(__file__).resolve().parents[1] / "data" / "master_identity.json"

#: tolerance of the default comparison, relative to each array's range (max - min). Measured
#: on 2026-12-18: OpenBLAS's Sandybridge and Prescott kernels instead of Haswell move the 45
#: cases by up to 9.6e-13 of a range (fig17/SP-MIMC with input rates, whose rounding error grows
#: linearly over the run, 1.2e-13 at 2 s, 9.6e-13 at 10 s); 1e-9 leaves three decades for that
#: and for other numpy and scipy releases, and is still far below any change of arithmetic
#: (a coupling or a step changes results by 1e-6 and more).
RTOL = 1e-9
#: rows of each array stored as values (evenly spaced, first and last included)
SAMPLES = 33

STRICT = os.environ.get("PZA_IDENTITY_STRICT") == "1"
WRITE = os.environ.get("PZA_WRITE_IDENTITY") == "1"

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
        "jacobi-linear": (lambda: "jacobi", {"coupling": "linear"}, SOME),
        "jacobi-rates": (lambda: "jacobi", {"coupling": "linear+rates"},
                         SOME),
        "variable-step": (lambda: VariableStep(tolerance=1e-3), {},
                          ["fig11/MIMC", "fig17/SP-MIMC", "fig14/IMC"]),
    }


CASES = [(algo, loop) for algo, (_, _, loops) in _algorithms().items() for loop in loops]


def _weights(n: int) -> np.ndarray:
    """The weighted sums' weights over n rows: ones, alternating signs, a ramp and a parabola.

    Each is exact or within an ulp of its formula on any machine; together they see a change
    in any row, of any sign pattern."""
    i = np.arange(n, dtype=float)
    ramp = (i + 1.0) / n
    return np.stack([np.ones(n), np.where(i % 2 == 0, 1.0, -1.0), ramp, ramp * ramp])


def _digest(data) -> str:
    h = hashlib.sha256()
    h.update(json.dumps(list(data.dtype.names)).encode())
    for name in data.dtype.names:
        h.update(data[name].tobytes())
    return h.hexdigest()


def _summary(data) -> dict:
    """The stored record of a result: digest, row count and one summary per array."""
    n = len(data)
    rows = np.unique(np.linspace(0, n - 1, min(n, SAMPLES)).round().astype(int))
    w = _weights(n)
    fields = {}
    for name in data.dtype.names:
        a = np.asarray(data[name], dtype=float)
        fields[name] = {"min": float(a.min()), "max": float(a.max()),
                        "rows": rows.tolist(), "values": a[rows].tolist(),
                        "sums": (w @ a).tolist()}
    return {"sha256": _digest(data), "n": n, "fields": fields}


def _differences(stored: dict, data) -> list[str]:
    """What differs between a stored summary and a result by more than RTOL of each range."""
    if list(data.dtype.names) != list(stored["fields"]):
        return [f"fields {list(data.dtype.names)} != stored {list(stored['fields'])}"]
    if len(data) != stored["n"]:
        return [f"{len(data)} rows != stored {stored['n']}"]
    w = _weights(len(data))
    problems = []
    for name, s in stored["fields"].items():
        a = np.asarray(data[name], dtype=float)
        # a constant array is compared relative to its value (exactly, if it is 0)
        tol = RTOL * (s["max"] - s["min"] if s["max"] > s["min"] else abs(s["max"]))
        parts = {"min": ([a.min()], [s["min"]], [tol]),
                 "max": ([a.max()], [s["max"]], [tol]),
                 "values": (a[s["rows"]], s["values"], np.full(len(s["rows"]), tol)),
                 # a weighted sum moves by at most sum|w| times a row's tolerance
                 "sums": (w @ a, s["sums"], tol * np.abs(w).sum(axis=1))}
        for part, (got, want, bound) in parts.items():
            diff = np.abs(np.asarray(got, dtype=float) - np.asarray(want, dtype=float))
            for k in np.flatnonzero(~(diff <= bound))[:1]:
                problems.append(f"{name}.{part}[{k}] = {float(got[k])!r}, stored "
                                f"{float(want[k])!r} (|diff| {diff[k]:.3g} > {bound[k]:.3g})")
    return problems


def _run(fmu_dir, algo: str, loop: str):
    make, kwargs, _ = _algorithms()[algo]
    scenario, run, stop = LOOPS[loop]
    system = get(scenario).system(run)
    out_step = 0.05 if algo == "variable-step" else STEP
    return simulate(system, stop, out_step, fmu_dir=fmu_dir, algorithm=make(),
                    on_message=None, **kwargs)


@pytest.fixture(scope="module")
def expected():
    if WRITE:
        return {}
    return json.loads(FIXTURE.read_text(encoding="utf-8"))


_WRITTEN: dict = {}


@pytest.mark.parametrize("algo,loop", CASES, ids=[f"{a}:{l}" for a, l in CASES])
def test_results_are_unchanged(fmu_dir, expected, algo, loop):
    res = _run(fmu_dir, algo, loop)
    assert res.verdict == "ok", res.error
    key = f"{algo}:{loop}"
    if WRITE:
        _WRITTEN[key] = _summary(res.data)
        FIXTURE.parent.mkdir(parents=True, exist_ok=True)
        FIXTURE.write_text(json.dumps(dict(sorted(_WRITTEN.items())), indent=0) + "\n",
                           encoding="utf-8")
        return
    assert key in expected, f"no stored record for {key}: rerun with PZA_WRITE_IDENTITY=1"
    if STRICT:
        assert _digest(res.data) == expected[key]["sha256"], \
            f"{key}: the results changed in at least one bit (PZA_IDENTITY_STRICT=1)"
    problems = _differences(expected[key], res.data)
    assert not problems, f"{key}: the results changed by more than {RTOL:g} of a range: " \
        + "; ".join(problems[:5])


def test_the_tolerant_comparison_sees_a_change_and_passes_rounding():
    """The comparison itself, on a synthetic record: 1e-2 RTOL of a range in every row passes;
    a change of 10 RTOL from one row on (what a changed step does to a closed loop: its state
    carries it) fails, and so does 10 n RTOL in one row alone (the weighted sums see a single
    row from n RTOL of the range)."""
    n = 2501
    t = np.arange(n) * 0.01
    data = np.zeros(n, dtype=[("time", float), ("x", float)])
    data["time"], data["x"] = t, 1e-6 * np.exp(-t / 3.0) * np.sin(t)
    stored = _summary(data)
    span = stored["fields"]["x"]["max"] - stored["fields"]["x"]["min"]
    rounding = data.copy()
    rounding["x"] += 1e-2 * RTOL * span * np.cos(7 * t)
    assert _differences(stored, rounding) == []
    for row in (0, 1, 1234, n - 1):  # stored rows and rows between them
        carried, alone = data.copy(), data.copy()
        carried["x"][row:] += 10 * RTOL * span
        alone["x"][row] += 10 * n * RTOL * span
        assert _differences(stored, carried), row
        assert _differences(stored, alone), row
    assert _differences(stored, data[:-1])


def test_every_stored_case_is_run(expected):
    """A fixture entry without a case would never be checked."""
    if WRITE:
        pytest.skip("writing the fixture")
    assert sorted(expected) == sorted(f"{a}:{l}" for a, l in CASES)
