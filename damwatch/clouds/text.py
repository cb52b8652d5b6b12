"""Point clouds as text: ``.xyz``, ``.xyzn``, ``.xyzrgb``, ``.pts``, ``.csv``, ``.txt``.

One point per line, values separated by commas, semicolons, tabs or blanks; the first
three values are X, Y, Z, read as float64 (a UTM easting keeps its millimetres). Blank
lines and lines starting with ``#`` or ``//`` are skipped; a first line whose first
three values are not numbers is a header (column names). A last line without a newline
is read like the others.

* ``.pts``: a first line holding one whole number is the point count (checked against
  the lines read); ``x y z i r g b`` or ``x y z r g b`` lines give colours (0–255).
* ``.xyzrgb``: ``x y z r g b``, colours 0–1 (as open3d writes them) or 0–255 (where a
  value exceeds 1).
* ``.xyzn``, ``.xyz``, ``.csv``, ``.txt``: X, Y, Z only; further values are ignored.

A line with fewer than three values, or a value among the ones used that is not a
number, is an error naming the line (and the column).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from damwatch.clouds._tables import quote
from damwatch.errors import InputFileError

__all__ = ["read_text"]

FloatArray = NDArray[np.float64]

_SEPARATORS = re.compile(r"[,;\t ]+")
_COUNT_LINE = re.compile(r"[0-9]+")


def _colour_start(suffix: str, n_values: int) -> int | None:
    """Index of the R column for a line of ``n_values`` values, or None (no colours)."""
    if suffix == ".xyzrgb" and n_values >= 6:
        return 3
    if suffix == ".pts" and n_values >= 7:
        return 4
    if suffix == ".pts" and n_values == 6:
        return 3
    return None


def read_text(src: Path) -> tuple[FloatArray, NDArray[np.uint8]]:
    """Read a text point cloud (see the module for the layouts).

    Parameters
    ----------
    src
        The file; its suffix picks the layout.

    Returns
    -------
    points
        Shape (n, 3), float64, as written.
    colours
        Shape (n, 3), uint8, or (0, 3) where the layout or the file has none.

    Raises
    ------
    InputFileError
        If a line has fewer than three values (or fewer than the colour columns of the
        lines before), a used value is not a number (line and column named), or a
        ``.pts`` count line does not match the points that follow.
    """
    suffix = src.suffix.lower()
    rows: list[tuple[float, float, float]] = []
    colour_rows: list[tuple[float, float, float]] = []
    colour_at: int | None = None
    declared: int | None = None
    try:
        fh = src.open("r", encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputFileError(src, f"cannot be opened ({exc.strerror}); check its permissions") from exc
    with fh:
        for number, line in enumerate(fh, start=1):
            text = line.strip()
            if not text or text.startswith(("#", "//")):
                continue
            fields = [f for f in _SEPARATORS.split(text) if f]
            if suffix == ".pts" and not rows and declared is None and _COUNT_LINE.fullmatch(text):
                declared = int(text)
                continue
            if len(fields) < 3:
                if not rows and number == 1 and not _all_numbers(fields):
                    continue  # a header line of one or two names
                raise InputFileError(
                    src, f"{len(fields)} value(s), need X Y Z; fix or remove the line", line=number
                )
            try:
                xyz = (float(fields[0]), float(fields[1]), float(fields[2]))
            except ValueError:
                if not rows and number == 1:
                    continue  # a header line
                col = next(k for k in range(3) if not _is_number(fields[k]))
                before = "" if rows else ", and no points come before it (is this a point cloud?)"
                raise InputFileError(
                    src,
                    f"{quote(fields[col])} is not a number{before}; fix or remove the line",
                    line=number,
                    field=str(col + 1),
                ) from None
            if not rows:
                colour_at = _colour_start(suffix, len(fields))
            if colour_at is not None:
                if len(fields) < colour_at + 3:
                    raise InputFileError(
                        src,
                        f"{len(fields)} value(s), the lines above have colours in columns "
                        f"{colour_at + 1}–{colour_at + 3}; fix or remove the line",
                        line=number,
                    )
                for k in range(colour_at, colour_at + 3):
                    if not _is_number(fields[k]):
                        raise InputFileError(
                            src,
                            f"{quote(fields[k])} is not a number (a colour); fix or remove the line",
                            line=number,
                            field=str(k + 1),
                        )
                colour_rows.append(
                    (float(fields[colour_at]), float(fields[colour_at + 1]), float(fields[colour_at + 2]))
                )
            rows.append(xyz)
    if declared is not None and declared != len(rows):
        raise InputFileError(
            src,
            f"the first line declares {declared} points but {len(rows)} follow; the file is truncated "
            "or damaged, export it again",
            line=1,
        )
    points = np.array(rows, dtype=np.float64).reshape(-1, 3)
    colours = np.zeros((0, 3), dtype=np.uint8)
    if colour_rows:
        c = np.nan_to_num(np.array(colour_rows, dtype=np.float64).reshape(-1, 3), nan=0.0)
        if suffix == ".xyzrgb" and c.max() <= 1.0:
            c = 255.0 * c
        colours = np.asarray(np.clip(np.rint(c), 0, 255), dtype=np.uint8)
    return points, colours


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _all_numbers(tokens: list[str]) -> bool:
    return all(_is_number(t) for t in tokens)
