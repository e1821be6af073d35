"""Observers: what receives the values sampled at every communication point.

:class:`ArrayRecorder` (NumPy structured array, first field ``time``), :class:`CSVRecorder`
(streams to disk in chunks, repr-exact floats) and :class:`Guard` (stops an unstable run by
raising :class:`Unstable`).
"""
from __future__ import annotations

from operator import itemgetter
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from orchestration.engine.master.execution import Execution, real_reader, typed_reader
from orchestration.engine.system import SystemDescriptionError, csv_unsafe, split_name


class Unstable(Exception):
    """Raised by a guard to stop the run; the verdict becomes ``"unstable"``."""


class Observer:
    """Receives the sampled values at every communication point ``n`` (time ``t``).

    ``row`` holds the values of ``names`` (given to :meth:`start`) in that order.
    """

    def start(self, names: Sequence[str], types: Sequence[str], n_max: int) -> None: ...

    def sample(self, n: int, t: float, row: Sequence) -> None: ...

    def finish(self) -> None: ...


_DTYPES = {"Real": np.float64, "Integer": np.int32, "Enumeration": np.int32, "Boolean": np.bool_}


class ArrayRecorder(Observer):
    """Keeps every sample; :meth:`result` is a structured array, first field ``time``."""

    def start(self, names, types, n_max):
        self.names = list(names)
        self.types = list(types)
        self._buf = np.empty((n_max + 1, len(self.names) + 1), dtype=np.float64)
        self._n = 0

    def sample(self, n, t, row):
        buf = self._buf[self._n]
        buf[0] = t
        buf[1:] = row
        self._n += 1

    def result(self) -> np.ndarray:
        dtype = [("time", np.float64)] + [(name, _DTYPES.get(typ, np.float64))
                                          for name, typ in zip(self.names, self.types)]
        data = np.empty(self._n, dtype=dtype)
        data["time"] = self._buf[:self._n, 0]
        for j, name in enumerate(self.names):
            data[name] = self._buf[:self._n, j + 1]
        return data


def _formatter(typ: str):
    if typ == "Real":
        return float.__repr__
    if typ == "Boolean":
        return lambda v: "1" if v else "0"
    return lambda v: str(int(v))


class CSVRecorder(Observer):
    """Streams the samples to a CSV file in chunks; memory stays flat however long the run.

    Header ``time,<instance>.<variable>,...``; floats written with ``repr`` (shortest string
    that reads back to the same double), so two runs compare bit for bit.

    Parameters
    ----------
    path : str or Path
        The CSV file (its folder is made).
    chunk_rows : int
        Rows buffered between writes.
    """

    def __init__(self, path: Union[str, Path], chunk_rows: int = 4096):
        self.path = Path(path)
        self.chunk_rows = int(chunk_rows)
        self.rows_written = 0
        self.max_buffered = 0
        self._file = None

    def start(self, names, types, n_max):
        for name in names:  # an FMU's variable name with a comma would shift every column
            bad = csv_unsafe(name)
            if bad:
                raise SystemDescriptionError(
                    f"recorded variable {name!r} holds {bad}, which would corrupt the header "
                    f"of {self.path}; leave it out of the recorded variables")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", newline="", encoding="utf-8")
        self._file.write(",".join(["time", *names]) + "\n")
        self._fmts = [_formatter(t) for t in types]
        self._all_real = all(t == "Real" for t in types)
        self._lines: List[str] = []

    def sample(self, n, t, row):
        if self._all_real:
            line = ",".join([float.__repr__(t), *map(float.__repr__, row)])
        else:
            line = ",".join([float.__repr__(t), *[f(v) for f, v in zip(self._fmts, row)]])
        lines = self._lines
        lines.append(line)
        if len(lines) >= self.chunk_rows:
            self.flush()

    def flush(self):
        if self._lines and self._file is not None:
            self.max_buffered = max(self.max_buffered, len(self._lines))
            self._file.write("\n".join(self._lines) + "\n")
            self.rows_written += len(self._lines)
            self._lines = []

    def finish(self):
        if self._file is not None:
            try:
                self.flush()
            finally:  # closed even when the last rows found no room (the error is the caller's)
                f, self._file = self._file, None
                f.close()


class Guard(Observer):
    """Stops the run when a value leaves its bound (or is not finite): verdict ``unstable``.

    ``bounds`` maps ``"instance.variable"`` to the largest allowed absolute value; ``check``
    is a callable ``check(t, values) -> bool | str`` with ``values`` a dict of every sampled
    variable, returning a true value (a string is taken as the reason) to stop.

    Parameters
    ----------
    bounds : mapping of str to float or None
        ``{"instance.variable": largest absolute value}``.
    check : callable or None
        ``check(t, values) -> bool | str``.
    """

    def __init__(self, bounds: Optional[Mapping[str, float]] = None,
                 check: Optional[Callable[[float, Dict[str, Any]], Any]] = None):
        self.bounds = dict(bounds or {})
        self.check = check
        self.reason: Optional[str] = None

    @property
    def needs(self) -> List[str]:
        return list(self.bounds)

    def start(self, names, types, n_max):
        self.names = list(names)
        self._pos = [(self.names.index(name), float(bound), name)
                     for name, bound in self.bounds.items()]

    def sample(self, n, t, row):
        for j, bound, name in self._pos:
            v = row[j]
            if not abs(v) <= bound:  # also catches NaN
                self.reason = f"|{name}| = {abs(v)!r} exceeds {bound!r} at t = {t!r} s"
                raise Unstable(self.reason)
        if self.check is not None:
            verdict = self.check(t, dict(zip(self.names, row)))
            if verdict:
                self.reason = verdict if isinstance(verdict, str) else \
                    f"the stop condition was met at t = {t!r} s"
                raise Unstable(self.reason)


class Sampler:
    """Reads the observed variables at a communication point, grouped per instance: a Real
    group through the instance's :meth:`~orchestration.engine.fmu.FMUInstance.cached_real_reader`
    when it has one (the values the last transfers read, when nothing changed them since)."""

    def __init__(self, execution: Execution, names: Sequence[str]):
        self.names = list(names)
        groups: Dict[Tuple[str, bool], List[Tuple[int, str]]] = {}
        self.types = []
        for j, qualified in enumerate(self.names):
            inst, var = split_name(qualified)
            v = execution.graph.variables[inst][var]
            self.types.append(v.type)
            groups.setdefault((inst, v.type == "Real"), []).append((j, var))
        self.reads = []
        order = []
        for (inst, real), items in groups.items():
            slave = execution.slaves[inst]
            if real:
                vrs = [execution.vr(inst, n) for _, n in items]
                cached = getattr(slave, "cached_real_reader", None)
                self.reads.append(cached(vrs) if cached is not None else
                                  real_reader(slave, vrs))
            else:
                self.reads.append(typed_reader(slave, [n for _, n in items]))
            order.extend(j for j, _ in items)
        # raw position k holds column order[k]: a permutation back to the column order
        inverse = [0] * len(order)
        for k, j in enumerate(order):
            inverse[j] = k
        self.permute = None if inverse == list(range(len(order))) else (
            itemgetter(*inverse) if len(inverse) > 1 else None)

    def __call__(self) -> List:
        raw: List = []
        for read in self.reads:
            raw.extend(read())
        if self.permute is not None:
            return list(self.permute(raw))
        return raw


