"""The ``pza-cosim`` command line.

Each command is one ``_cmd_<name>(args) -> int`` function registered in :func:`make_parser`;
the work itself lives in the modules of :mod:`orchestration`, so that the command line stays thin.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import List, Optional

from orchestration import build as _build


def _cmd_build(args) -> int:
    out = Path(args.out)
    models = args.models or _build.available_models()
    missing = [m for m in models if m not in _build.CATALOGUE]
    if missing:
        print(f"pza-cosim build: unknown FMU model(s) {', '.join(missing)}; "
              f"the catalogue has {', '.join(_build.CATALOGUE)}", file=sys.stderr)
        return 2
    for model in models:
        path = _build.build_fmu(model, out)
        print(f"built {path}")
    return 0


def _cmd_validate(args) -> int:
    out = Path(args.dir)
    targets: List[Path] = []
    for item in args.fmus or _build.available_models():
        p = Path(item)
        targets.append(p if p.suffix == ".fmu" else out / f"{item}.fmu")
    bad = 0
    for path in targets:
        problems = _build.validate(path)
        if problems:
            bad += 1
            print(f"{path}: {len(problems)} problem(s)")
            for problem in problems:
                print(f"  - {problem}")
        else:
            print(f"{path}: valid")
    return 1 if bad else 0


def _cmd_identify(args) -> int:
    """``identify step|sine``: the paper's section 4 identification; bad data exit 2."""
    import json
    from orchestration import identify as _identify

    try:
        if args.method == "step":
            if len(args.data) != 1:
                raise _identify.IdentificationError(
                    f"identify step takes one record, got {len(args.data)}")
            result = _identify.identify_step(_identify.read_record(args.data[0]),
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
            result = _identify.identify_linear([_identify.read_record(d) for d in args.data],
                                               fix=fix)
    except _identify.IdentificationError as exc:
        print(f"pza-cosim identify: {exc}", file=sys.stderr)
        return 2
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = result.to_json()
    payload["_meta"]["data"] = [str(d) for d in args.data]
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(", ".join(f"{k}={v:.6g}" for k, v in result.parameters().items()) + f" -> {out}")
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pza-cosim",
        description="Piezo actuator control study (Dahl hysteresis, PID / IMC / M-IMC / Smith "
                    "predictor) as FMI 2.0 co-simulation FMUs, and an fmpy master that "
                    "reproduces the paper's experiments.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build", help="build every FMU into fmus/")
    p.add_argument("models", nargs="*", help="model names (default: the whole catalogue)")
    p.add_argument("--out", default=str(_build.DEFAULT_OUT), help="output folder (default: fmus/)")
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("validate", help="validate FMUs with fmpy; non-zero exit on any problem")
    p.add_argument("fmus", nargs="*", help="FMU files or model names (default: all in fmus/)")
    p.add_argument("--dir", default=str(_build.DEFAULT_OUT), help="where model names are looked up")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("identify", help="identify PiezoActuator parameters from measured records "
                                        "(paper section 4; CSV columns time [s], u [V], x [m])")
    p.add_argument("method", choices=("step", "sine"),
                   help="step: Dahl a1, a2, b1, b0 from a step response (eq. 26-28); sine: M, D, "
                        "K, T of eq. 31 by least squares (records of any input: sines, chirp)")
    p.add_argument("data", nargs="+", help="CSV record(s)")
    p.add_argument("-o", "--output", required=True, help="PARAMS.json to write")
    p.add_argument("--readings", choices=("fit", "peaks"), default="fit",
                   help="step: read t1, t2, H1, H2, Hs from a second-order fit of the whole "
                        "record (default) or from the samples' peaks")
    p.add_argument("--b1-units", choices=("um/V", "m/V"), default="um/V",
                   help="step: G_dc unit in b1 = G_dc a2 (default um/V, the paper's and the "
                        "FMU default's convention)")
    p.add_argument("--fix", default="T=0.0336",
                   help="sine: the scale, one of M, D, K, T fixed (default T=0.0336 N/V, eq. 31)")
    p.set_defaults(func=_cmd_identify)

    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("pza-cosim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
