"""Small parsers of text tables that keep line numbers, so every error names its line.

The GCP table, control pairs, ODM's ``gcp_list.txt`` and Metashape's marker CSV are read
with these: non-blank lines with their numbers, the delimiter of a header (comma,
semicolon or tab), one CSV line split, columns found by any of their names, and numbers
parsed with an error that names the file, line and column.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from damwatch.errors import InputFileError

__all__ = ["column_index", "looks_numeric", "numbered_lines", "parse_number", "sniff_delimiter", "split_csv"]


def numbered_lines(path: Path, *, keep_comments: bool = False) -> list[tuple[int, str]]:
    """Non-blank lines with their 1-based numbers; ``#`` lines dropped unless kept.

    Raises
    ------
    InputFileError
        The file cannot be read or is not UTF-8 text.
    """
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputFileError(path, "no such file") from None
    except OSError as exc:
        raise InputFileError(path, f"cannot read the file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise InputFileError(
            path, f"not UTF-8 text ({exc.reason} at byte {exc.start}); save it as UTF-8"
        ) from None
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or (s.startswith("#") and not keep_comments):
            continue
        out.append((n, line))
    return out


def sniff_delimiter(line: str) -> str:
    """The first of comma, semicolon and tab that ``line`` holds (comma when none)."""
    for d in (",", ";", "\t"):
        if d in line:
            return d
    return ","


def split_csv(line: str, delimiter: str) -> list[str]:
    """One line's cells (CSV quoting honoured)."""
    return next(csv.reader(io.StringIO(line), delimiter=delimiter), [])


def column_index(header: Sequence[str], aliases: Mapping[str, Sequence[str]]) -> dict[str, int]:
    """Each key's column: the first header cell (case-insensitive) among its lower-case aliases."""
    lowered = [h.strip().lower() for h in header]
    index: dict[str, int] = {}
    for key, names in aliases.items():
        for i, h in enumerate(lowered):
            if h in names and key not in index:
                index[key] = i
    return index


def looks_numeric(cells: Sequence[str]) -> bool:
    """Whether there are cells and every one is a number (a header line missing, say)."""
    try:
        [float(c) for c in cells]
    except ValueError:
        return False
    return bool(cells)


def parse_number(path: Path, line: int, field_name: str, text: str) -> float:
    """A finite number from one cell.

    Raises
    ------
    InputFileError
        Empty, not a number, or not finite — naming the file, line and column.
    """
    t = text.strip()
    if not t:
        raise InputFileError(path, "missing value", line=line, field=field_name)
    try:
        v = float(t)
    except ValueError:
        raise InputFileError(path, f"{t!r} is not a number", line=line, field=field_name) from None
    if not math.isfinite(v):
        raise InputFileError(path, f"{t!r} is not a finite number", line=line, field=field_name)
    return v
