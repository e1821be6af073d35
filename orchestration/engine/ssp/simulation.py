"""Running an SSP system: :func:`run_ssp` and the command line's ``run FILE.ssp``."""
from __future__ import annotations

import hashlib
import re
import shutil
from pathlib import Path
from typing import Optional, Union

from orchestration.engine.ssp.common import SSPError
from orchestration.engine.ssp.read import load_ssp
from orchestration.util.limits import LimitError
from orchestration.util.limits import check_times
from orchestration.engine.master import simulate
from orchestration.util.output import RunFailed
from orchestration.util.output import RunFiles
from orchestration.util.output import check_finite
from orchestration.util.output import FolderLock
from orchestration.util.output import check_out_dir


def run_ssp(path: Union[str, Path], out: Union[str, Path, None] = None,
            step: Optional[float] = None, stop_time: Optional[float] = None,
            algorithm: Optional[str] = None, **kwargs):
    """Load and co-simulate an SSP system; write ``<out>/<name>.csv`` and ``.json``.

    Parameters
    ----------
    path : the ``.ssp`` archive or ``.ssd`` file.
    out : the output folder (None: nothing written).
    step, stop_time : default to the file's experiment; a file without a step needs ``step``.
    algorithm : default the file's (our annotation), else Gauss-Seidel.
    kwargs : passed on to :func:`~orchestration.engine.master.simulate`.

    Returns
    -------
    The :class:`~orchestration.engine.master.Result`.  With ``out``, the CSV and its provenance are
    written atomically (:class:`~orchestration.util.output.RunFiles`): a run that ends in an error or
    records a NaN leaves ``<name>.partial.csv`` and raises nothing here (its verdict says
    ``error``); the extraction folder is removed on every path.
    """
    return _run_loaded(path, load_ssp(path), out, step, stop_time, algorithm, **kwargs)


def _run_loaded(path, loaded, out, step, stop_time, algorithm, **kwargs):
    """:func:`run_ssp` of a system already read by :func:`load_ssp` (its extraction folder is
    removed here, on every path)."""

    system, _, exp = loaded
    files = None
    try:
        try:
            check_times(step, stop_time, exp.start_time)
            h = step if step is not None else exp.step
            stop = stop_time if stop_time is not None else exp.stop_time
            if h is None:
                raise SSPError(f"{path}: the file gives no communication step; pass one "
                               "(--step)")
            if stop is None:
                raise SSPError(f"{path}: the file gives no stop time; pass one (--stop)")
            check_times(h, stop, exp.start_time, step_name="step", stop_name="stop time")
        except LimitError as exc:
            raise SSPError(f"{path}: {exc}") from None
        if out is not None:
            files = RunFiles(Path(out), _safe_name(system.name)).begin()
        result = simulate(system, stop, h, start_time=exp.start_time,
                          algorithm=algorithm or exp.algorithm or "gauss-seidel",
                          csv_path=files and files.partial_csv, **kwargs)
        result.provenance["ssp"] = {"file": str(Path(path).resolve()),
                                    "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest()
                                    if Path(path).is_file() else None}
        if result.verdict != "error":
            try:
                check_finite(result.data, system.name)
            except RunFailed as exc:
                result.verdict, result.error, result.partial = "error", str(exc), True
                result.provenance.update(verdict="error", error=str(exc), partial=True)
        if files is not None:
            if result.verdict == "error":
                result.csv_path = files.fail(result.error, result.provenance)
            else:
                result.csv_path = files.commit(result.provenance)
            files = None
        return result
    except BaseException as exc:
        if files is not None:
            files.fail(f"{type(exc).__name__}: {exc}")
        raise
    finally:
        if exp.workdir is not None:
            shutil.rmtree(exp.workdir, ignore_errors=True)


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name or "")[:120] or "system"


def run_ssp_command(args) -> int:
    """The command line's ``run FILE.ssp|FILE.ssd`` (``args.scenario``, ``out``, ``step``,
    ``stop``, ``algorithm``): writes ``<out>/<system>.csv`` and its provenance ``.json``.

    Exit 0 when the run finished, 1 when it ended in an error (the message names the
    instance and quotes the FMU's log; the output is left partial); bad input raises (the
    command line turns it into a one-line message and exit 2)."""
    import sys


    loaded = load_ssp(args.scenario)  # a bad file is refused before the output folder is made
    try:
        out = check_out_dir(getattr(args, "out", None) or ".")
        lock = FolderLock(out).__enter__()
    except BaseException:
        if loaded[2].workdir is not None:
            shutil.rmtree(loaded[2].workdir, ignore_errors=True)
        raise
    try:
        result = _run_loaded(args.scenario, loaded, out, getattr(args, "step", None),
                             getattr(args, "stop", None), getattr(args, "algorithm", None),
                             progress=getattr(args, "progress", True))
    finally:
        lock.__exit__(None, None, None)
    if result.verdict == "error":
        print(f"pza-cosim run: {result.system.name}: {_one_line(result.error)} (partial output: "
              f"{result.csv_path})", file=sys.stderr)
        return 1
    print(f"{result.system.name}: {result.verdict}, t = {result.end_time!r} s -> "
          f"{result.csv_path}")
    return 0


def _one_line(text: Optional[str]) -> str:
    return " ".join(str(text or "").split())
