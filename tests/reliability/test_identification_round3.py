"""Round 3 of the hostile user (issue 26, item 4): identification that says when it cannot.

Each case runs the project's own scenario to make the record, then ``pza-cosim identify`` on it
through :func:`orchestration.cli.main`; it passes when the exit status keeps the contract
(docs/reliability.md: 0 written, 2 bad input), no traceback is printed, and the numbers are
the paper's eq. 31 (the FMU's defaults, an independent reference) or the command says it
cannot give them.  (The fig7 ``b0 = -5.22`` and ``--fix M=1e308`` cases are in
test_hostile_round3.py.)
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from orchestration.cli import main

EQ31 = {"M": 0.1828, "D": 190.154, "K": 119206.85, "T": 0.0336}


def _main(capsys, argv):
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return rc, err


def _rel(a, b):
    return abs(a - b) / abs(b)


@pytest.fixture(scope="module")
def sine_runs(fmu_dir, tmp_path_factory):
    """The sine scenario's 10 Hz and 1 Hz 50 V runs, linear plant and paper plant."""
    out = tmp_path_factory.mktemp("sine")
    for hyst in ("false", "true"):
        for run in ("10Hz-50Vpp", "1Hz-50Vpp"):
            rc = main(["run", "sine", "--run", run, "--set", f"plant.hysteresis={hyst}",
                       "--out", str(out / hyst), "--fmu-dir", str(fmu_dir)])
            assert rc == 0
    return out


def _tester_record(src: Path, dst: Path) -> Path:
    """What the tester did: time, u, x columns copied out of the run's CSV (no provenance)."""
    with open(src, newline="") as fin, open(dst, "w", newline="") as fout:
        w = csv.writer(fout)
        w.writerow(["time", "u", "x"])
        for d in csv.DictReader(fin):
            w.writerow([d["time"], d["reference.y"], d["plant.x"]])
    return dst


def test_sine_scenario_csv_gives_eq31(sine_runs, tmp_path, capsys):
    """Before: D = 130.6 (31 % low), M = 0.156 (14 % low), exit 0 (a held input assumed)."""
    out = tmp_path / "p.json"
    rc, err = _main(capsys, ["identify", "sine", sine_runs / "false" / "sine_10Hz-50Vpp.csv",
                             "-o", out])
    assert rc == 0, err
    p = json.loads(out.read_text())
    for name, value in EQ31.items():
        assert _rel(p[name], value) < 1e-2, (name, p[name])
    assert "warning" not in err and "assumed" not in err, err


def test_tester_record_without_provenance_gets_d_and_says_what_it_assumed(sine_runs, tmp_path,
                                                                        capsys):
    rec = _tester_record(sine_runs / "false" / "sine_10Hz-50Vpp.csv", tmp_path / "sine.csv")
    out = tmp_path / "p.json"
    rc, err = _main(capsys, ["identify", "sine", rec, "-o", out])
    assert rc == 0, err
    assert "input hold foh assumed" in err and "--input-hold" in err, err
    p = json.loads(out.read_text())
    assert _rel(p["D"], EQ31["D"]) < 1e-2 and _rel(p["K"], EQ31["K"]) < 1e-2
    # told what the scenario did, M too
    out2 = tmp_path / "p2.json"
    rc, err = _main(capsys, ["identify", "sine", rec, "-o", out2, "--input-hold",
                             "extrapolated"])
    assert rc == 0, err
    p2 = json.loads(out2.read_text())
    for name, value in EQ31.items():
        assert _rel(p2[name], value) < 1e-2, (name, p2[name])


def test_one_1hz_record_warns_that_it_cannot_give_m(sine_runs, tmp_path, capsys):
    """Before: M = 8.6e-5 kg (2,100x too small), exit 0, no word; the same record of the
    paper plant (hysteresis on).  Now still written (exit 0: D and K are good) with one warning
    line naming M and its 95 % interval, and the intervals in _meta."""
    out = tmp_path / "p.json"
    rc, err = _main(capsys, ["identify", "sine", sine_runs / "true" / "sine_1Hz-50Vpp.csv",
                             "-o", out])
    assert rc == 0, err
    warnings = [ln for ln in err.splitlines() if ln.startswith("pza-cosim identify: warning: ")]
    assert any(ln.startswith("pza-cosim identify: warning: M = ") and "95 % interval" in ln
               for ln in warnings), err
    p = json.loads(out.read_text())
    ident = p["_meta"]["identifiability"]
    assert ident["identified"]["M"] is False
    assert _rel(p["D"], EQ31["D"]) < 1e-2 and _rel(p["K"], EQ31["K"]) < 1e-2


def test_the_10hz_record_does_not_warn(sine_runs, tmp_path, capsys):
    out = tmp_path / "p.json"
    rc, err = _main(capsys, ["identify", "sine", sine_runs / "true" / "sine_10Hz-50Vpp.csv",
                             "-o", out])
    assert rc == 0 and "warning" not in err, err
    assert all(json.loads(out.read_text())["_meta"]["identifiability"]["identified"].values())


def test_fig7_step_refusal_gives_the_readings_command(fmu_dir, tmp_path, capsys):
    """``identify step`` on fig7: b0 = -5.22 is refused (exit 2, nothing written, as before
    this round) and the message now gives the same readings with the paper's S0 = 0, which
    write a file ``run --params`` accepts, with a1 and a2 those of eq. 31 (D/M, K/M)."""
    rc, err = _main(capsys, ["run", "fig7", "--out", tmp_path / "run", "--fmu-dir", fmu_dir])
    assert rc == 0, err
    out = tmp_path / "p.json"
    rc, err = _main(capsys, ["identify", "step", tmp_path / "run" / "fig7_open-loop.csv",
                             "-o", out])
    line = err.strip().splitlines()[-1]
    assert rc == 2 and "'b0'" in line and ">= 0" in line, line
    assert not out.exists()
    cmd = line.split("S0 = 0: pza-cosim ", 1)[1].rstrip(")").split()
    assert cmd[:2] == ["identify", "readings"]
    rc, err = _main(capsys, cmd)
    assert rc == 0, err
    p = json.loads(out.read_text())
    assert p["b0"] == 0.0
    assert _rel(p["a1"], EQ31["D"] / EQ31["M"]) < 1e-3
    assert _rel(p["a2"], EQ31["K"] / EQ31["M"]) < 1e-2
