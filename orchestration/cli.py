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
