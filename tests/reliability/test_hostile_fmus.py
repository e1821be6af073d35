"""The FMUs refuse, never crash: calls out of order, states of other FMUs, garbage states.

Every case of :data:`hostile.FMU_CASES` on every catalogue FMU (where it applies), in child
processes (one per FMU, as one host would hold it; a crash costs the case it happened in, see
:func:`hostile.run_cases`).  A case passes when no call crashed the host, each hostile call got
an FMI status of error or worse (``("ok", status)`` entries are calls that must succeed), the
FMU's log says why in the expected words (which call is allowed in which state, which state was
refused and why), and a fresh instance of the same FMU then runs.
"""
from __future__ import annotations

import pytest

from orchestration.components.build import SCRIPTS

from .hostile import FMU_CASES, fmu_case_applies, run_cases

MODELS = list(SCRIPTS)


@pytest.fixture(scope="module")
def fmu_results(fmu_dir, fmu_package):
    cases = []
    for model in MODELS:
        md = fmu_package(model).model_description
        cases += [{"kind": "fmu", "fmu_dir": str(fmu_dir), "model": model, "case": name}
                  for name in FMU_CASES if fmu_case_applies(md, name)]
    by_model = {}
    for model in MODELS:  # one child per FMU; the two CPUs take two at a time
        by_model[model] = [c for c in cases if c["model"] == model]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        done = dict(zip(by_model, pool.map(run_cases, by_model.values())))
    return {(r["model"], r["case"]): r for rs in done.values() for r in rs}


def _params():
    return [pytest.param(m, c, id=f"{m}-{c}") for m in MODELS for c in FMU_CASES]


@pytest.mark.parametrize("model,case", _params())
def test_fmu_refuses_never_crashes(fmu_results, fmu_package, model, case):
    if not fmu_case_applies(fmu_package(model).model_description, case):
        pytest.skip(f"{model} has nothing this case can use")
    r = fmu_results[(model, case)]
    assert not r.get("crashed"), f"the host crashed ({r.get('signal')}): {r.get('stderr_tail')}"
    for st in r["statuses"]:
        if isinstance(st, list):  # ("ok", status): a call that must succeed
            assert st[1] == 0, f"a call that must work returned status {st[1]}; log {r['log']}"
        else:
            assert st >= 3, f"the hostile call was accepted (status {st}); log {r['log']}"
    text = " ".join(r["log"])
    for word in r["words"]:
        assert word in text, f"the FMU's log does not say {word!r}: {r['log']}"
    assert r["alive"], "a fresh instance of the same FMU does not run after the case"
