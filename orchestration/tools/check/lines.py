"""Where a spec's keys are: :class:`SpecError` (file, line, key) and the line scanner."""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

__all__ = ["SpecError", "KeyLines"]


class SpecError(ValueError):
    """A spec that cannot be run: ``path``, ``line`` and ``key`` name where."""

    def __init__(self, message: str, path: Union[str, Path, None] = None,
                 line: Optional[int] = None, key: Optional[str] = None):
        self.message, self.path, self.line, self.key = message, path, line, key
        where = f"{path}" if path is not None else "spec"
        if line is not None:
            where += f":{line}"
        super().__init__(f"{where}: {('key ' + repr(key) + ': ') if key else ''}{message}")


_BARE = r"[A-Za-z0-9_-]+"
_QKEY = r'"(?:[^"\\]|\\.)*"|\'[^\']*\''
_KEY = rf"(?:{_BARE}|{_QKEY})"
_DOTTED = rf"{_KEY}(?:\s*\.\s*{_KEY})*"
_HEADER = re.compile(rf"^\s*(\[\[|\[)\s*({_DOTTED})\s*\]")
_ASSIGN = re.compile(rf"^\s*({_DOTTED})\s*=")
_PART = re.compile(_KEY)


def _key_parts(dotted: str) -> List[str]:
    parts = []
    for m in _PART.finditer(dotted):
        p = m.group(0)
        if p[0] in "\"'":
            p = p[1:-1]
        parts.append(p)
    return parts


class KeyLines:
    """Line numbers of the keys and tables of a TOML text.

    Hand-written because :mod:`tomllib` keeps no positions and ``tomlkit`` (which keeps the
    text) gives no line numbers either; this scanner knows table headers, arrays of tables,
    dotted keys and multi-line values, which is what a spec uses.  A key inside an inline
    table or a multi-line array is given the line of the key that holds it.
    """

    def __init__(self, text: str):
        self.lines: Dict[Tuple[Any, ...], int] = {}
        counts: Dict[Tuple[str, ...], int] = {}
        current: Tuple[Any, ...] = ()
        depth = 0
        ml: Optional[str] = None  # the delimiter of an open multi-line string
        for n, raw in enumerate(text.splitlines(), start=1):
            line = raw
            if ml is not None:
                if ml in line:
                    line = line.split(ml, 1)[1]
                    ml = None
                else:
                    continue
            if depth == 0:
                h = _HEADER.match(line)
                a = None if h else _ASSIGN.match(line)
                if h:
                    parts = _key_parts(h.group(2))
                    path = self._resolve(parts, counts)
                    if h.group(1) == "[[":
                        key = tuple(parts)
                        counts[key] = counts.get(key, 0) + 1
                        path = path + (counts[key] - 1,)
                    current = path
                    self.lines.setdefault(path, n)
                    line = line[h.end():]
                elif a:
                    self.lines.setdefault(current + tuple(_key_parts(a.group(1))), n)
                    line = line[a.end():]
            depth, ml = self._scan(line, depth)

    @staticmethod
    def _resolve(parts: Sequence[str], counts: Mapping[Tuple[str, ...], int]) -> Tuple[Any, ...]:
        """``[system.set]`` after ``[[system]]`` -> ``("system", <last index>, "set")``."""
        path: List[Any] = []
        for i, p in enumerate(parts):
            path.append(p)
            prefix = tuple(parts[:i + 1])
            if i < len(parts) - 1 and prefix in counts:
                path.append(counts[prefix] - 1)
        return tuple(path)

    @staticmethod
    def _scan(text: str, depth: int) -> Tuple[int, Optional[str]]:
        """Bracket depth after ``text`` (strings and comments skipped), and an open
        multi-line string delimiter."""
        i = 0
        while i < len(text):
            c = text[i]
            if c == "#":
                break
            if text.startswith('"""', i) or text.startswith("'''", i):
                delim = text[i:i + 3]
                j = text.find(delim, i + 3)
                if j < 0:
                    return depth, delim
                i = j + 3
                continue
            if c in "\"'":
                j = i + 1
                while j < len(text) and text[j] != c:
                    j += 2 if (c == '"' and text[j] == "\\") else 1
                i = j + 1
                continue
            if c in "[{":
                depth += 1
            elif c in "]}":
                depth = max(0, depth - 1)
            i += 1
        return depth, None

    def line(self, path: Sequence[Any]) -> Optional[int]:
        """The line of ``path`` (e.g. ``("assert", 2, "max")``), else of its nearest parent."""
        path = tuple(path)
        while path:
            if path in self.lines:
                return self.lines[path]
            path = path[:-1]
        return None


class _Where:
    """Makes :class:`SpecError` for one spec file."""

    def __init__(self, path: Path, lines: KeyLines):
        self.path, self.lines = path, lines

    def error(self, message: str, *path: Any) -> SpecError:
        key = next((p for p in reversed(path) if isinstance(p, str)), None)
        if len(path) == 2 and isinstance(path[1], int):
            key = None  # the table itself ([[assert]] #2), not one of its keys
        table = ""
        if len(path) >= 2 and isinstance(path[1], int):
            table = f"[[{path[0]}]] #{path[1] + 1}: "
        return SpecError(table + message, self.path, self.lines.line(path), key)
