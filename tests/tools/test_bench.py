"""The bench's premises (no time is asserted): the bare loop makes the master's FMI calls."""
from __future__ import annotations

import numpy as np
import pytest

from orchestration.tools import bench
from orchestration.engine.master import simulate
from orchestration.paper.scenarios import get

COLS = ["reference.y", "disturbance.y", "controller.u", "plant.x", "output.y"]


@pytest.mark.parametrize("raw", [False, True], ids=["fmpy", "ctypes"])
def test_bare_loop_record_is_the_masters_bit_for_bit(fmu_dir, raw):
    sid, run = bench.BENCH_LOOP
    res = simulate(get(sid).system(run), 0.5, 1e-3, fmu_dir=fmu_dir, on_message=None)
    rec, total, loop = bench.bare_loop_mimc(fmu_dir, 0.5, 1e-3, raw=raw, scenario=sid, run=run)
    mine = np.column_stack([res.time] + [res[c] for c in COLS])
    assert np.array_equal(rec, mine)
    assert np.any(rec[:, 4] != 0.0)  # the plant moved: the comparison is not of zeros
    assert total > 0 and loop > 0


def test_libcosim_entry_is_figures_or_a_stated_skip(fmu_dir):
    out = bench.bench_libcosim(fmu_dir, stop=0.2)
    if "skipped" in out:
        assert out["skipped"].startswith("libcosimpy is not importable")
    else:
        assert out["libcosim"]["samples"] > 0
        # libcosim lags one step (no initial propagation); beyond that it is our Jacobi
        assert out["jacobi"]["max_abs_diff_to_libcosim_one_step_later_um"] < 1e-2


def test_observed_order_of_an_exact_power_law():
    h = [0.1, 0.01, 0.001]
    assert bench.observed_order(h, [3 * x ** 2 for x in h]) == pytest.approx(2.0)


def test_variable_step_bench_gives_both_masters_on_the_same_points(fmu_dir):
    out = bench.bench_variable_step(fmu_dir, runs=(("fig17", "IMC"),), stop=2.0,
                                    tolerances=(1e-3,), fixed_steps=(2e-3,),
                                    fixed_modes=("exact-delay",))
    entry = out["runs"]["fig17/IMC"]
    assert entry["variable"]["sweeps"] == 3 * (entry["variable"]["accepted"]
                                               + entry["variable"]["rejected"])
    row = entry["fixed"]["exact-delay"][0]
    assert row["sweeps"] == 1000
    assert row["max_abs_error_all_um"] >= row["max_abs_error_um"] > 0.0
