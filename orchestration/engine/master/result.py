"""The result of a run: its data, how it ended, and where it came from."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np

from orchestration.engine.master.observers import CSVRecorder
from orchestration.engine.system import System
from orchestration.util.output import atomic_write_text


def read_csv(path: Union[str, Path]) -> np.ndarray:
    """A CSV written by :class:`~orchestration.engine.master.observers.CSVRecorder`, read back.

    Parameters
    ----------
    path : str or Path
        The CSV file (header ``time,<instance>.<variable>,...``).

    Returns
    -------
    numpy.ndarray
        A structured array of float64 fields, named as in the header.
    """
    path = Path(path)
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    values = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    data = np.empty(values.shape[0], dtype=[(n, np.float64) for n in header])
    for j, n in enumerate(header):
        data[n] = values[:, j]
    return data


class Result:
    """What a run gives: the data, how it ended, and where it came from.

    ``verdict`` is ``"ok"`` (reached the stop time), ``"unstable"`` (a guard stopped it; not an
    error) or ``"error"`` (an FMU error or discard stopped it: ``partial`` is True and ``error``
    holds the message, naming the instance and quoting the FMU's log).

    Parameters
    ----------
    system : System
        The system that ran.
    names : list of str
        The recorded variables (``"instance.variable"``).
    data : numpy.ndarray or None
        The samples (structured array, first field ``time``), or None when only a CSV was kept.
    csv_path : Path or None
        The CSV the samples were streamed to.
    provenance : dict
        What ran, with which FMUs, parameters, algorithm and versions, and how it ended.
    partial, error, exception, verdict, reason, end_time, warnings
        How the run ended (see above); ``end_time`` [s] is the last sampled time.
    """

    def __init__(self, system: System, names: List[str], data: Optional[np.ndarray],
                 csv_path: Optional[Path], provenance: Dict[str, Any], *, partial: bool = False,
                 error: Optional[str] = None, exception: Optional[BaseException] = None,
                 verdict: str = "ok", reason: Optional[str] = None, end_time: float = 0.0,
                 warnings: Sequence[str] = ()):
        self.system = system
        self.names = names
        self.data = data
        self.csv_path = csv_path
        self.provenance = provenance
        self.partial = partial
        self.error = error
        self.exception = exception
        self.verdict = verdict
        self.reason = reason
        self.end_time = end_time
        self.warnings = list(warnings)
        self._loaded: Optional[np.ndarray] = None

    def __repr__(self) -> str:
        n = len(self._array()) if (self.data is not None or self.csv_path) else 0
        return (f"<Result {self.system.name}: {self.verdict}, {n} samples to t={self.end_time!r}"
                f"{', partial' if self.partial else ''}>")

    @property
    def ok(self) -> bool:
        return self.verdict == "ok"

    def _array(self) -> np.ndarray:
        if self.data is not None:
            return self.data
        if self.csv_path is not None:
            if self._loaded is None:
                self._loaded = read_csv(self.csv_path)
            return self._loaded
        raise ValueError("this result kept no data (record_array=False and no csv_path)")

    @property
    def time(self) -> np.ndarray:
        return self._array()["time"]

    def get(self, name: str) -> np.ndarray:
        data = self._array()
        if name not in data.dtype.names:
            raise KeyError(f"'{name}' was not recorded (recorded: {', '.join(self.names)})")
        return data[name]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.get(name)

    def raise_for_error(self) -> "Result":
        if self.exception is not None:
            raise self.exception
        return self

    def to_csv(self, path: Union[str, Path], provenance: bool = True) -> Path:
        """Write the data as CSV (same format as the streaming recorder) and ``<stem>.json``."""
        path = Path(path)
        data = self._array()
        rec = CSVRecorder(path)
        types = [self._type(n) for n in self.names]
        rec.start(self.names, types, len(data))
        cols = [data[n].tolist() for n in self.names]
        for k, t in enumerate(data["time"].tolist()):
            rec.sample(k, t, [c[k] for c in cols])
        rec.finish()
        if provenance:
            self.write_provenance(path.with_suffix(".json"))
        return path

    def _type(self, name: str) -> str:
        kind = self._array().dtype[name].kind
        return {"f": "Real", "i": "Integer", "b": "Boolean"}.get(kind, "Real")

    def write_provenance(self, path: Union[str, Path]) -> Path:
        return atomic_write_text(path, json.dumps(self.provenance, indent=2, default=str) + "\n")

