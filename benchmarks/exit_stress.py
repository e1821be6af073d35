"""Exit statuses of many short co-simulation processes, two at a time (docs/fmus.md).

The FMUs used to corrupt the heap at process exit now and then ("corrupted double-linked
list", exit 134).  This runs N processes of each kind, two at a time, and counts the exit
statuses:

* ``pza-cosim run FILE.ssp`` (this project's master, in this environment);
* the minimal fmpy master of tests/clean_host/run_ssp_fmpy.py in a clean venv (fmpy, numpy,
  scipy, libcosimpy; no pza-cosim), if ``--clean-python`` names its python;
* the C host of tests/native/c_host.c (no Python in the process, empty environment).

Run: ``python benchmarks/exit_stress.py [--runs 100] [--clean-python PATH] [--fmu-dir fmus]``.
"""
from __future__ import annotations

import argparse
import collections
import json
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _count(commands, env=None, cwd=None):
    def one(cmd):
        return subprocess.run(cmd, capture_output=True, env=env, cwd=cwd).returncode

    t0 = time.perf_counter()
    with ThreadPoolExecutor(2) as pool:
        codes = list(pool.map(one, commands))
    return dict(collections.Counter(codes)), time.perf_counter() - t0


def main(argv=None):
    import fmpy
    from fmpy import read_model_description

    from orchestration.engine.ssp import export_ssp
    from orchestration.paper import scenarios as sc

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--clean-python", help="python of a clean venv (fmpy, numpy, scipy)")
    ap.add_argument("--fmu-dir", default=str(ROOT / "fmus"))
    args = ap.parse_args(argv)
    fmu_dir = Path(args.fmu_dir)
    work = Path(tempfile.mkdtemp(prefix="pza_exit_stress_"))
    try:
        ssp = export_ssp(sc.get("fig11").system("MIMC"), work / "fig11_MIMC.ssp", 0.01, 1.0,
                         fmu_dir=fmu_dir)
        rows = []
        cli = [sys.executable, "-m", "orchestration.cli", "run", str(ssp), "--out",
               str(work / "out")]
        rows.append(("pza-cosim run FILE.ssp", *_count([cli] * args.runs, cwd=work)))
        if args.clean_python:
            jobs = work / "jobs.json"
            jobs.write_text(json.dumps([{"ssp": str(ssp), "stop": 1.0, "step": 0.01,
                                         "names": ["plant.x"]}]))
            cmd = [args.clean_python, str(ROOT / "tests" / "clean_host" / "run_ssp_fmpy.py"),
                   str(jobs)]
            rows.append(("minimal fmpy master, clean venv", *_count([cmd] * args.runs,
                                                                    cwd=work)))
        cc = shutil.which("cc") or shutil.which("gcc")
        if cc:
            host = work / "c_host"
            subprocess.run([cc, "-O1", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                            str(ROOT / "tests" / "native" / "c_host.c"), "-o", str(host),
                            "-ldl"], check=True)
            fmus = []
            for model in ("PiezoActuator", "MIMCController"):
                md = read_model_description(str(fmu_dir / f"{model}.fmu"))
                with zipfile.ZipFile(fmu_dir / f"{model}.fmu") as zf:
                    zf.extractall(work / model)
                for so in (work / model / "binaries" / "linux64").glob("*.so"):
                    so.chmod(0o755)
                fmus += [str(work / model), md.coSimulation.modelIdentifier, md.guid]
            rows.append(("C host, 2 FMUs, empty environment",
                         *_count([[str(host), "100", *fmus]] * args.runs, env={})))
        print(f"{'host':<40} {'runs':>5}  exit statuses        wall [s]")
        for name, codes, wall in rows:
            print(f"{name:<40} {sum(codes.values()):>5}  {json.dumps(codes):<20} {wall:8.1f}")
        return 0 if all(set(codes) == {0} for _, codes, _ in rows) else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
