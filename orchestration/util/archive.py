"""Zip archives written reproducibly and read safely: shared by the SSP exchange and the build.

* :func:`write_deterministic_zip` writes entries sorted by name with a fixed timestamp, fixed
  permissions and a Unix creator, to a temporary name renamed on success: the same entries give
  the same bytes on any machine, and a failed write never leaves a half archive under the name;
* :func:`safe_extract` checks *every* entry before it extracts any: no absolute paths, no ``..``,
  no links or special files, no name longer than the file system allows, no file and folder of
  the same name, and bounded totals (:data:`MAX_ENTRIES`, :data:`MAX_BYTES`, enforced on the
  bytes actually inflated, not only on what the headers claim).  An archive that breaks a rule
  is refused naming the entry and the rule; a failed extraction removes what it wrote.

Note for the FMU build: ``build._deterministic_repack`` still writes its own zip; it can call
``write_deterministic_zip(dest, entries, mode=lambda n: 0o755 if n.startswith("binaries/") else
0o644)``.  This writer puts the regular-file type bits in the mode as well (as the SSP export
always did), so the FMU archives' bytes would change once (their content GUIDs would not).
"""
from __future__ import annotations

import re
import shutil
import stat
import tempfile
import zipfile
import zlib
from pathlib import Path, PureWindowsPath
from typing import Callable, Mapping, Optional, Type, Union
from orchestration.util.output import atomic_path

__all__ = ["ZIP_DATE", "MAX_ENTRIES", "MAX_BYTES", "MAX_RATIO", "UnsafeArchiveError",
           "write_deterministic_zip", "safe_extract", "check_entries", "extract_fmu",
           "check_archive"]

#: the timestamp of every entry (the earliest a zip can hold): no build date in the bytes
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
#: the most entries an archive may hold (an SSP of this catalogue has 9; an FMU ~30)
MAX_ENTRIES = 10_000
#: the most bytes an extraction may write, all entries together (an SSP of the whole
#: catalogue is ~2 MB; this leaves room for FMUs of other tools with several platforms)
MAX_BYTES = 1 << 30
#: the largest inflation ratio (bytes written / bytes stored) of one entry beyond
#: :data:`RATIO_FROM` bytes: deflate reaches its ~1000:1 on degenerate data (zip bombs);
#: the catalogue's FMUs inflate by 4.6 at most, binaries of other tools by ~3-20
MAX_RATIO = 200
#: entries smaller than this are not held to :data:`MAX_RATIO` (a small file of zeros is fine)
RATIO_FROM = 1 << 20
#: the longest entry name component most file systems take (NAME_MAX of Linux, macOS, NTFS)
_NAME_MAX = 255


class UnsafeArchiveError(ValueError):
    """An archive that would unpack outside its folder or beyond the limits; nothing of it
    is left extracted."""


def write_deterministic_zip(path: Union[str, Path], entries: Mapping[str, bytes], *,
                            mode: Callable[[str], int] = lambda name: 0o644,
                            compress: Callable[[str], bool] = lambda name: True) -> Path:
    """Write ``entries`` (name -> bytes) to the zip ``path`` reproducibly; return the path.

    Parameters
    ----------
    path : the archive to write (its folder must exist); written as ``<path>.tmp`` and renamed.
    entries : the files, by their name in the archive (``/`` separated).
    mode : the Unix permission bits of an entry (default 0o644).
    compress : deflate an entry (True, default) or store it (already compressed data).
    """
    path = Path(path)
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w") as zf:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED if compress(name) else zipfile.ZIP_STORED
            info.external_attr = (stat.S_IFREG | mode(name)) << 16
            info.create_system = 3  # unix, whatever the machine that writes it
            zf.writestr(info, entries[name])
    return path


def _unsafe_reason(info: zipfile.ZipInfo) -> Optional[str]:
    name = info.filename
    if not name or "\x00" in name:
        return "an empty or NUL-containing name"
    if name.startswith(("/", "\\")) or PureWindowsPath(name).drive or \
            re.match(r"^[A-Za-z]:", name):
        return "an absolute path"
    parts = [p for p in re.split(r"[\\/]+", name) if p]
    if ".." in parts:
        return "a '..' component"
    if any(len(p.encode("utf-8", "surrogateescape")) > _NAME_MAX for p in parts):
        return f"a name component longer than {_NAME_MAX} bytes"
    mode = info.external_attr >> 16
    if info.create_system == 3 and stat.S_IFMT(mode) and not (
            stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        return "a link or special file"
    return None


def check_entries(zf: zipfile.ZipFile, root: Path, *, max_entries: int = MAX_ENTRIES,
                  max_bytes: int = MAX_BYTES, error: Type[Exception] = UnsafeArchiveError,
                  label: str = "archive", max_ratio: float = MAX_RATIO) -> None:
    """Check every entry of an open archive against the rules of :func:`safe_extract`."""
    infos = zf.infolist()
    if len(infos) > max_entries:
        raise error(f"{label}: {len(infos)} entries, more than the limit of {max_entries}; "
                    "the archive was not extracted")
    total = 0
    files, folders = set(), set()
    seen = set()
    for info in infos:
        reason = _unsafe_reason(info)
        if reason is None:
            target = (root / info.filename).resolve()
            if target != root and root not in target.parents:
                reason = "a path outside the folder"
        if reason is None:
            parts = [p for p in re.split(r"[\\/]+", info.filename) if p]
            key = "/".join(parts)
            if key in seen:
                reason = "a duplicate name (another entry of the same name)"
            seen.add(key)
            for k in range(1, len(parts)):
                folders.add("/".join(parts[:k]))
            (folders if info.is_dir() else files).add(key)
        if reason is not None:
            raise error(f"{label}: entry {info.filename!r} has {reason}; "
                        "the archive was not extracted")
        total += info.file_size
    clash = sorted(files & folders)
    if clash:
        raise error(f"{label}: entry {clash[0]!r} is both a file and a folder; "
                    "the archive was not extracted")
    if total > max_bytes:
        raise error(f"{label}: its entries add up to {total} bytes, more than the limit of "
                    f"{max_bytes}; the archive was not extracted")
    for info in infos:  # a zip bomb's entry (headers may lie: safe_extract counts again)
        if info.file_size > RATIO_FROM and \
                info.file_size > max_ratio * max(info.compress_size, 1):
            raise error(f"{label}: entry {info.filename!r} has an inflation ratio of "
                        f"{info.file_size / max(info.compress_size, 1):.0f} ({info.file_size} "
                        f"bytes from {info.compress_size}), beyond the limit of {max_ratio}; "
                        "the archive was not extracted")


def safe_extract(archive: Union[str, Path], dest: Union[str, Path], *,
                 max_entries: int = MAX_ENTRIES, max_bytes: int = MAX_BYTES,
                 error: Type[Exception] = UnsafeArchiveError,
                 max_ratio: float = MAX_RATIO) -> Path:
    """Extract ``archive`` into ``dest`` after checking every entry; return ``dest``.

    Parameters
    ----------
    archive : the zip file.
    dest : the folder to extract into (made if missing).
    max_entries, max_bytes : the limits on the entry count and on the bytes written.
    max_ratio : the limit on one entry's inflation ratio (beyond :data:`RATIO_FROM` bytes).
    error : the exception class raised for a refused archive (the SSP reader passes its own).

    Raises ``error`` naming the entry and the rule when one is broken: before anything is
    written for the rules on names, and as soon as the inflated bytes pass ``max_bytes`` (the
    headers may lie), in which case what was written is removed again.
    """
    archive, dest = Path(archive), Path(dest)
    made = not dest.exists()
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise error(f"{archive}: not a readable zip archive ({exc})") from None
    with zf:
        root = dest.resolve()
        check_entries(zf, root, max_entries=max_entries, max_bytes=max_bytes, error=error,
                      label=str(archive), max_ratio=max_ratio)
        dest.mkdir(parents=True, exist_ok=True)
        written = 0
        try:
            for info in zf.infolist():
                target = root / info.filename
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(target, "wb") as out:
                    mine = 0
                    while True:
                        chunk = src.read(1 << 20)
                        if not chunk:
                            break
                        written += len(chunk)
                        mine += len(chunk)
                        if mine > RATIO_FROM and mine > max_ratio * max(info.compress_size, 1):
                            raise error(f"{archive}: entry {info.filename!r} inflates beyond "
                                        f"the ratio limit of {max_ratio}; the extraction was "
                                        "removed")
                        if written > max_bytes:
                            raise error(f"{archive}: entry {info.filename!r} inflates past the "
                                        f"limit of {max_bytes} bytes in all; the extraction "
                                        "was removed")
                        out.write(chunk)
        except BaseException as exc:
            if made:
                shutil.rmtree(dest, ignore_errors=True)
            if isinstance(exc, (zipfile.BadZipFile, OSError, EOFError, zlib.error)):
                raise error(f"{archive}: cannot be extracted ({type(exc).__name__}: {exc})") \
                    from None
            raise
    return dest



def check_archive(archive: Union[str, Path], *, max_entries: int = MAX_ENTRIES,
                  max_bytes: int = MAX_BYTES, max_ratio: float = MAX_RATIO,
                  error: Type[Exception] = UnsafeArchiveError) -> None:
    """The rules of :func:`safe_extract` on the headers of ``archive``, extracting nothing
    (``validate`` refuses an FMU that would not be extracted)."""
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise error(f"{archive}: not a readable zip archive ({exc})") from None
    with zf:
        root = Path(tempfile.gettempdir()).resolve() / "pza_check"
        check_entries(zf, root, max_entries=max_entries, max_bytes=max_bytes, error=error,
                      label=str(archive), max_ratio=max_ratio)


def extract_fmu(fmu: Union[str, Path], *, error: Type[Exception] = UnsafeArchiveError,
                max_entries: int = MAX_ENTRIES, max_bytes: int = MAX_BYTES,
                max_ratio: float = MAX_RATIO) -> str:
    """Extract an FMU into a new temporary folder with the limits of :func:`safe_extract`
    (instead of fmpy's ``extract``, which has none); return the folder.  Nothing is left on
    a refusal."""
    dest = tempfile.mkdtemp(prefix="pza_fmu_")
    try:
        safe_extract(fmu, dest, max_entries=max_entries, max_bytes=max_bytes, error=error,
                     max_ratio=max_ratio)
    except BaseException:
        shutil.rmtree(dest, ignore_errors=True)
        raise
    return dest
