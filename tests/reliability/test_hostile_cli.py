"""One error path for users: every bad command line ends in one line naming the culprit.

Each case is a ``pza-cosim`` command line a hostile (or careless) user may type.  It passes
when the command exits non-zero (the expected code: 1 a run failed, 2 bad input), prints no
traceback, ends its stderr with one line that starts ``pza-cosim`` (or argparse's ``error:``)
and names the culprit (the expected words), and, where stated, wrote nothing.  The cases run in
child processes (:func:`hostile.run_cases`): the argument checks share one, the cases that load
FMUs another.
"""
from __future__ import annotations

import os
import zipfile
from pathlib import Path

import pytest

from .hostile import run_cases

#: (id, argv, exit code, words the last stderr line must hold); {t} is a scratch folder,
#: {f} the session's FMU folder.  None as the exit code: argparse's (2)
ARGS = [
    # --- run: steps and stop times
    ("run-step-0", "run fig11 --run MIMC --step 0", 2, ["--step", "0", "> 0"]),
    ("run-step-negative", "run fig11 --run MIMC --step -0.01", 2, ["--step", "-0.01"]),
    ("run-step-nan", "run fig11 --run MIMC --step nan", 2, ["--step", "nan", "finite"]),
    ("run-step-inf", "run fig11 --run MIMC --step inf", 2, ["--step", "inf", "finite"]),
    ("run-step--inf", "run fig11 --run MIMC --step=-inf", 2, ["--step", "-inf"]),
    ("run-step-text", "run fig11 --run MIMC --step fast", None, ["--step", "fast"]),
    ("run-stop-0", "run fig11 --run MIMC --stop 0", 2, ["--stop", "0", "after the start"]),
    ("run-stop-negative", "run fig11 --run MIMC --stop -1", 2, ["--stop", "-1"]),
    ("run-stop-nan", "run fig11 --run MIMC --stop nan", 2, ["--stop", "nan"]),
    ("run-stop-inf", "run fig11 --run MIMC --stop inf", 2, ["--stop", "inf"]),
    ("run-overflow", "run fig11 --run MIMC --stop 1e300 --step 1e-300", 2, ["steps", "limit"]),
    ("run-too-many-steps", "run fig11 --run MIMC --step 1e-12 --stop 1", 2,
     ["1e+12 steps", "limit of 10000000"]),
    ("run-default-stop-tiny-step", "run fig11 --run MIMC --step 1e-9", 2,
     ["the stop time of fig11", "limit"]),
    ("run-step-longer-than-stop", "run fig11 --run MIMC --step 2 --stop 1", 2,
     ["--step = 2.0", "longer than the run"]),
    ("run-step-longer-than-default-stop", "run fig7 --step 1", 2,
     ["longer than the run", "the stop time of fig7"]),
    # --- run: names
    ("run-unknown-scenario", "run fig99", 2, ["fig99"]),
    ("run-unknown-run", "run fig11 --run LQR", 2, ["LQR", "MIMC"]),
    ("run-empty-run", "run fig11 --run=", 2, ["fig11"]),
    ("run-unknown-algorithm", "run fig11 --algorithm rk4", None, ["--algorithm", "rk4"]),
    ("run-input-rates-alone", "run fig11 --run MIMC --input-rates", 2, ["--input-rates"]),
    # --- run: --set and --params
    ("set-no-equals", "run fig11 --run MIMC --set plant.M", 2, ["plant.M", "INSTANCE.PARAM"]),
    ("set-no-dot", "run fig11 --run MIMC --set M=1", 2, ["M=1"]),
    ("set-unknown-instance", "run fig11 --run MIMC --set motor.M=1 --fmu-dir {f}", 2,
     ["motor"]),
    ("set-unknown-parameter", "run fig11 --run MIMC --set plant.mass=1 --fmu-dir {f}", 2,
     ["mass"]),
    ("set-text-for-real", "run fig11 --run MIMC --set plant.M=heavy --fmu-dir {f}", 2,
     ["plant.M", "heavy"]),
    ("set-real-for-integer", "run fig12 --run MIMC --set disturbance.seed=1.5 --fmu-dir {f}",
     2, ["seed", "1.5"]),
    ("set-integer-wraps-32-bits", "run fig12 --run MIMC --set disturbance.seed=4294967301 "
     "--fmu-dir {f}", 2, ["seed", "4294967301", "32 bits"]),
    ("set-integer-below-int32", "run fig12 --run MIMC --set disturbance.seed=-2147483649 "
     "--fmu-dir {f}", 2, ["seed", "-2147483649"]),
    ("set-nan-real", "run fig11 --run MIMC --set plant.M=nan --fmu-dir {f}", 2,
     ["plant.M", "nan", "finite"]),
    ("set-inf-real", "run fig11 --run MIMC --set plant.K=inf --fmu-dir {f}", 2,
     ["plant.K", "inf"]),
    ("set-calculated-parameter", "run fig11 --run MIMC --set controller.Kp=1 --fmu-dir {f}", 2,
     ["controller.Kp", "calculatedParameter"]),
    ("set-output-not-parameter", "run fig11 --run MIMC --set plant.x=1 --fmu-dir {f}", 2,
     ["plant.x"]),
    ("params-missing", "run fig11 --run MIMC --params {t}/nosuch.json", 2,
     ["nosuch.json", "no such file"]),
    ("params-not-json", "run fig11 --run MIMC --params {t}/notjson.json", 2,
     ["notjson.json", "not a JSON"]),
    ("params-a-list", "run fig11 --run MIMC --params {t}/list.json", 2,
     ["list.json", "list"]),
    ("params-nan", "run fig11 --run MIMC --params {t}/nan.json", 2, ["'M'", "finite"]),
    ("params-text", "run fig11 --run MIMC --params {t}/text.json", 2, ["'K'", "finite"]),
    ("params-a-folder", "run fig11 --run MIMC --params {t}/adir", 2, ["adir"]),
    # --- run: output paths
    ("run-out-is-a-file", "run fig11 --run MIMC --out {t}/afile --fmu-dir {f}", 2,
     ["afile", "is a file"]),
    ("run-out-under-a-file", "run fig11 --run MIMC --out {t}/afile/sub --fmu-dir {f}", 2,
     ["afile", "is a file"]),
    # --- run FILE.ssp
    ("ssp-missing", "run {t}/nosuch.ssp", 2, ["nosuch.ssp", "does not exist"]),
    ("ssp-not-a-zip", "run {t}/garbage.ssp", 2, ["garbage.ssp", "not"]),
    ("ssp-a-folder", "run {t}/adir.ssp", 2, ["adir.ssp"]),
    ("ssp-step-0", "run {t}/garbage.ssp --step 0", 2, ["--step", "0"]),
    ("ssp-stop-nan", "run {t}/garbage.ssp --stop nan", 2, ["--stop", "nan"]),
    ("ssd-missing", "run {t}/nosuch.ssd", 2, ["nosuch.ssd"]),
    ("ssd-not-xml", "run {t}/bad.ssd", 2, ["bad.ssd", "not well-formed"]),
    # --- reproduce
    ("reproduce-unknown-scenario", "reproduce --out {t}/R nosuch", 2, ["nosuch"]),
    ("reproduce-step-0", "reproduce --out {t}/R --step 0 fig7", 2, ["--step", "0"]),
    ("reproduce-step-negative", "reproduce --out {t}/R --step=-1 fig7", 2, ["--step", "-1"]),
    ("reproduce-step-text", "reproduce --out {t}/R --step quick fig7", None, ["quick"]),
    ("reproduce-workers-0", "reproduce --out {t}/R --workers 0 fig7", 2, ["--workers", "0"]),
    ("reproduce-out-is-a-file", "reproduce --out {t}/afile fig7", 2, ["afile", "is a file"]),
    # --- export-ssp
    ("export-unknown-scenario", "export-ssp fig99 --run PID -o {t}/x.ssp", 2, ["fig99"]),
    ("export-several-runs", "export-ssp fig17 -o {t}/x.ssp --fmu-dir {f}", 2,
     ["several runs", "--run"]),
    ("export-unknown-run", "export-ssp fig17 --run LQR -o {t}/x.ssp --fmu-dir {f}", 2,
     ["LQR"]),
    ("export-to-a-folder", "export-ssp fig11 --run MIMC -o {t}/adir --fmu-dir {f}", 2,
     ["adir", "is a folder"]),
    ("export-under-a-file", "export-ssp fig11 --run MIMC -o {t}/afile/x.ssp --fmu-dir {f}", 2,
     ["afile", "is a file"]),
    ("export-step-0", "export-ssp fig11 --run MIMC -o {t}/x.ssp --step 0 --fmu-dir {f}", 2,
     ["0", "> 0"]),
    ("export-stop-negative", "export-ssp fig11 --run MIMC -o {t}/x.ssp --stop=-5 "
     "--fmu-dir {f}", 2, ["-5"]),
    ("export-step-longer", "export-ssp fig11 --run MIMC -o {t}/x.ssp --step 100 --stop 1 "
     "--fmu-dir {f}", 2, ["longer than the run"]),
    ("export-no-fmus", "export-ssp fig11 --run MIMC -o {t}/x.ssp --fmu-dir {t}/adir", 2,
     ["does not exist", "pza-cosim build"]),
    # --- identify
    ("identify-out-a-folder", "identify step {t}/good.csv -o {t}/adir", 2,
     ["adir", "is a folder"]),
    ("identify-out-under-a-file", "identify step {t}/good.csv -o {t}/afile/p.json", 2,
     ["afile"]),
    ("identify-missing-record", "identify step {t}/nosuch.csv -o {t}/p.json", 2,
     ["nosuch.csv", "no such file"]),
    ("identify-empty-record", "identify step {t}/empty.csv -o {t}/p.json", 2,
     ["empty.csv", "empty"]),
    ("identify-binary-record", "identify step {t}/binary.csv -o {t}/p.json", 2,
     ["binary.csv"]),
    ("identify-missing-column", "identify step {t}/nox.csv -o {t}/p.json", 2,
     ["nox.csv", "'x'"]),
    ("identify-text-cell", "identify step {t}/text.csv -o {t}/p.json", 2,
     ["text.csv", "line 3"]),
    ("identify-nan-record", "identify step {t}/nan.csv -o {t}/p.json", 2,
     ["nan.csv", "NaN/inf"]),
    ("identify-inf-record", "identify step {t}/inf.csv -o {t}/p.json", 2,
     ["inf.csv", "NaN/inf"]),
    ("identify-step-two-records", "identify step {t}/good.csv {t}/good.csv -o {t}/p.json", 2,
     ["one record"]),
    ("identify-fix-no-equals", "identify sine {t}/good.csv -o {t}/p.json --fix T", 2,
     ["--fix", "'T'"]),
    ("identify-fix-unknown-name", "identify sine {t}/good.csv -o {t}/p.json --fix Q=1", 2,
     ["--fix", "Q=1"]),
    ("identify-fix-zero", "identify sine {t}/good.csv -o {t}/p.json --fix T=0", 2,
     ["--fix", "T=0"]),
    ("identify-fix-text", "identify sine {t}/good.csv -o {t}/p.json --fix T=abc", 2,
     ["--fix", "T=abc"]),
    ("identify-unknown-method", "identify ramp {t}/good.csv -o {t}/p.json", None, ["ramp"]),
    # --- validate (exit 1: a problem found, named)
    ("validate-garbage", "validate {t}/garbage.fmu", 1, ["garbage.fmu", "not an FMU"]),
    ("validate-missing", "validate {t}/nosuch.fmu", 1, ["nosuch.fmu", "no such file"]),
    ("validate-a-folder", "validate {t}/adir.fmu", 1, ["adir.fmu", "a folder"]),
    ("validate-empty-zip", "validate {t}/empty.fmu", 1, ["empty.fmu"]),
    ("validate-zip-without-md", "validate {t}/nomd.fmu", 1, ["nomd.fmu"]),
    ("validate-truncated-fmu", "validate {t}/truncated.fmu", 1, ["truncated.fmu"]),
    ("validate-unknown-model", "validate NoSuchModel --dir {f}", 1, ["NoSuchModel"]),
    # --- sweep
    ("sweep-grid-malformed", "sweep fig11 --run MIMC --grid plant.M --out {t}/S", 2,
     ["--grid", "plant.M"]),
    ("sweep-grid-two-colons", "sweep fig11 --run MIMC --grid plant.M=1:2 --out {t}/S", 2,
     ["START:STOP:NUM"]),
    ("sweep-grid-num-0", "sweep fig11 --run MIMC --grid plant.M=1:2:0 --out {t}/S", 2,
     ["NUM", ">= 1"]),
    ("sweep-grid-num-huge", "sweep fig11 --run MIMC --grid plant.M=1:2:1000000000 "
     "--out {t}/S", 2, ["1000000000", "limit"]),
    ("sweep-grid-product-huge", "sweep fig11 --run MIMC --grid plant.M=1:2:20000 "
     "--grid plant.K=1:2:20000 --out {t}/S", 2, ["400000000 points", "limit"]),
    ("sweep-grid-nan", "sweep fig11 --run MIMC --grid plant.M=nan:1:3 --out {t}/S", 2,
     ["finite"]),
    ("sweep-grid-list-inf", "sweep fig11 --run MIMC --grid plant.M=1,inf --out {t}/S", 2,
     ["inf", "not finite"]),
    ("sweep-grid-no-values", "sweep fig11 --run MIMC --grid plant.M=, --out {t}/S", 2,
     ["no values"]),
    ("sweep-grid-twice", "sweep fig11 --run MIMC --grid plant.M=1,2 --grid plant.M=3,4 "
     "--out {t}/S", 2, ["swept twice"]),
    ("sweep-set-and-grid", "sweep fig11 --run MIMC --set plant.M=1 --grid plant.M=1,2 "
     "--out {t}/S --fmu-dir {f}", 2, ["plant.M", "fixed", "swept"]),
    ("sweep-range-bad", "sweep fig11 --run MIMC --range plant.M=2:1 --samples 3 --out {t}/S",
     2, ["--range", "LOW <= HIGH"]),
    ("sweep-range-no-samples", "sweep fig11 --run MIMC --range plant.M=1:2 --out {t}/S", 2,
     ["--samples"]),
    ("sweep-samples-huge", "sweep fig11 --run MIMC --range plant.M=1:2 --samples 100000000 "
     "--out {t}/S", 2, ["100000000", "limit"]),
    ("sweep-nothing-swept", "sweep fig11 --run MIMC --out {t}/S --fmu-dir {f}", 2,
     ["at least one swept parameter"]),
    ("sweep-step-0", "sweep fig11 --run MIMC --grid plant.M=1,2 --step 0 --out {t}/S", 2,
     ["--step", "0"]),
    ("sweep-stop-negative", "sweep fig11 --run MIMC --grid plant.M=1,2 --stop=-1 --out {t}/S",
     2, ["--stop", "-1"]),
    ("sweep-step-longer", "sweep fig11 --run MIMC --grid plant.M=1,2 --step 5 --stop 1 "
     "--out {t}/S --fmu-dir {f}", 2, ["longer than the run"]),
    ("sweep-unknown-scenario", "sweep fig99 --run MIMC --grid plant.M=1,2 --out {t}/S "
     "--fmu-dir {f}", 2, ["fig99"]),
    ("sweep-unknown-run", "sweep fig11 --run LQR --grid plant.M=1,2 --out {t}/S --fmu-dir {f}",
     2, ["LQR"]),
    ("sweep-typo-parameter", "sweep fig11 --run MIMC --grid plant.mass=1,2 --out {t}/S "
     "--fmu-dir {f} --workers 0", 2, ["mass"]),
    ("sweep-text-for-real", "sweep fig11 --run MIMC --grid plant.M=a,b --out {t}/S "
     "--fmu-dir {f} --workers 0", 2, ["plant.M"]),
    ("sweep-out-is-a-file", "sweep fig11 --run MIMC --grid plant.M=1,2 --out {t}/afile "
     "--fmu-dir {f}", 2, ["afile", "is a file"]),
    ("sweep-limit-negative", "sweep fig11 --run MIMC --grid plant.M=1,2 --limit=-1 "
     "--out {t}/S", 2, ["--limit"]),
    ("sweep-growth-nan", "sweep fig11 --run MIMC --grid plant.M=1,2 --growth nan --out {t}/S",
     2, ["--growth", "nan"]),
    ("sweep-workers-negative", "sweep fig11 --run MIMC --grid plant.M=1,2 --workers=-1 "
     "--out {t}/S", 2, ["--workers"]),
    ("sweep-no-run", "sweep fig11 --grid plant.M=1,2 --out {t}/S", None, ["--run"]),
    # --- build, bench, top level
    ("build-unknown-model", "build NoSuchModel --out {t}/B", 2, ["NoSuchModel"]),
    ("build-out-is-a-file", "build Sum --out {t}/afile", 2, ["afile", "is a file"]),
    ("bench-out-a-folder", "bench --out {t}/adir", 2, ["adir", "is a folder"]),
    ("no-command", "", None, ["COMMAND"]),
    ("unknown-command", "simulate fig11", None, ["simulate"]),
]

#: cases that load and run FMUs: the FMU's own reason reaches the user
RUNS = [
    ("fmu-rejects-M-negative", "run fig11 --run MIMC --stop 0.05 --step 0.01 --set plant.M=-1 "
     "--fmu-dir {f} --out {t}/O1", 1, ["plant", "'M' = -1.0", "must be >= 0"]),
    ("fmu-rejects-alpha-negative", "run fig11 --run MIMC --stop 0.05 --step 0.01 "
     "--set controller.alpha=-2 --fmu-dir {f} --out {t}/O2", 1, ["controller", "'alpha'"]),
    ("fmu-rejects-delay-negative", "run fig15 --run MIMC --stop 0.05 --step 0.01 "
     "--set delay.delay=-1 --fmu-dir {f} --out {t}/O3", 1, ["delay", "'delay' = -1.0"]),
    ("fmu-rejects-filter-order", "run fig11 --run IMC --stop 0.05 --step 0.01 "
     "--set controller.filter_order=1 --fmu-dir {f} --out {t}/O4", 1,
     ["controller", "filter_order"]),
    ("fmu-rejects-pid-limits", "run fig11 --run PID --stop 0.05 --step 0.01 "
     "--set controller.u_min=1 --set controller.u_max=-1 --fmu-dir {f} --out {t}/O5", 1,
     ["controller", "u_min"]),
    ("reference-diverges", "run fig11 --run MIMC --stop 0.05 --step 0.01 --set plant.T=1e308 "
     "--fmu-dir {f} --out {t}/O6", 1, ["reference of fig11/MIMC", "output.y = nan", "t = "]),
    ("fmus-missing", "run fig11 --run MIMC --stop 0.05 --step 0.01 --fmu-dir {t}/adir "
     "--out {t}/O7", 2, ["does not exist"]),
    ("fmu-garbage-file", "run fig11 --run MIMC --stop 0.05 --step 0.01 --fmu-dir {t}/badfmus "
     "--out {t}/O8", 2, ["badfmus/", ".fmu: not a readable FMU"]),
]


def _write_inputs(t: Path, fmu_dir: Path) -> None:
    (t / "afile").write_text("a file, not a folder\n")
    (t / "adir").mkdir()
    (t / "adir.fmu").mkdir()
    (t / "adir.ssp").mkdir()
    (t / "garbage.ssp").write_bytes(b"this is not a zip archive\n")
    (t / "garbage.fmu").write_bytes(os.urandom(2048))
    (t / "bad.ssd").write_text("<ssd:SystemStructureDescription <<<")
    with zipfile.ZipFile(t / "empty.fmu", "w"):
        pass
    with zipfile.ZipFile(t / "nomd.fmu", "w") as zf:
        zf.writestr("resources/readme.txt", "no model description")
    data = (fmu_dir / "Sum.fmu").read_bytes()
    (t / "truncated.fmu").write_bytes(data[: len(data) // 2])
    bad = t / "badfmus"
    bad.mkdir()
    for name in ("PiezoActuator", "MIMCController", "SignalSource", "Sum"):
        (bad / f"{name}.fmu").write_bytes(b"PK\x03\x04 not really a zip")
    (t / "notjson.json").write_text("{not json")
    (t / "list.json").write_text("[1, 2]")
    (t / "nan.json").write_text('{"M": NaN}')
    (t / "text.json").write_text('{"K": "stiff"}')
    rows = "\n".join(f"{k * 1e-3!r},{75.0 if k else 0.0},{2e-5 * (1 - 0.9 ** k)!r}"
                     for k in range(200))
    (t / "good.csv").write_text("time,u,x\n" + rows + "\n")
    (t / "empty.csv").write_text("")
    (t / "binary.csv").write_bytes(b"\xff\xfe\x00\x01" * 64)
    (t / "nox.csv").write_text("time,u\n0,0\n")
    (t / "text.csv").write_text("time,u,x\n0,0,0\n0.001,75,abc\n")
    (t / "nan.csv").write_text("time,u,x\n0,0,0\n0.001,75,nan\n0.002,75,1e-6\n")
    (t / "inf.csv").write_text("time,u,x\n0,0,0\n0.001,inf,1e-7\n0.002,75,1e-6\n")


def _argv(text: str, t: Path, f: Path):
    return [a.replace("{t}", str(t)).replace("{f}", str(f)) for a in text.split()] if text \
        else []


@pytest.fixture(scope="module")
def cli_results(fmu_dir, tmp_path_factory):
    t = tmp_path_factory.mktemp("hostile_cli")
    _write_inputs(t, Path(fmu_dir))
    before = {p.name for p in t.iterdir()}

    def cases(table):
        return [{"kind": "cli", "id": i, "argv": _argv(a, t, fmu_dir), "cwd": str(t)}
                for i, a, _, _ in table]

    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        a, r = pool.map(run_cases, [cases(ARGS), cases(RUNS)])
    made = sorted({p.name for p in t.iterdir()} - before)
    return {c["id"]: c for c in a + r}, made, t


def _check(result, rc, words):
    assert not result.get("crashed"), f"crashed: {result.get('stderr_tail')}"
    assert not result["traceback"], "a traceback:\n" + "\n".join(result["stderr"])
    expected = 2 if rc is None else rc
    assert result["rc"] == expected, f"exit {result['rc']}, not {expected}: {result['stderr']}"
    lines = result["stderr"] if rc is not None or result["stderr"] else []
    if rc == 1 and not lines:  # validate: the problems go to stdout, one per line
        lines = result["stdout"].splitlines()
    assert lines, "no message"
    last = lines[-1] if rc != 1 or result["stderr"] else " ".join(lines)
    if rc is None:
        assert "error:" in last, last
    elif result["stderr"]:
        assert last.startswith("pza-cosim"), last
    text = last if result["stderr"] else " ".join(lines)
    for word in words:
        assert word in text, f"the message does not name {word!r}: {text}"


@pytest.mark.parametrize("case_id,rc,words", [pytest.param(i, rc, w, id=i)
                                              for i, _, rc, w in ARGS])
def test_bad_argument_is_one_line_naming_it(cli_results, case_id, rc, words):
    _check(cli_results[0][case_id], rc, words)


def test_bad_arguments_wrote_nothing(cli_results):
    """Checked before anything is written: no output folder, no partial file, no .tmp."""
    made = [m for m in cli_results[1] if not m.startswith("O")]
    assert made == [], made


@pytest.mark.parametrize("case_id,rc,words", [pytest.param(i, rc, w, id=i)
                                              for i, _, rc, w in RUNS])
def test_fmu_error_reaches_the_user_with_its_reason(cli_results, case_id, rc, words):
    r = cli_results[0][case_id]
    _check(r, rc, words)
    assert "unknown error" not in r["stderr"][-1]


#: requests beyond the stated limits (docs/reliability.md): refused at once, not after minutes
LIMIT_CASES = ["run-overflow", "run-too-many-steps", "run-default-stop-tiny-step",
               "sweep-grid-num-huge", "sweep-grid-product-huge", "sweep-samples-huge"]


@pytest.mark.parametrize("case_id", LIMIT_CASES)
def test_limits_are_refused_in_under_a_second(cli_results, case_id):
    r = cli_results[0][case_id]
    assert r["rc"] == 2 and "limit" in r["stderr"][-1]
    assert r["wall_s"] < 1.0, f"{case_id} took {r['wall_s']:.2f} s to be refused"
