"""Parameter sweeps: grid text, Dask against sequential, failed points, resume, and the
analytic stability boundary of the delay-free M-IMC design with a plant delay."""
from __future__ import annotations

import csv
import math

import pytest

from orchestration.tools import sweep as S

pytest.importorskip("distributed")

#: the M-IMC loop without its own delay design, linear (hysteresis off)
MIMC_NO_DELAY = {"controller.design_delay": 0.0, "plant.hysteresis": False}


def _spec(fmu_dir, **kw):
    base = dict(stop=6.0, step=0.02, quiet_from=2.0)
    base.update(kw)
    return S.SweepSpec("fig15", "MIMC", dict(MIMC_NO_DELAY), fmu_dir=str(fmu_dir), **base)


def _table(rows):
    """Rows keyed by their parameters, without the wall time (the one column that differs)."""
    return {(r["delay.delay"], r["controller.alpha"]):
            {k: v for k, v in r.items() if k != "wall_time_s"} for r in rows}


@pytest.fixture(scope="module")
def scheduler():
    """An existing cluster (2 worker processes on loopback) for the ``--scheduler`` path."""
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None)
    yield cluster.scheduler_address
    cluster.close()


# ---------------------------------------------------------------------- points
@pytest.mark.parametrize("text, name, values", [
    ("delay.delay=2.5:3.8:14", "delay.delay", [round(2.5 + 0.1 * i, 10) for i in range(14)]),
    ("reference.seed=1:3:3", "reference.seed", [1, 2, 3]),
    ("plant.hysteresis=true,false", "plant.hysteresis", [True, False]),
], ids=["linspace", "integers", "list"])
def test_parse_grid(text, name, values):
    assert S.parse_grid(text) == (name, values)


@pytest.mark.parametrize("bad", ["delay=1:2:3", "delay.delay=1:2", "delay.delay=a:b:3",
                                 "delay.delay=1:2:0"])
def test_parse_grid_rejects(bad):
    with pytest.raises(S.SweepError):
        S.parse_grid(bad)


def test_product_and_samples_are_reproducible():
    pts = S.grid_points([S.parse_grid("a.x=1,2"), S.parse_grid("b.y=1:3:3")])
    assert pts == [{"a.x": 1, "b.y": 1}, {"a.x": 1, "b.y": 2}, {"a.x": 1, "b.y": 3},
                   {"a.x": 2, "b.y": 1}, {"a.x": 2, "b.y": 2}, {"a.x": 2, "b.y": 3}]
    r = [S.parse_range("plant.K=1e5:1.4e5")]
    a, b = S.sample_points(r, 5, seed=7), S.sample_points(r, 5, seed=7)
    assert a == b and all(1e5 <= p["plant.K"] <= 1.4e5 for p in a)


# ---------------------------------------------------------------------- executors
def test_local_cluster_gives_the_sequential_rows(fmu_dir, tmp_path):
    """The same sweep on a 2-process LocalCluster (started by the sweep) and sequentially; one
    point has an invalid value (text for a Real) and is recorded as failed in both."""
    points = S.grid_points([S.parse_grid("delay.delay=1:2:2"),
                            S.parse_grid("controller.alpha=2,1.5,abc")])
    seq = S.sweep(_spec(fmu_dir), points, tmp_path / "seq", workers=0, progress=False)
    par = S.sweep(_spec(fmu_dir), points, tmp_path / "par", workers=2, progress=False)
    assert seq["run"] == par["run"] == len(points) == 6
    assert _table(seq["rows"]) == _table(par["rows"])
    failed = [r for r in par["rows"] if r["verdict"] == "error"]
    assert len(failed) == 2 and all("controller.alpha" in r["error"] for r in failed)
    assert all(r["verdict"] == "ok" and r["iae"] > 0 for r in par["rows"] if r not in failed)
    with open(tmp_path / "par" / "sweep.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header == ["delay.delay", "controller.alpha"] + S.METRIC_COLUMNS


def test_fmu_rejection_is_a_row_and_the_sweep_goes_on(fmu_dir, tmp_path, scheduler):
    """alpha < 0 is rejected by the controller FMU itself (fatal in that worker's instance)."""
    points = [{"delay.delay": 1.0, "controller.alpha": a} for a in (-1.0, 2.0, 3.0)]
    done = S.sweep(_spec(fmu_dir), points, tmp_path, scheduler=scheduler, progress=False)
    rows = {r["controller.alpha"]: r for r in done["rows"]}
    assert rows[-1.0]["verdict"] == "error" and "alpha" in rows[-1.0]["error"]
    assert rows[-1.0]["stable"] is None
    assert rows[2.0]["verdict"] == rows[3.0]["verdict"] == "ok"


def test_rerun_resumes(fmu_dir, tmp_path):
    points = S.grid_points([S.parse_grid("delay.delay=0.5:2:4"),
                            S.parse_grid("controller.alpha=2")])
    first = S.sweep(_spec(fmu_dir), points, tmp_path, workers=0, progress=False, limit=2)
    assert first["run"] == 2 and len(first["rows"]) == 2
    again = S.sweep(_spec(fmu_dir), points, tmp_path, workers=0, progress=False)
    assert again["run"] == 2 and again["skipped"] == 2
    assert again["rows"][:2] == first["rows"]          # untouched, not run again
    assert sorted(r["delay.delay"] for r in again["rows"]) == [0.5, 1.0, 1.5, 2.0]
    nothing = S.sweep(_spec(fmu_dir), points, tmp_path, workers=0, progress=False)
    assert nothing["run"] == 0 and len(nothing["rows"]) == 4
    with pytest.raises(S.SweepError, match="other settings"):
        S.sweep(_spec(fmu_dir, stop=7.0), points, tmp_path, workers=0, progress=False)


# ---------------------------------------------------------------------- the analytic boundary
ALPHA = 2.0
THETA_C = math.pi * ALPHA / 2


def test_mimc_without_delay_design_loses_stability_at_pi_alpha_over_2(fmu_dir, tmp_path,
                                                                      scheduler):
    r"""M-IMC of eq. 6 (design_delay 0) with a plant delay theta: the loop is
    :math:`L = e^{-\theta s}/(\alpha s)`, crossover at :math:`\omega = 1/\alpha` with phase
    :math:`-\pi/2 - \theta/\alpha`: stable iff :math:`\theta < \pi\alpha/2` (3.1416 s).

    Stop time: the dominant roots of :math:`\alpha s + e^{-\theta s} = 0` move with
    :math:`\mathrm{Re}\, ds/d\theta = 1/(\alpha^2 + \theta_c^2) = 0.0724` 1/s per s at the
    boundary, so the grid points beside it (3.1 and 3.2 s) decay / grow at -0.0030 and
    +0.0042 1/s.  The growth test compares the peaks of the last two quarters of the tail:
    with quarters of q = 30 s the ratios are exp(-0.090) = 0.91 and exp(0.126) = 1.13, so the
    threshold is set to 1.05 (log 0.049, between them with margin) and the tail is 4 q = 120 s
    after the unit step's transient (from 20 s): stop 140 s.  A quarter holds more than two
    periods (2 pi / omega = 12.6 s), so its peak is the envelope.  The step 0.02 s adds at most
    about one step of loop delay, a fifth of the distance to the nearest grid point.
    """
    spec = _spec(fmu_dir, stop=140.0, step=0.02, quiet_from=20.0, growth=1.05)
    points = S.grid_points([S.parse_grid("delay.delay=2.7:3.6:10")])
    done = S.sweep(spec, points, tmp_path, scheduler=scheduler, progress=False)
    rows = done["rows"]
    assert all(r["verdict"] in ("ok", "unstable") for r in rows), rows
    xs, ys, Z = S.stability_map(rows, "delay.delay")
    assert Z.shape == (1, 10) and not any(math.isnan(v) for v in Z[0])
    boundary = S.stability_boundary(rows, "delay.delay")
    assert len(boundary) == 1, boundary                  # one change, stable below
    last_stable, first_unstable = boundary[0]
    assert Z[0][0] == 1 and Z[0][-1] == 0
    assert last_stable <= THETA_C <= first_unstable
    assert first_unstable - last_stable == pytest.approx(0.1)
    assert done["plots"] and done["plots"][0].endswith(".png")


def test_a_stop_before_the_quiet_tail_extends_the_run_instead_of_failing(fmu_dir):
    """fig11's tail starts at 40 s: with stop = 30 s the verdict is undecided, and the rerun
    doubles the tail it has not got (it once computed a stop of 20 s, then 0 s, and failed
    every point); it runs to at least the scenario's own tail (20 s after 40 s) and decides."""
    spec = S.SweepSpec("fig11", "MIMC", {}, stop=30.0, step=0.02, fmu_dir=str(fmu_dir))
    row = S.run_point(spec, {"controller.alpha": 2.0})
    assert row["verdict"] == "ok", row.get("error")
    assert row["stable"] is True and "run extended to 60 s" in row["why"], row
