"""The ``pza-cosim`` command line.

Each command is one ``_cmd_<name>(args) -> int`` function registered in :func:`make_parser`;
the work itself lives in the modules of :mod:`orchestration`, so that the command line stays thin.
"""
from __future__ import annotations

import argparse
import errno
import math
import os
import select
import shlex
import sys
from pathlib import Path
from typing import List, Optional

from orchestration.util import interrupts, threads
from orchestration.components import build as _build
from orchestration.engine.fmu import FMUError
from orchestration.util.limits import LimitError, check_times
from orchestration.util.output import (FolderLock, Interrupted, OutputError, RunFailed,
                                       check_out_dir, check_out_file, check_replaceable,
                                       write_failed)
from orchestration.engine.system import SystemDescriptionError
from orchestration.components.params import ParamsError, as_overrides, read_params, write_params
from orchestration.identification import step_readings as _ir
from orchestration.identification import fit as _identify
from orchestration.identification import loop as _loop
from orchestration.paper.scenarios import SCENARIOS
from orchestration.tools import report as _report
from orchestration.tools import reproduce as _reproduce
from orchestration.tools import runner as _runner
from orchestration.paper.scenarios import get
from orchestration.engine.master import check_system
from orchestration.engine.master import COUPLINGS
from orchestration.engine.master.coupling import legacy_coupling
from orchestration.engine.master import algorithm_summaries
from orchestration.engine.master import ALGORITHMS
from orchestration.engine.master import algorithm_spec
from orchestration.engine.master import make_algorithm
from orchestration.engine.master.algorithms.base import algorithm_options
from orchestration.engine.master import DEFAULT_FMU_DIR
from orchestration.tools import sweep as _sweep
from orchestration.paper import scenarios as _scenarios
from orchestration.engine import ssp as _ssp
from orchestration.tools.runner import scenario_algorithm
from orchestration.tools import bench as _bench
from orchestration.tools.check import add_command as _add_check_command
from orchestration.paper import presets as _presets


def _cmd_build(args) -> int:
    out = check_out_dir(args.out)
    models = args.models or _build.available_models()
    missing = [m for m in models if m not in _build.SCRIPTS]
    if missing:
        print(f"pza-cosim build: unknown FMU model(s) {', '.join(missing)}; "
              f"the catalogue has {', '.join(_build.SCRIPTS)}", file=sys.stderr)
        return 2
    try:
        versions = _build.parse_fmi_versions(args.fmi)
    except _build.BuildError as exc:
        print(f"pza-cosim build: {exc}", file=sys.stderr)
        return 2
    for fmi in versions:
        dest = _build.fmi_out_dir(out, fmi)
        for model in models:
            path = _build.build_fmu(model, dest, fmi=fmi)
            print(f"built {path}")
    return 0


def _cmd_validate(args) -> int:
    import zipfile

    try:
        versions = _build.parse_fmi_versions(args.fmi)
    except _build.BuildError as exc:
        print(f"pza-cosim validate: {exc}", file=sys.stderr)
        return 2
    targets: List[Path] = []
    for fmi in versions:
        out = _build.fmi_out_dir(Path(args.dir), fmi)
        for item in args.fmus or _build.available_models():
            p = Path(item)
            target = p if p.suffix == ".fmu" else out / f"{item}.fmu"
            if target not in targets:
                targets.append(target)
    bad = 0
    for path in targets:
        if not path.is_file():
            problems = [f"no such file{' (a folder)' if path.is_dir() else ''}"]
        elif not zipfile.is_zipfile(path):
            problems = ["not an FMU (not a zip archive)"]
        else:
            try:
                problems = _build.validate(path)
            except Exception as exc:  # noqa: BLE001 - a broken FMU is a problem, not a crash
                problems = [f"cannot be read: {_one_line(exc)}"]
        if problems:
            bad += 1
            print(f"{path}: {len(problems)} problem(s)")
            for problem in problems:
                print(f"  - {problem}")
        else:
            print(f"{path}: valid")
    return 1 if bad else 0


def _cmd_identify_readings(args) -> int:
    """``identify readings``: eq. 26-28 from the readings of a step response (t1, t2, H1, H2,
    Hs, step, S0), as the paper's eq. 27-28; bad readings exit 2."""

    missing = [f"--{n}" for n in ("t1", "t2", "H1", "H2", "Hs", "step")
               if getattr(args, n) is None]
    try:
        if args.data:
            raise _ir.IdentificationError(f"identify readings takes no record (got "
                                          f"{', '.join(args.data)}); give the readings as options")
        if missing:
            raise _ir.IdentificationError(f"identify readings needs {', '.join(missing)}")
        params = _ir.write_readings_params(args.output, args.t1, args.t2, args.H1, args.H2,
                                           args.Hs, args.step, args.S0, args.pi)
    except _ir.IdentificationError as exc:
        print(f"pza-cosim identify: {exc}", file=sys.stderr)
        return 2
    print(", ".join(f"{k}={params[k]:.10g}" for k in ("a1", "a2", "b1", "b0"))
          + f" -> {args.output}")
    return 0


def _cmd_identify_loop(args) -> int:
    """``identify loop LOOP.csv``: the steady Dahl form (law 1) fitted to a quasi-static x(u)
    record (issue 23 item 6); a record without a loop, or parameters outside PiezoActuator's
    ranges, exit 2 and write nothing."""
    if len(args.data) != 1:
        print(f"pza-cosim identify loop: give one CSV record, got {len(args.data)}",
              file=sys.stderr)
        return 2
    out = check_out_file(args.output)
    try:
        if not args.max_evaluations >= 1:
            raise _loop.LoopError(f"--max-evaluations = {args.max_evaluations!r} is invalid: "
                                  "must be >= 1")
        base = read_params(args.base) if args.base else None
        u, x, ucol, xcol = _loop.read_loop(args.data[0], args.u_column, args.x_column)
        result = _loop.identify_loop_record(u, x, base, max_nfev=args.max_evaluations,
                                            source=str(args.data[0]),
                                            free_offset=args.zero == "free")
        write_params(out, _loop.params_document(result, str(args.data[0]), ucol, xcol))
    except (_loop.LoopError, ParamsError) as exc:
        print(f"pza-cosim identify loop: {exc}", file=sys.stderr)
        return 2
    p = result["parameters"]
    print(", ".join(f"{k}={p[k]:.6g}" for k in _loop.FIT_NAMES) + " (hysteresis_law=1; "
          f"u = {ucol}, x = {xcol}) -> {out}")
    print(f"residual: rms {result['rms_residual']:.3g}, max {result['max_residual']:.3g} of the "
          f"{result['stroke_m'] * 1e6:.4g} um stroke ({result['rms_residual_m'] * 1e9:.3g} nm "
          f"rms); loop width {result['fitted_width']:.2%} fitted, "
          f"{result['measured_width']:.2%} measured; {result['nfev']} evaluations, "
          + ("converged" if result["converged"] else "NOT converged") + f": {result['message']}")
    if not result["converged"]:
        print("pza-cosim identify loop: warning: the fit stopped at --max-evaluations "
              f"{args.max_evaluations} before converging", file=sys.stderr)
    return 0


def _cmd_identify(args) -> int:
    """``identify step|sine|readings|loop``: the paper's section 4 identification, and the
    steady Dahl loop; bad data exit 2."""

    if args.method != "sine" and args.input_hold != "auto":  # not silently ignored
        print(f"pza-cosim identify {args.method}: --input-hold {args.input_hold} applies to "
              f"identify sine only (the step method fits the step response analytically)",
              file=sys.stderr)
        return 2
    if args.method == "readings":
        return _cmd_identify_readings(args)
    if args.method == "loop":
        return _cmd_identify_loop(args)
    if not args.data:
        print(f"pza-cosim identify {args.method}: give the CSV record(s)", file=sys.stderr)
        return 2
    out = check_out_file(args.output)  # before the computation, not after it
    read = _identify.read_record  # refuses NaN/inf, naming the line

    try:
        if args.method == "step":
            if len(args.data) != 1:
                raise _identify.IdentificationError(
                    f"identify step takes one record, got {len(args.data)}")
            result = _identify.identify_step(read(args.data[0]),
                                             method=args.readings, b1_units=args.b1_units)
        else:
            name, _, value = args.fix.partition("=")
            try:
                fix = (name.strip(), float(value))
            except ValueError:
                raise _identify.IdentificationError(
                    f"--fix must be NAME=VALUE with NAME one of M, D, K, T, not {args.fix!r}"
                ) from None
            if fix[0] not in ("M", "D", "K", "T") or not fix[1] > 0:
                raise _identify.IdentificationError(
                    f"--fix must be NAME=VALUE with NAME one of M, D, K, T and VALUE > 0, "
                    f"not {args.fix!r}")
            hold = None if args.input_hold == "auto" else args.input_hold
            result = _identify.identify_linear([read(d) for d in args.data], fix=fix,
                                               input_hold=hold)
    except _identify.IdentificationError as exc:
        print(f"pza-cosim identify: {exc}", file=sys.stderr)
        return 2
    payload = result.to_json()
    payload["_meta"]["data"] = [str(d) for d in args.data]
    if args.method == "sine":
        for rec, h, src in zip(result.records, result.input_holds, result.input_hold_sources):
            if src.startswith("assumed"):
                print(f"pza-cosim identify: note: {rec}: input hold {h} {src}", file=sys.stderr)
    # what the records cannot give (fit.identifiability), also when the file is refused below
    for warning in result.warnings:  # exit 0 when written: the intervals are in _meta
        print(f"pza-cosim identify: warning: {warning}", file=sys.stderr)
    try:
        write_params(out, payload)  # refuses a value outside PiezoActuator's range
    except ParamsError as exc:
        hint = ""
        if args.method == "step" and not result.b0 >= 0:
            # b0 is the fitted curve's initial slope S0: the same readings with the paper's
            # S0 = 0 are one command away
            rd, lf = result.readings, 1e6 if args.b1_units == "um/V" else 1.0
            hint = (f" (b0 is the initial slope S0 of the fitted step response; the paper takes "
                    f"S0 = 0: pza-cosim identify readings --t1 {rd.t1:.10g} --t2 {rd.t2:.10g} "
                    f"--H1 {rd.H1 * lf:.10g} --H2 {rd.H2 * lf:.10g} --Hs {rd.Hs * lf:.10g} --step "
                    f"{rd.step:g} -o {shlex.quote(str(out))})")
        print(f"pza-cosim identify: {exc}{hint}", file=sys.stderr)
        return 2
    print(", ".join(f"{k}={v:.6g}" for k, v in result.parameters().items()) + f" -> {out}")
    return 0


# ---------------------------------------------------------------------- scenarios (section 5)
def _parse_set(items) -> dict:
    """``["plant.M=0.2", "plant.hysteresis=false"]`` -> ``{"plant.M": 0.2, ...}``."""
    out = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        if not sep or "." not in name:
            raise ValueError(f"--set {item!r}: expected INSTANCE.PARAM=VALUE")
        low = text.strip().lower()
        if low in ("true", "false"):
            value = low == "true"
        else:
            try:
                value = int(text)
            except ValueError:
                try:
                    value = float(text)
                except ValueError:
                    value = text
        out[name.strip()] = value
    return out


def _load_plant_params(path) -> dict:
    """``--params PARAMS.json`` -> ``{"plant.M": ..., ...}`` (no file: nothing)."""
    if path is None:
        return {}
    try:
        return as_overrides(read_params(path))
    except ParamsError as exc:
        raise ValueError(f"--params {exc}") from None


def _cmd_list(args) -> int:

    for scn in SCENARIOS.values():
        print(f"{scn.id:6s} {scn.title}  [{scn.paper}; stop {scn.stop_time:g} s, "
              f"step {scn.step:g} s]")
        for run in scn.runs:
            own = ""
            if run.stop_time is not None or run.step is not None:
                own = f"  [stop {scn.stop_of(run.name):g} s, step {scn.step_of(run.name):g} s]"
            print(f"         {run.name}{own}")
    return 0


def _cmd_run(args) -> int:
    """``run SCENARIO`` (or ``run FILE.ssp``): every argument checked before an FMU is loaded;
    each run's files renamed into place when it finishes (:mod:`orchestration.util.output`); exit 1
    when a run ended in an error (its output stays partial), 2 on bad input, 4 when every run
    finished but the guard stopped one as unstable (:data:`EXIT_UNSTABLE`, docs/check.md); the
    last line says which."""

    if str(args.scenario).lower().endswith((".ssp", ".ssd")):
        # an option the SSP run does not apply is refused, never silently ignored: the
        # archive's parameters are its own (.ssv), it has one system and no settling metrics
        ignored = [opt for opt, given in (("--set", args.set), ("--params", args.params),
                                          ("--preset", getattr(args, "preset", None)),
                                          ("--run", args.run), ("--band", args.band))
                   if given is not None]
        if ignored:
            raise ValueError(f"run {args.scenario}: {', '.join(ignored)} "
                             f"{'is' if len(ignored) == 1 else 'are'} not applied to an SSP "
                             "system (its parameters are the archive's .ssv, it has one run "
                             "and no settling metrics); edit the archive or run a scenario")
        check_times(args.step, args.stop)
        # --algorithm, --tolerance, --coupling (or its deprecated --extrapolation) applied (or
        # refused) as for a scenario
        args.algorithm = _algorithm_spec(args, "run")
        return _ssp.run_ssp_command(args)

    algorithm = _algorithm_spec(args, "run")
    scn = get(args.scenario)
    runs = [args.run] if args.run is not None else scn.run_names
    for name in runs:
        scn.run(name)  # KeyError naming the runs
    check_times(args.step, args.stop)
    check_times(scn.step if args.step is None else args.step,
                scn.stop_time if args.stop is None else args.stop,
                step_name="--step" if args.step is not None else f"the step of {scn.id}",
                stop_name="--stop" if args.stop is not None else f"the stop time of {scn.id}")
    overrides = {}
    if getattr(args, "preset", None):  # a named parameter set shipped with the package
        overrides.update(_load_plant_params(_presets.path(args.preset)))
        if any(c.name == "controller" for c in scn.system(runs[0]).components):
            # a preset is a stack: the controller keeps to its voltage range (issue 23)
            lo, hi = _presets.voltage_range(args.preset)
            overrides.update({"controller.u_min": lo, "controller.u_max": hi})
    overrides.update(_load_plant_params(args.params))
    overrides.update(_parse_set(args.set))  # --set wins over --params and --preset
    out = check_out_dir(args.out)
    # every file the runs will rename into place, before any of them runs (a FIFO or a folder
    # at a result path is refused now, not after minutes of simulation)
    for target in [out / "metrics.json", out / f"{scn.id}.png"] + [
            out / f"{scn.id}_{name}{suffix}" for name in runs
            for suffix in (".csv", ".json", "_reference.csv")]:
        check_replaceable(target, "--out")

    for name in runs:  # a bad --set fails here, before any instance or output
        check_system(scn.system(name, overrides), args.fmu_dir)
    results, failed, unstable = {}, [], []
    with FolderLock(out):
        try:
            _run_each(scn, runs, out, args, overrides, algorithm, results, failed, unstable)
        except KeyboardInterrupt as exc:
            # nothing lost: the runs that finished keep their metrics, and the line says
            # what the interrupted one left (a partial, or a complete CSV without metrics)
            what = _one_line(exc) if isinstance(exc, Interrupted) else "interrupted"
            if results:
                _runner.write_metrics(out / "metrics.json", {scn.id: results}, merge=True)
                what += (f"; metrics.json holds the run(s) that finished: "
                         f"{', '.join(results)}")
            raise Interrupted(what) from None
        plot_error = None
        if results:
            # the metrics first (a plot that fails never loses them), then the plot of the
            # runs that finished, drawn aside and renamed into place
            _runner.write_metrics(out / "metrics.json", {scn.id: results}, merge=True)
            import shutil
            import tempfile

            tmp_dir = Path(tempfile.mkdtemp(prefix=".plot-", dir=out))
            try:
                made = _report.plot_scenario(scn, results, tmp_dir)
                os.replace(made, check_replaceable(out / Path(made).name, "--out"))
            except (RunFailed, OutputError):
                raise
            except Exception as exc:  # noqa: BLE001 - a bug of the plot: the results stay
                plot_error = (f"internal error: the plot {out / f'{scn.id}.png'} could not be "
                              f"drawn ({type(exc).__name__}: {_one_line(exc)}); the runs' "
                              "CSVs and metrics.json are written")
            finally:
                shutil.rmtree(tmp_dir, ignore_errors=True)
    if failed:
        if plot_error:
            print(f"pza-cosim run: {plot_error}", file=sys.stderr)
        return 1
    if plot_error:
        print(f"pza-cosim run: {plot_error} (run again with --debug for the traceback)",
              file=sys.stderr)
        return 3
    if unstable:
        for name, guard in unstable:
            at = guard.get("stopped_at")
            print(f"pza-cosim run: {scn.id}/{name} UNSTABLE: stopped by the guard"
                  + (f" at t = {at:g} s" if at is not None else "")
                  + (f" ({guard['reason']})" if guard.get("reason") else "")
                  + f"; exit {EXIT_UNSTABLE}")
        return EXIT_UNSTABLE
    return 0


def _run_each(scn, runs, out, args, overrides, algorithm, results, failed, unstable) -> None:
    """The runs of ``run SCENARIO``, one after the other, into ``results`` (name ->
    RunResult), ``failed`` (names) and ``unstable`` ((name, guard))."""
    for name in runs:
        try:
            info = _runner.run(scn, name, out, step=args.step, stop=args.stop,
                               overrides=overrides, algorithm=algorithm,
                               fmu_dir=args.fmu_dir, progress=not _quiet(args),
                               band=args.band)
        except RunFailed as exc:
            failed.append(name)
            partial = out / f"{scn.id}_{name}.partial.csv"
            print(f"pza-cosim run: {_one_line(exc)}" + (
                f" (partial output: {partial})" if partial.exists() else ""),
                file=sys.stderr)
            continue
        results[name] = info.light()
        m = info.metrics
        if m.get("verdict") == "unstable":
            unstable.append((name, m.get("guard") or {}))
        st = m.get("settling_time")
        ref = info.reference_metrics or {}
        print(f"{scn.id}/{name}: {m['verdict']}, stable={m['stable']}, settling "
              f"{'-' if st is None else f'{st:.3f} s'}, overshoot "
              f"{'-' if m.get('overshoot') is None else format(m['overshoot'], '.2f') + ' %'}"
              f" -> {info.csv}")
        if ref.get("nonfinite"):  # a NaN/inf reference is an error, not a comparison
            failed.append(name)
            print(f"pza-cosim run: {_one_line(ref['error'])}", file=sys.stderr)


#: the exit status of ``run`` when every run finished and the guard stopped one as unstable
EXIT_UNSTABLE = 4


def _cmd_reproduce(args) -> int:

    for sid in args.scenarios or ():
        get(sid)  # KeyError naming the scenarios, before anything runs
    if isinstance(args.step, float):
        check_times(args.step, None)
    if not 1 <= args.workers <= 64:
        raise ValueError(f"--workers = {args.workers} must be between 1 and 64")
    algorithm = _algorithm_spec(args, "reproduce")
    out = check_out_dir(args.out)
    with FolderLock(out):
        done = _reproduce.reproduce(out, workers=args.workers, fmu_dir=args.fmu_dir,
                                 scenarios=args.scenarios or None, step=args.step,
                                 algorithm=algorithm, band=args.band,
                                 progress=not _quiet(args))
    print(f"reproduce: {sum(len(r) for r in done['results'].values())} runs in "
          f"{done['wall_time_s']:.1f} s -> {Path(args.out) / 'report.md'}")
    return 0


def _reproduce_step(text: str):
    if text == "scenario":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither a step in s nor 'scenario'")


def _band(text: str) -> float:
    """``--band PERCENT`` -> the settling band as a fraction (2 -> 0.02)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--band {text!r}: not a number (percent, e.g. 2)")
    if not (0.0 < value < 100.0):
        raise argparse.ArgumentTypeError(f"--band {text!r}: must be a percentage in (0, 100)")
    return value / 100.0


_BAND_HELP = ("settling band in percent of the event size (default 2, as the paper quotes "
              "its settling times)")


def _add_algorithm_options(p, coupling: bool = True, default: str = "gauss-seidel") -> None:
    """``--algorithm`` from the master's registry, ``--tolerance`` and the coupling options."""

    names = algorithm_summaries()
    p.add_argument("--algorithm", default=default, choices=list(names),
                   help=f"the master algorithm (default {default}; listed below)")
    p.add_argument("--tolerance", type=float,
                   help="variable-step: the local error tolerance, relative to each output's "
                        "size (default 1e-4)")
    width = max(map(len, list(names) + list(COUPLINGS))) + 2
    lines = ["algorithms (--algorithm):"] + [f"  {n:{width}s}{line}" for n, line in names.items()]
    if coupling:
        p.add_argument("--coupling", choices=list(COUPLINGS),
                       help="how gauss-seidel, jacobi and refined-step hold the inputs over a "
                            "step (default zoh; listed below)")
        lines += ["", "couplings (--coupling):"] + [f"  {n:{width}s}{line}"
                                                   for n, (_, line) in COUPLINGS.items()]
    p.epilog = "\n".join(([p.epilog, ""] if p.epilog else []) + lines)
    p.formatter_class = argparse.RawDescriptionHelpFormatter


def _algorithm_spec(args, command: str) -> str:
    """The algorithm spec (``NAME[:key=value,...]``) of the parsed options; a bad combination
    is a ValueError naming the options."""
    import math


    name = args.algorithm
    coupling = getattr(args, "coupling", None)
    extrapolation = getattr(args, "extrapolation", None)
    input_rates = getattr(args, "input_rates", False)
    if extrapolation or input_rates:  # the deprecated spelling of --coupling
        if not extrapolation:
            raise ValueError("--input-rates needs --extrapolation linear or quadratic "
                             "(deprecated: give --coupling linear+rates)")
        old = legacy_coupling(extrapolation, input_rates)
        if coupling and coupling != old:
            raise ValueError(f"--coupling {coupling} and --extrapolation/--input-rates "
                             f"({old}) disagree; give one")
        given = " ".join(["--extrapolation", extrapolation] + ["--input-rates"] * input_rates)
        print(f"pza-cosim {command}: {given} is deprecated: give --coupling {old}",
              file=sys.stderr)
        coupling = old
    options = {}
    tol = getattr(args, "tolerance", None)
    if tol is not None:
        if name != "variable-step":
            raise ValueError(f"--tolerance is for --algorithm variable-step, not {name}")
        if not (tol > 0 and math.isfinite(tol)):
            raise ValueError(f"--tolerance {tol!r} must be > 0 and finite")
        options["tolerance"] = float(tol)
    if coupling:
        if "coupling" not in algorithm_options(ALGORITHMS[name]):
            raise ValueError(f"--coupling {coupling} is not an option of {name} (it is of "
                             + ", ".join(n for n, c in ALGORITHMS.items()
                                         if "coupling" in algorithm_options(c)) + ")")
        options["coupling"] = coupling  # an explicit zoh too: it overrides a scenario's
    spec = algorithm_spec(name, **options)
    make_algorithm(spec)  # every error before anything is loaded
    return spec


def _add_scenario_commands(sub) -> None:
    """The subcommands of the paper's section 5: list, run, reproduce."""

    p = sub.add_parser("list", help="list the scenarios (paper section 5) and their runs")
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("run", help="co-simulate one scenario (all runs, or --run NAME)")
    p.add_argument("scenario", help="scenario id (fig7, fig11 ... fig17; see `pza-cosim list`)")
    p.add_argument("--run", help="only this run (default: every run of the scenario)")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    p.add_argument("--step", type=float, help="communication step [s] (default: the scenario's)")
    p.add_argument("--stop", type=float, help="stop time [s] (default: the scenario's)")
    p.add_argument("--set", action="append", metavar="INSTANCE.PARAM=VALUE",
                   help="set a parameter (repeatable), e.g. --set delay.delay=6")
    p.add_argument("--params", metavar="PARAMS.json",
                   help="plant parameters from `pza-cosim identify` (keyed by PiezoActuator "
                        "parameter names; --set overrides them)")
    p.add_argument("--preset", metavar="NAME",
                   help="plant parameters of a preset shipped with the package (e.g. "
                        "realistic_actuator: a 30 um stack with 12 %% hysteresis, see "
                        "orchestration/presets; a closed loop's controller is limited to "
                        "the preset's voltage range, 0-100 V); --params and --set override it")
    _add_algorithm_options(p)
    p.add_argument("--extrapolation", choices=("linear", "quadratic"),
                   help="deprecated: --coupling linear or --coupling quadratic")
    p.add_argument("--input-rates", action="store_true",
                   help="deprecated: with --extrapolation E, --coupling E+rates")
    p.add_argument("--band", type=_band, default=None, metavar="PERCENT", help=_BAND_HELP)
    p.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="where the FMUs are")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("reproduce", help="every paper scenario: report, plots, metrics, CSVs")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--step", type=_reproduce_step,
                   help="communication step [s] of every scenario, or 'scenario' for each "
                        "scenario's own (1 ms for the closed loops); default 20 ms for "
                        "fig11, fig13, fig17 and 10 ms for the other closed loops, the "
                        "scenario's own step for the rest (see docs/performance.md)")
    _add_algorithm_options(p, default="refined-step")
    p.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="where the FMUs are")
    p.add_argument("--band", type=_band, default=None, metavar="PERCENT", help=_BAND_HELP)
    p.add_argument("scenarios", nargs="*", help="only these scenarios (default: all)")
    p.set_defaults(func=_cmd_reproduce)


def _cmd_sweep(args) -> int:
    """``sweep``: a parameter sweep of one scenario run on Dask; DIR/sweep.csv, resumable."""

    check_times(args.step, args.stop)
    grids = [_sweep.parse_grid(g) for g in args.grid or []]
    ranges = [_sweep.parse_range(r) for r in args.range or []]
    if ranges and not args.samples:
        raise _sweep.SweepError("--range needs --samples N")
    if args.samples < 0:
        raise _sweep.SweepError(f"--samples = {args.samples} must be >= 0")
    if args.limit is not None and args.limit < 0:
        raise _sweep.SweepError(f"--limit = {args.limit} must be >= 0")
    if args.workers < 0:
        raise _sweep.SweepError(f"--workers = {args.workers} must be >= 0")
    if args.connect_timeout is not None and not (math.isfinite(args.connect_timeout)
                                                 and args.connect_timeout > 0):
        raise _sweep.SweepError(f"--connect-timeout = {args.connect_timeout!r} must be > 0 "
                                "and finite")
    if not (math.isfinite(args.growth) and args.growth > 0):
        raise _sweep.SweepError(f"--growth = {args.growth!r} must be > 0 and finite")
    _sweep.check_point_count(grids, args.samples if ranges else 0)
    points = _sweep.grid_points(grids) if grids else [{}]
    if ranges:
        samples = _sweep.sample_points(ranges, args.samples, args.seed)
        points = [dict(p, **s) for p in points for s in samples]
    spec = _sweep.SweepSpec(args.scenario, args.run, _parse_set(args.set), stop=args.stop,
                            step=args.step, window=args.window, quiet_from=args.quiet_from,
                            growth=args.growth, fmu_dir=str(Path(args.fmu_dir).resolve()),
                            algorithm=_algorithm_spec(args, "sweep"))
    _sweep.check_sweep(spec, points)  # names, clashes, scenario, FMU variables: nothing written
    out = check_out_dir(args.out)
    with FolderLock(out):
        done = _sweep.sweep(spec, points, out, workers=args.workers,
                            scheduler=args.scheduler, limit=args.limit,
                            progress=not _quiet(args), connect_timeout=args.connect_timeout)
    rows = done["rows"]
    n_err = sum(1 for r in rows if r.get("verdict") == "error")
    n_unst = sum(1 for r in rows if r.get("stable") is False)
    print(f"sweep {args.scenario}/{args.run}: {done['run']} point(s) run, {done['skipped']} "
          f"already done; {len(rows)} row(s), {n_unst} unstable, {n_err} failed, "
          f"{done['wall_time_s']:.1f} s {done['executor']} -> {done['csv']}")
    for plot in done["plots"]:
        print(f"  map: {plot}")
    if rows and n_err == len(rows):
        first = next((r.get("error") for r in rows if r.get("error")), "")
        print(f"pza-cosim sweep: every point failed; the first: {_one_line(first)}",
              file=sys.stderr)
        return 1
    return 0


def _add_sweep_command(sub) -> None:

    p = sub.add_parser("sweep", help="parameter sweep / stability map of one scenario run on "
                                     "Dask (DIR/sweep.csv, resumed on rerun)")
    p.add_argument("scenario", help="scenario id (see `pza-cosim list`)")
    p.add_argument("--run", required=True, help="the run to sweep (e.g. MIMC)")
    p.add_argument("--set", action="append", metavar="INSTANCE.PARAM=VALUE",
                   help="a fixed parameter (repeatable)")
    p.add_argument("--grid", action="append", metavar="INSTANCE.PARAM=START:STOP:NUM",
                   help="swept parameter, linspace START..STOP with NUM values (or V1,V2,...); "
                        "several --grid make the cartesian product")
    p.add_argument("--range", action="append", metavar="INSTANCE.PARAM=LOW:HIGH",
                   help="random parameter, uniform in [LOW, HIGH] (with --samples)")
    p.add_argument("--samples", type=int, default=0, help="number of random samples")
    p.add_argument("--seed", type=int, default=0, help="seed of the random samples (default 0)")
    p.add_argument("--out", required=True, help="output folder (sweep.csv, sweep.json, PNG)")
    p.add_argument("--workers", type=int, default=2,
                   help="local worker processes (default 2, capped by the cores and the "
                        "points); 0: one after the other in this process")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler (tcp://host:port); no cluster is started. "
                        "Its workers need pza-cosim installed and the FMUs at --fmu-dir")
    p.add_argument("--connect-timeout", type=float, metavar="SECONDS",
                   help="seconds to reach the --scheduler and get its handshake (default 10, "
                        "or $PZA_COSIM_CONNECT_TIMEOUT)")
    p.add_argument("--stop", type=float, help="stop time [s] (default: the scenario's)")
    p.add_argument("--step", type=float, help="communication step [s] (default: the scenario's)")
    p.add_argument("--window", help="event window whose metrics are reported (default: the "
                                    "scenario's primary window)")
    p.add_argument("--quiet-from", type=float,
                   help="start of the growth test's tail [s] (default: the scenario's)")
    p.add_argument("--growth", type=float, default=1.1,
                   help="stability: the factor by which the envelope of the tail must grow or "
                        "decay over the tail for a verdict (default 1.1); a rate within that "
                        "margin is undecided and the point is rerun with a tail twice as long "
                        "(up to twice), else reported undecided (no colour on the map)")
    p.add_argument("--limit", type=int, help="run at most this many of the missing points")
    _add_algorithm_options(p)
    p.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="where the FMUs are")
    p.set_defaults(func=_cmd_sweep)


def _cmd_export_ssp(args) -> int:
    """``export-ssp SCENARIO --run NAME -o FILE.ssp``: one run's diagram as an SSP 1.0 archive."""

    scenario = _scenarios.get(args.scenario)
    run = args.run or (scenario.run_names[0] if len(scenario.run_names) == 1 else None)
    if run is None:
        raise KeyError(f"scenario {scenario.id} has several runs; choose one with --run "
                       f"({', '.join(scenario.run_names)})")

    system = scenario.system(run)
    step, stop = check_times(args.step if args.step is not None else scenario.step_of(run),
                             args.stop if args.stop is not None else scenario.stop_of(run))
    out = check_out_file(args.output)
    try:
        fmi = _build.parse_fmi_versions(args.fmi)
    except _build.BuildError as exc:
        raise ValueError(str(exc)) from None
    if len(fmi) != 1:
        raise ValueError(f"--fmi {args.fmi!r}: an archive holds one FMI version, 2 or 3")
    # the FMI 3.0 components are the --fmu-dir's fmi3/ (pza-cosim build --fmi 3)
    fmu_dir = _build.fmi_out_dir(Path(args.fmu_dir), fmi[0])
    # the run's own step and stop time, and the scenario's coupling unless one is chosen
    path = _ssp.export_ssp(system, out, step=step, stop_time=stop, fmu_dir=fmu_dir,
                           algorithm=scenario_algorithm(scenario,
                                                        _algorithm_spec(args, "export-ssp"),
                                                        run=run))
    print(f"exported {system.name} -> {path}")
    return 0


def _cmd_bench(args) -> int:
    """``bench``: master vs bare fmpy loop, vs libcosim, vs the references, per-FMU costs."""

    if args.out:
        check_out_file(args.out, "--out")
    png = args.png or (str(Path(args.out).with_suffix(".png")) if args.out else
                       "out/convergence.png")
    algorithm = _algorithm_spec(args, "bench")
    _bench.run_bench(args.fmu_dir, out=args.out, quick=args.quick,
                     with_convergence=args.convergence, png=png if args.convergence else None,
                     with_variable_step=args.variable_step, algorithm=algorithm)
    return 0


def _add_bench_command(sub) -> None:

    p = sub.add_parser("bench", help="the benchmarks side by side with their references "
                                     "(bare fmpy loop, libcosim, monolithic references, per FMU)")
    p.add_argument("--out", metavar="FILE.json", help="write the figures to this JSON file")
    p.add_argument("--convergence", action="store_true",
                   help="add the order study: max error against the monolithic reference at "
                        "h = 0.1 ... 0.001 s, Jacobi and Gauss-Seidel, with and without input "
                        "extrapolation (log-log PNG)")
    p.add_argument("--png", help="where the convergence plot goes (default: beside --out, "
                                 "else out/convergence.png)")
    p.add_argument("--variable-step", action="store_true",
                   help="add the variable-step master against fixed steps on fig17 (IMC, "
                        "SP-MIMC): max error, FMU sweeps and wall time side by side")
    p.add_argument("--quick", action="store_true", help="short runs (a smoke test of the bench)")
    p.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="where the FMUs are")
    _add_algorithm_options(p)  # of (c), the co-simulations against the references
    p.set_defaults(func=_cmd_bench)


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pza-cosim",
        description="Piezo actuator control study (Dahl hysteresis, PID / IMC / M-IMC / Smith "
                    "predictor) as FMI 2.0 co-simulation FMUs, and an fmpy master that "
                    "reproduces the paper's experiments.",
        epilog="Anywhere on the line: --quiet (no progress on stderr from any command) and "
               "--debug (the traceback of an error).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build", help="build every FMU into fmus/")
    p.add_argument("models", nargs="*", help="model names (default: the whole catalogue)")
    p.add_argument("--out", default=str(_build.DEFAULT_OUT), help="output folder (default: fmus/)")
    p.add_argument("--fmi", default="2", metavar="2|3|2,3",
                   help="FMI version(s): 2 (default) into the output folder, 3 (pythonfmu3, the "
                        "same sources) into its fmi3/")
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("validate", help="validate FMUs with fmpy; non-zero exit on any problem")
    p.add_argument("fmus", nargs="*", help="FMU files or model names (default: all in fmus/)")
    p.add_argument("--dir", default=str(_build.DEFAULT_OUT), help="where model names are looked up")
    p.add_argument("--fmi", default="2", metavar="2|3|2,3",
                   help="the FMI version(s) of the model names: 2 in --dir, 3 in its fmi3/")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("identify", help="identify PiezoActuator parameters from measured records "
                                        "(paper section 4; CSV columns time [s], u [V], x [m])")
    p.add_argument("method", choices=("step", "sine", "readings", "loop"),
                   help="step: Dahl a1, a2, b1, b0 from a step response (eq. 26-28); sine: M, D, "
                        "K, T of eq. 31 by least squares (records of any input: sines, chirp); "
                        "readings: eq. 26-28 from the readings --t1 --t2 --H1 --H2 --Hs --step "
                        "[--S0] [--pi], as the paper's eq. 27-28; loop: the steady Dahl law "
                        "(hysteresis_law 1: T, a1, a2, b1, b0) fitted to a quasi-static x(u) "
                        "record, e.g. the CSV of `pza-cosim run` of a slow open-loop sine "
                        "(docs/compensation.md)")
    p.add_argument("data", nargs="*", help="CSV record(s) (step, sine)")
    for name, what in (("t1", "time of the first peak [s]"), ("t2", "time of the second peak "
                       "[s] (t2 - t1: the period)"), ("H1", "height of the first peak"),
                       ("H2", "height of the second peak"), ("Hs", "steady state"),
                       ("step", "input step [V]")):
        p.add_argument(f"--{name}", type=float, help=f"readings: {what}")
    p.add_argument("--S0", type=float, default=0.0,
                   help="readings: initial slope (default 0, as the paper)")
    p.add_argument("--pi", type=float, default=None,
                   help="readings: the value of pi in eq. 26 (default math.pi; the paper's "
                        "eq. 28 used 3.14)")
    p.add_argument("-o", "--output", required=True, help="PARAMS.json to write")
    p.add_argument("--readings", choices=("fit", "peaks"), default="fit",
                   help="step: read t1, t2, H1, H2, Hs from a second-order fit of the whole "
                        "record (default) or from the samples' peaks")
    p.add_argument("--b1-units", choices=("um/V", "m/V"), default="um/V",
                   help="step: G_dc unit in b1 = G_dc a2 (default um/V, the paper's and the "
                        "FMU default's convention)")
    p.add_argument("--u-column", default=None, metavar="NAME",
                   help="loop: the voltage column [V] (default: the first of "
                        + ", ".join(_loop.U_COLUMNS) + " in the header)")
    p.add_argument("--x-column", default=None, metavar="NAME",
                   help=f"loop: the displacement column [m] (default {_loop.X_COLUMN})")
    p.add_argument("--base", default=None, metavar="PARAMS.json",
                   help="loop: M, D, K, u_p to keep (e.g. from `identify sine`; default the "
                        "paper's)")
    p.add_argument("--zero", choices=("free", "rest"), default="free",
                   help="loop: the record's zero is arbitrary, a sensor's (free: the fit may "
                        "shift x, default), or x = 0 at rest at the first sample, as in a "
                        "`pza-cosim run` record from rest (rest: no shift; what a compensator "
                        "needs, docs/compensation.md)")
    p.add_argument("--max-evaluations", type=int, default=100,
                   help="loop: the fit's largest number of evaluations (default 100)")
    p.add_argument("--fix", default="T=0.0336",
                   help="sine: the scale, one of M, D, K, T fixed (default T=0.0336 N/V, eq. 31)")
    p.add_argument("--input-hold", choices=("auto",) + _identify.INPUT_HOLDS, default="auto",
                   help="sine: how u varied between the samples: zoh held (a DAC, run's default "
                        "coupling), foh linear to the next sample (a continuous drive sampled), "
                        "extrapolated continuing the line through the last two samples (run's "
                        "linear+rates on a backward connection, the sine scenario); auto "
                        "(default): what the JSON beside the CSV says (a run's provenance), "
                        "else foh")
    p.set_defaults(func=_cmd_identify)

    _add_scenario_commands(sub)
    _add_sweep_command(sub)
    _add_bench_command(sub)

    _add_check_command(sub)  # pza-cosim check SPEC.toml (orchestration/tools/check/)
    p = sub.add_parser("export-ssp", help="a scenario run's block diagram as an SSP 1.0 archive "
                                          "(FMUs included)")
    p.add_argument("scenario", help="scenario id (pza-cosim list)")
    p.add_argument("--run", help="run name (required when the scenario has several runs)")
    p.add_argument("-o", "--output", required=True, help="FILE.ssp to write")
    p.add_argument("--step", type=float, help="communication step [s] written to the archive's "
                                              "experiment (default: the scenario's)")
    p.add_argument("--stop", type=float, help="stop time [s] (default: the scenario's)")
    p.add_argument("--fmu-dir", default=str(_build.DEFAULT_OUT),
                   help="where the built FMUs are (default: fmus/)")
    p.add_argument("--fmi", default="2", metavar="2|3",
                   help="the components' FMI version: 2 (default, the FMUs in --fmu-dir) or 3 "
                        "(FMI 3.0, in its fmi3/: pza-cosim build --fmi 3)")
    _add_algorithm_options(p)  # written to the archive as the experiment's annotation
    p.set_defaults(func=_cmd_export_ssp)

    return parser


def _quiet(args) -> bool:
    """``--quiet`` was given (anywhere on the line: :func:`main`)."""
    return bool(getattr(args, "quiet", False))


def _one_line(exc) -> str:
    """An exception (or a text) as one line: a KeyError without its quotes, whitespace joined."""
    if isinstance(exc, KeyError) and exc.args:
        exc = exc.args[0]
    return " ".join(str(exc).split()) or type(exc).__name__


#: what the user gets wrong (exit 2): the message names the culprit
_BAD_INPUT = (SystemDescriptionError, FMUError, LimitError, OutputError, KeyError, ValueError,
              OSError, MemoryError, OverflowError)


def main(argv: Optional[List[str]] = None) -> int:
    """The ``pza-cosim`` command: every error ends in one line on stderr naming the culprit
    and a non-zero exit (1: a run failed, 2: bad input, 3: a bug of pza-cosim, 130:
    interrupted); ``--debug`` (anywhere on the line) shows the traceback as well.

    In the ``pza-cosim`` process itself, a Ctrl-C after the outcome is decided (the output
    flushed) changes nothing: the command ends with its own status and line
    (:func:`orchestration.util.interrupts.ending`)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    # --quiet, like --debug, anywhere on the line: no progress (bars, per-run lines) on
    # stderr from any command; results, warnings and errors are still printed
    quiet = "--quiet" in argv
    argv = [a for a in argv if a not in ("--debug", "--quiet")]
    command = interrupts.is_command()  # not main() called in a test or a notebook
    state = {"prefix": "pza-cosim"}
    try:
        try:
            rc, line = _outcome(argv, quiet, debug, state, command)
        except SystemExit:  # argparse: --help, or its own usage error (two lines, exit 2)
            _flush_stdout()
            if command:
                interrupts.ending()
            raise
    except KeyboardInterrupt:
        # one Ctrl-C raises once: this one landed while an outcome above was being told apart
        rc, line = 130, _interrupted(state["prefix"], None)
    if command:
        interrupts.ending()
    if line:
        print(line, file=sys.stderr)
    return rc


def _interrupted(prefix: str, exc) -> str:
    if isinstance(exc, Interrupted):  # it says what was kept
        return f"{prefix}: {_one_line(exc)}"
    return (f"{prefix}: interrupted (a run in progress, if any, is left as <name>.partial.csv; "
            "finished results are complete)")


def _flush_stdout() -> None:
    """The command's output written out: part of its work, so a Ctrl-C while a full pipe holds
    the flush is an interruption, and a reader that has gone is the command's error, not an
    ``Exception ignored`` traceback from the interpreter's own flush at the end."""
    if sys.stdout is None:  # started with stdout closed (>&-): print() wrote nothing
        return
    try:
        sys.stdout.flush()
    except (BrokenPipeError, ValueError):  # ValueError: stdout was closed
        pass  # the caller's check (_stdout_gone) names a reader that has gone
    except OSError as exc:  # stdout a file on a full disk
        _drop_stdout()
        full = write_failed(exc, "the standard output")
        if full is None:
            raise
        raise full from exc


def _stdout_gone() -> bool:
    """Whether standard output is a pipe whose reader has closed it (``pza-cosim list | head
    -1``: poll(2) reports POLLERR on the write end).  Then stdout is pointed at /dev/null, so
    that what is still buffered cannot raise again when the interpreter flushes it."""
    try:
        fd = sys.stdout.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        gone = any(events & select.POLLERR for _, events in poller.poll(0))
    except (OSError, ValueError, AttributeError):  # no real stdout (a test's capture)
        return False
    if gone:
        _drop_stdout()
    return gone


def _drop_stdout() -> None:
    """Point standard output at /dev/null: what is still buffered in it is dropped there when
    the interpreter flushes it at the end (a reader that has gone, or a full pipe, would
    otherwise raise or block again)."""
    try:
        fd = sys.stdout.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, fd)
        os.close(null)
    except (OSError, ValueError, AttributeError):
        pass


def _pipe_closed(prefix: str) -> str:
    return (f"{prefix}: writing the standard output failed: its reader closed the pipe "
            f"({errno.errorcode[errno.EPIPE]}); the output is cut short")


def _outcome(argv, quiet: bool, debug: bool, state: dict, command: bool):
    """Run the command: its status and its one line for stderr (None: no line)."""
    prefix = state["prefix"]
    stage, rc = "work", 0
    try:
        parser = make_parser()
        args = parser.parse_args(argv)
        args.quiet = quiet
        prefix = state["prefix"] = f"pza-cosim {args.command}"
        interrupts.install()
        threads.limit_blas_threads()  # a process of our own: no spinning BLAS threads
        rc = int(args.func(args) or 0)
        stage = "output"
        _flush_stdout()
        stage = "done"
        if _stdout_gone():
            return 1, _pipe_closed(prefix)
        if command:
            # decided: a Ctrl-C still pending is raised here, in this try
            interrupts.ending()
        return rc, None
    except KeyboardInterrupt as exc:
        if stage == "done":  # the work done, the output complete: a Ctrl-C changes nothing
            return rc, None
        if stage == "output":
            _drop_stdout()  # what is left of it would hold the interpreter's end
            return 130, (f"{prefix}: interrupted while its output was written to stdout (the "
                         "output may be cut short); its work was done")
        return 130, _interrupted(prefix, exc)
    except RunFailed as exc:
        _traceback(debug)
        return 1, f"{prefix}: {_one_line(exc)}"
    except _BAD_INPUT as exc:
        _traceback(debug)
        if isinstance(exc, BrokenPipeError) and _stdout_gone():
            return 1, _pipe_closed(prefix)
        full = write_failed(exc) if isinstance(exc, OSError) else None
        if full is not None:  # a full disk, a quota, an I/O error: not the user's input
            return 1, f"{prefix}: {_one_line(full)}"
        text = _one_line(exc)
        if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in text:
            text = f"{exc.filename}: {text}"
        if isinstance(exc, MemoryError):
            text = f"out of memory ({text}); ask for fewer steps or points"
        return 2, f"{prefix}: {text}"
    except Exception as exc:  # noqa: BLE001 - a bug: still one line, the traceback on --debug
        _traceback(debug)
        return 3, (f"{prefix}: internal error: {type(exc).__name__}: {_one_line(exc)} (run "
                   "again with --debug for the traceback)")


def _traceback(debug: bool) -> None:
    if debug:
        import traceback

        traceback.print_exc()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
