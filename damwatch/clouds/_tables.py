"""Helpers shared by the PLY, PCD and text readers: numeric tables, size checks, colours.

Every function here raises :class:`~damwatch.errors.InputFileError` naming the file and,
for text, the line and column at fault; messages are one line (tokens are shown with
:func:`quote`, which escapes control characters).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from damwatch.errors import InputFileError

__all__ = ["check_body_size", "check_no_surplus", "colour_channel", "quote", "read_ascii_table"]

FloatArray = NDArray[np.float64]

_BLOCK_ROWS = 65_536
"""Rows converted to numbers at a time (bounds the Python objects alive at once)."""
_QUOTE_MAX = 40


def quote(token: bytes | str, *, limit: int = _QUOTE_MAX) -> str:
    """``token`` as a short quoted string for a message: control characters escaped, at
    most ``limit`` characters (longer ones end in ``…``)."""
    text = token.decode("utf-8", errors="replace") if isinstance(token, bytes) else token
    short = text[:limit] + ("…" if len(text) > limit else "")
    return repr(short)


def check_body_size(
    src: Path, *, count: int, record_bytes: int, available: int, offset: int, noun: str
) -> None:
    """Refuse a binary body shorter than ``count`` records of ``record_bytes``.

    Parameters
    ----------
    src
        The file (for the message).
    count
        Records the header declares.
    record_bytes
        Bytes per record.
    available
        Bytes in the file after the header.
    offset
        Byte offset where the records start.
    noun
        What a record is, plural (``"vertices"``, ``"points"``).

    Raises
    ------
    InputFileError
        ``truncated: the header declares N <noun> (B bytes) but only K bytes follow (at
        byte offset O)``.
    """
    need = count * record_bytes  # Python ints: no overflow for any header value
    if need > available:
        raise InputFileError(
            src,
            f"truncated: the header declares {count} {noun} ({need} bytes) but only "
            f"{max(available, 0)} bytes follow (at byte offset {offset}); export the file again",
        )


def check_no_surplus(src: Path, *, count: int, record_bytes: int, surplus: int, noun: str) -> None:
    """Refuse a binary body with room for whole records more than the header declares.

    ``surplus`` is the bytes after the declared records where nothing else should follow;
    a record's worth or more means the count in the header was damaged (less, e.g. a final
    newline, is let pass).

    Raises
    ------
    InputFileError
        ``the file holds S bytes after the N <noun> the header declares (room for M more)…``.
    """
    if record_bytes > 0 and surplus >= record_bytes:
        raise InputFileError(
            src,
            f"the file holds {surplus} bytes after the {count} {noun} the header declares (room for "
            f"{surplus // record_bytes} more); the count is damaged, export the file again",
        )


def read_ascii_table(
    src: Path,
    lines: Iterable[bytes],
    *,
    first_line: int,
    n_rows: int,
    names: Sequence[str],
    noun: str,
    rest_blank: bool = False,
) -> FloatArray:
    """Read ``n_rows`` whitespace-separated rows of ``len(names)`` numbers each.

    Parameters
    ----------
    src
        The file (for messages).
    lines
        The file's lines from the first row on (bytes, as iterating a binary file gives).
    first_line
        1-based line number of the first of ``lines`` in the file.
    n_rows
        Rows the header declares; no more are read.
    names
        Name of each column (for messages), in order.
    noun
        What a row is, plural (``"vertices"``, ``"points"``).
    rest_blank
        Whether the lines after the rows must be blank (nothing else follows in the
        file); otherwise they are not read.

    Returns
    -------
    numpy.ndarray
        Shape (n_rows, len(names)), float64. Blank lines are skipped.

    Raises
    ------
    InputFileError
        If a row has another number of values (naming the line and the count), a value is
        not a number (naming the line, the column and the value), fewer than ``n_rows``
        rows follow, or (``rest_blank``) more follow.
    """
    n_cols = len(names)
    blocks: list[FloatArray] = []
    tokens: list[bytes] = []
    row_lines: list[int] = []
    rows = 0
    line_no = first_line - 1
    it = iter(lines)
    if n_rows > 0:
        for line_no, line in enumerate(it, start=first_line):
            words = line.split()
            if not words:
                continue
            if len(words) != n_cols:
                raise InputFileError(
                    src,
                    f"{len(words)} value(s), the header declares {n_cols} per row "
                    f"({' '.join(names[:8])}{' …' if n_cols > 8 else ''}); fix the line or export again",
                    line=line_no,
                )
            tokens.extend(words)
            row_lines.append(line_no)
            rows += 1
            if len(row_lines) >= _BLOCK_ROWS or rows == n_rows:
                blocks.append(_numbers(src, tokens, row_lines, names))
                tokens = []
                row_lines = []
            if rows == n_rows:
                break
    if rows < n_rows:
        raise InputFileError(
            src,
            f"the header declares {n_rows} {noun} but only {rows} line(s) of them follow (the file "
            f"ends at line {line_no}); the file is truncated, export it again",
        )
    if rest_blank:
        for extra, line in enumerate(it, start=line_no + 1):
            if line.strip():
                raise InputFileError(
                    src,
                    f"more rows follow the {n_rows} {noun} the header declares; the count is damaged, "
                    "export the file again",
                    line=extra,
                )
    if not blocks:
        return np.zeros((0, n_cols), dtype=np.float64)
    return np.concatenate(blocks).reshape(-1, n_cols)


def _numbers(src: Path, tokens: list[bytes], row_lines: list[int], names: Sequence[str]) -> FloatArray:
    """The tokens of whole rows as float64, flat; a bad token is an error naming its line
    (``row_lines[row]``) and column."""
    try:
        return np.array(list(map(float, tokens)), dtype=np.float64)
    except ValueError:
        pass
    for k, token in enumerate(tokens):
        try:
            float(token)
        except ValueError:
            row, col = divmod(k, len(names))
            raise InputFileError(
                src,
                f"{quote(token)} is not a number; fix the value or export the file again",
                line=row_lines[row],
                field=names[col],
            ) from None
    raise AssertionError("unreachable: some token did not convert")  # pragma: no cover


def colour_channel(values: NDArray[np.generic], kind: str) -> NDArray[np.uint8]:
    """One colour channel as uint8.

    Parameters
    ----------
    values
        The stored values, any shape.
    kind
        numpy kind/size code of the stored type: ``"u1"``/``"i1"`` are taken as 0–255,
        ``"u2"`` as 0–65535 (the top byte kept), ``"f4"``/``"f8"`` as 0–1 (scaled by 255);
        other integer types are clipped to 0–255.

    Returns
    -------
    numpy.ndarray
        uint8, same shape.
    """
    v = np.asarray(values, dtype=np.float64)
    v = np.nan_to_num(v, nan=0.0, posinf=255.0, neginf=0.0)
    if kind.startswith("f"):
        v = np.rint(255.0 * v)
    elif kind == "u2":
        v = np.floor(v / 256.0)
    return np.asarray(np.clip(v, 0, 255), dtype=np.uint8)
