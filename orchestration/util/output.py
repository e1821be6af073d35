"""Results that are atomic and never lost: output paths checked, files renamed on success,
partial output under a name that says so, one writer per folder.

* :func:`check_out_dir` / :func:`check_out_file`: a path the command can write, of the right
  kind, checked before anything is loaded;
* :func:`atomic_write_text` / :func:`atomic_path`: a file written under a temporary name in its
  folder and renamed over the old one only when complete (``os.replace`` is atomic on POSIX);
* :class:`RunFiles`: one run's ``<stem>.csv`` and ``<stem>.json``.  The run streams to
  ``<stem>.partial.csv`` with a ``<stem>.partial.json`` that says it is unfinished (so a
  killed run leaves a partial result that says so, and never the old provenance beside a new
  CSV); :meth:`RunFiles.commit` renames both over the finished result, :meth:`RunFiles.fail`
  leaves them as partial with the reason in the provenance.  A finished result is only ever
  replaced by another finished one;
* :class:`FolderLock`: an advisory ``fcntl`` lock of an output folder, taken by each command
  that writes into it; a second command into the same folder is refused, naming the process
  that holds it.  A run takes the lock of its own stem too (:class:`RunFiles`), so worker
  processes of one command can write different runs of one folder side by side.
"""
from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import hashlib
import json
import math
import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Dict, Iterator, Mapping, Optional, Union

import numpy as np

from orchestration.util.limits import file_kind

__all__ = ["RunFailed", "WriteFailed", "Interrupted", "write_failed", "clean", "first_nonfinite", "check_finite", "OutputError", "OutputBusy",
           "check_out_dir", "check_out_file", "check_replaceable", "atomic_write_text",
           "atomic_path", "RunFiles", "FolderLock", "LOCK_NAME"]

#: the lock file a command holds in its output folder
LOCK_NAME = ".pza-cosim.lock"


class RunFailed(RuntimeError):
    """A run that did not give a finished result (an FMU error, a NaN recorded): its output
    stays partial; the message names the run and the culprit."""


class WriteFailed(RunFailed):
    """A result that could not be written for want of room or of a working device (disk full,
    quota, I/O error): not bad input (exit 1, as a failed run, not 2); the message names the
    file."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, with what it left: the message says whether a partial output was kept and which
    results are complete (the command prints it and exits 130)."""


#: the errors of a write that found no room or no working device (not the user's input)
_WRITE_ERRNOS = frozenset(e for e in (getattr(errno, n, None) for n in (
    "ENOSPC", "EDQUOT", "EIO", "EFBIG")) if e is not None)


def write_failed(exc: BaseException, path: Union[str, Path, None] = None,
                 label: str = "") -> Optional[WriteFailed]:
    """A :class:`WriteFailed` naming ``path`` when ``exc`` (or an exception it was raised from)
    is an OSError of :data:`_WRITE_ERRNOS`, else None."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, WriteFailed):
            return exc
        if isinstance(exc, OSError) and exc.errno in _WRITE_ERRNOS:
            name = errno.errorcode.get(exc.errno, str(exc.errno))
            where = path if path is not None else exc.filename
            what = f"writing {where}" if where is not None else \
                "a write (of a file or the standard output: the system named none)"
            return WriteFailed(f"{label + ': ' if label else ''}{what} failed: "
                               f"{exc.strerror or exc} ({name})")
        exc = exc.__cause__ or exc.__context__
    return None


def clean(obj):
    """``obj`` made JSON-safe: NaN and infinities become None, numpy scalars Python ones.

    Parameters
    ----------
    obj : object
        Nested dicts, lists and tuples of numbers, strings, booleans and None.

    Returns
    -------
    object
        The same structure (tuples as lists, keys as strings).
    """
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def first_nonfinite(time, columns: Mapping[str, Any]) -> Optional[str]:
    """``"plant.x = nan at t = 1.25 s"`` for the first non-finite value of ``columns`` (name ->
    array, aligned with ``time``), in time order, or None when every value is finite."""
    import numpy as np

    first = None
    for name, col in columns.items():
        col = np.asarray(col)
        if col.dtype.kind != "f":
            continue
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), name, float(col[bad[0]]))
    if first is None:
        return None
    k, name, value = first
    return f"{name} = {value!r} at t = {float(np.asarray(time)[k])!r} s (sample {k})"


def check_finite(data, label: str) -> None:
    """Raise :class:`RunFailed` when a recorded value of ``data`` (a structured array whose
    first field is ``time``) is NaN or infinite, naming the variable and the time."""
    if data is None or not data.dtype.names:
        return
    names = [n for n in data.dtype.names if n != "time"]
    bad = first_nonfinite(data["time"], {n: data[n] for n in names})
    if bad is not None:
        raise RunFailed(f"{label}: recorded {bad}; the result is not a finished one")


class OutputError(ValueError):
    """An output path that cannot be written (a file where a folder is needed, no permission)."""


class OutputBusy(OutputError):
    """Another process is writing into the same output folder or run."""


def _writable_ancestor(path: Path) -> Path:
    p = path
    while not p.exists():
        if p.parent == p:
            break
        p = p.parent
    return p


def check_out_dir(path: Union[str, Path], what: str = "--out") -> Path:
    """``path`` as an output folder: an existing folder or one that can be made, writable.

    Raises :class:`OutputError` naming the path when it is a file, when a file is in the way of
    making it, or when it (or the folder it would be made in) is not writable.  Nothing is made.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what} {p}: is a file, not a folder")
    base = _writable_ancestor(p)
    if not base.is_dir():
        raise OutputError(f"{what} {p}: {base} is a file, so the folder cannot be made")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {p}: {base} is not writable")
    return p


def check_replaceable(path: Union[str, Path], what: str = "output") -> Path:
    """Refuse ``path`` as the target of a write unless it is missing, a regular file or a
    symbolic link (which is replaced by a new file, never written through: the rename of
    :func:`atomic_path` replaces the link itself).  A device, a FIFO, a socket or a folder at
    an output path is not the project's to replace: :class:`OutputError` naming the path.

    The one rule of every output file of pza-cosim; :func:`check_out_file` applies it before
    a command starts, :func:`atomic_path` and :meth:`RunFiles.commit` again just before the
    rename (the path may have changed in between)."""
    p = Path(path)
    try:
        st = os.lstat(p)
    except (FileNotFoundError, NotADirectoryError):  # (a file in the way: said by the caller)
        return p
    except OSError as exc:
        raise OutputError(f"{what} {p}: cannot be examined ({exc.strerror})") from None
    if stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode):
        return p
    raise OutputError(f"{what} {p}: is {file_kind(st.st_mode)}, not a regular file; pza-cosim "
                      "writes only regular files and replaces nothing else")


def check_out_file(path: Union[str, Path], what: str = "-o") -> Path:
    """``path`` as an output file: missing, a regular file or a symbolic link (replaced by a
    new file, never written through); not a folder, a device, a FIFO or a socket; its folder
    writable or makeable."""
    p = Path(path)
    if str(path).endswith(("/", os.sep)) or (p.is_dir() and not p.is_symlink()):
        raise OutputError(f"{what} {p}: is a folder, not a file")
    check_replaceable(p, what)
    if p.exists() and not os.access(p, os.W_OK) and not os.access(p.parent, os.W_OK):
        raise OutputError(f"{what} {p}: is not writable")
    check_out_dir(p.parent, what=f"{what} {p}: folder")
    return p


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: the mode of a new file under this process's umask (what ``open(path, "w")`` would give)
_FILE_MODE = 0o666 & ~_umask()


@contextmanager
def atomic_path(path: Union[str, Path]) -> Iterator[Path]:
    """A temporary path beside ``path``; renamed to ``path`` when the block ends normally,
    removed when it raises.  For writers that want a file name (``savefig``, ``np.savetxt``)."""
    path = Path(path)
    check_replaceable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}",
                                   dir=path.parent)
    except OSError as exc:  # no room even for an empty file: the line names the result, not
        failed = write_failed(exc, path)  # the temporary name it was never given
        if failed is None:
            raise
        raise failed from exc
    os.close(fd)
    os.chmod(tmp, _FILE_MODE)  # mkstemp makes 0600; a result file gets the mode open() gives
    try:
        yield Path(tmp)
        check_replaceable(path)  # again: it may have been made while the file was written
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        failed = write_failed(exc, path)  # a full disk names the file it could not write
        if failed is not None and failed is not exc:
            raise failed from exc
        raise


def atomic_write_text(path: Union[str, Path], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file and a rename."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def _lock(path: Path, what: str) -> int:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        holder = ""
        try:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip()
        except OSError:
            pass
        os.close(fd)
        if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            raise OutputBusy(f"{what} is being written by another process"
                             f"{' (' + holder + ')' if holder else ''}; wait for it to "
                             "finish or use another --out folder") from None
        raise
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}".encode(), 0)
    except OSError as exc:  # a full disk: a write carries no file name, the line needs one
        os.close(fd)
        failed = write_failed(exc, path)
        if failed is None:
            raise
        raise failed from exc
    return fd


def _unlock(fd: Optional[int]) -> None:
    if fd is None:
        return
    try:
        os.ftruncate(fd, 0)
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


class FolderLock:
    """``with FolderLock(out):`` one command at a time writes into ``out`` (made if missing);
    a second one gets :class:`OutputBusy` at once, never an interleaved file."""

    def __init__(self, folder: Union[str, Path]):
        self.folder = Path(folder)
        self._fd: Optional[int] = None

    def __enter__(self) -> "FolderLock":
        self._made = not self.folder.exists()
        self.folder.mkdir(parents=True, exist_ok=True)
        self._fd = _lock(self.folder / LOCK_NAME, f"output folder {self.folder}")
        return self

    def __exit__(self, *exc) -> None:
        fd, self._fd = self._fd, None
        _unlock(fd)
        if self._made:  # a command that failed before writing leaves no empty folder behind
            try:
                if [p.name for p in self.folder.iterdir()] == [LOCK_NAME]:
                    (self.folder / LOCK_NAME).unlink()
                    self.folder.rmdir()
            except OSError:
                pass


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class RunFiles:
    """The files of one run, ``<folder>/<stem>.csv`` and ``<stem>.json``, written atomically.

    Use :attr:`partial_csv` as the run's ``csv_path`` (the master writes the provenance beside
    it, at ``<stem>.partial.json``), then :meth:`commit` or :meth:`fail`::

        files = RunFiles(out, "fig11_MIMC").begin()
        try:
            result = simulate(..., csv_path=files.partial_csv)
        except BaseException as exc:
            files.fail(f"{type(exc).__name__}: {exc}")
            raise
        files.commit(result.provenance) if result.verdict != "error" else files.fail(...)
    """

    def __init__(self, folder: Union[str, Path], stem: str):
        self.folder = Path(folder)
        self.stem = stem
        self.csv = self.folder / f"{stem}.csv"
        self.json = self.folder / f"{stem}.json"
        self.partial_csv = self.folder / f"{stem}.partial.csv"
        self.partial_json = self.folder / f"{stem}.partial.json"
        self._fd: Optional[int] = None

    def begin(self) -> "RunFiles":
        """Take the run's lock, and say in ``<stem>.partial.json`` that a run is under way."""
        self.folder.mkdir(parents=True, exist_ok=True)
        self._fd = _lock(self.folder / f".{self.stem}.lock", f"run {self.csv}")
        try:
            for p in (self.partial_csv, self.partial_json):
                p.unlink(missing_ok=True)
            atomic_write_text(self.partial_json, json.dumps({
                "partial": True, "pid": os.getpid(), "started": _now(),
                "why": f"the run has not finished: it is still running (process "
                       f"{os.getpid()}) or was killed"}, indent=2) + "\n")
        except BaseException:
            self._release()
            raise
        return self

    def _release(self) -> None:
        fd, self._fd = self._fd, None
        _unlock(fd)

    def _provenance(self, provenance: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
        if provenance is not None:
            return dict(provenance)
        try:
            return json.loads(self.partial_json.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}

    def commit(self, provenance: Optional[Mapping[str, Any]] = None) -> Path:
        """The run finished: rename its CSV and provenance over the finished result; return
        the CSV path.  The provenance gets the CSV's SHA-256, so that the pair can be checked."""
        try:
            prov = self._provenance(provenance)
            prov["partial"] = False
            prov["csv_sha256"] = _sha256(self.partial_csv)
            text = json.dumps(prov, indent=2, default=str) + "\n"
            with atomic_path(self.json) as tmp_json:
                tmp_json.write_text(text, encoding="utf-8")
                # the CSV first: a kill between the two renames leaves a new CSV whose
                # SHA-256 is not the old provenance's, which a reader can tell
                check_replaceable(self.csv)
                os.replace(self.partial_csv, self.csv)
            self.partial_json.unlink(missing_ok=True)
        finally:
            self._release()
        return self.csv

    def fail(self, why: str, provenance: Optional[Mapping[str, Any]] = None) -> Path:
        """The run did not finish: keep ``<stem>.partial.csv`` (if any) with a provenance that
        says why; the finished result, if there is one, is left as it was."""
        try:
            prov = self._provenance(provenance)
            prov.update(partial=True, why=why, ended=_now())
            text = json.dumps(prov, indent=2, default=str) + "\n"
            try:
                atomic_write_text(self.partial_json, text)
            except (OSError, WriteFailed):  # no room for a second file (disk full)
                self._fail_in_place(text)
        finally:
            self._release()
        return self.partial_csv

    def _fail_in_place(self, text: str) -> None:
        """No room for a temporary file (disk full): overwrite ``<stem>.partial.json`` in
        place (truncating frees its block first); if even that fails, remove it, so that no
        file is left saying the run is still running."""
        try:
            with open(self.partial_json, "w", encoding="utf-8") as fh:
                fh.write(text)
        except OSError:
            try:
                self.partial_json.unlink(missing_ok=True)
            except OSError:
                pass
