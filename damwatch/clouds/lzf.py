"""LZF decompression (liblzf's format), in pure Python, with every reference checked.

PCL's ``DATA binary_compressed`` PCD files hold their points as one LZF block. The format
is a stream of tokens, each starting with a control byte ``c``:

* ``c < 32``: a literal run, the next ``c + 1`` bytes are copied to the output;
* ``c >= 32``: a back-reference of ``(c >> 5) + 2`` bytes (when ``c >> 5 == 7`` one more
  byte is added to the length first), copied from ``((c & 31) << 8) + next byte + 1``
  bytes back in the output; source and destination may overlap (a repeated pattern).

:func:`decompress` refuses, with :class:`LzfError`, a literal run or a reference that
reaches past the end of the input, a reference to before the start of the output, and
an output that would be longer or shorter than the size the caller expects: a damaged
block can neither read outside its buffers nor make the output grow. A few MB decompress
in well under a second (the work is one slice copy per token).
"""

from __future__ import annotations

__all__ = ["LzfError", "decompress"]

_LITERAL_MAX = 32
"""Control bytes below this start a literal run."""


class LzfError(ValueError):
    """An LZF block is damaged: a run or a reference points outside the data."""


def decompress(data: bytes | bytearray | memoryview, size: int) -> bytes:
    """Decompress one LZF block to exactly ``size`` bytes.

    Parameters
    ----------
    data
        The compressed block.
    size
        The decompressed size, bytes, as the container states it (nothing larger is ever
        allocated).

    Returns
    -------
    bytes
        The decompressed data, ``size`` bytes long.

    Raises
    ------
    LzfError
        If a literal run or a back-reference runs past the end of the block, refers to
        before the start of the output, or the output does not come out at ``size`` bytes
        (the message gives the byte offset in the block).

    Examples
    --------
    >>> decompress(bytes([2]) + b"abc" + bytes([0x20, 0x02]), 6)
    b'abcabc'
    """
    if size < 0:
        raise LzfError(f"a negative decompressed size ({size})")
    src = bytes(data)
    n_in = len(src)
    out = bytearray(size)
    ip = 0
    op = 0
    while ip < n_in:
        start = ip
        ctrl = src[ip]
        ip += 1
        if ctrl < _LITERAL_MAX:
            run = ctrl + 1
            if ip + run > n_in:
                raise LzfError(
                    f"a literal run of {run} bytes at byte {start} runs past the end of the "
                    f"compressed data ({n_in} bytes)"
                )
            if op + run > size:
                raise LzfError(
                    f"a literal run at byte {start} would make the output longer than {size} bytes"
                )
            out[op : op + run] = src[ip : ip + run]
            ip += run
            op += run
            continue
        length = ctrl >> 5
        if length == 7:
            if ip >= n_in:
                raise LzfError(f"a back-reference at byte {start} is cut off by the end of the data")
            length += src[ip]
            ip += 1
        if ip >= n_in:
            raise LzfError(f"a back-reference at byte {start} is cut off by the end of the data")
        distance = ((ctrl & 0x1F) << 8) + src[ip] + 1
        ip += 1
        length += 2
        ref = op - distance
        if ref < 0:
            raise LzfError(
                f"a back-reference at byte {start} points {distance} bytes back, before the start "
                f"of the output (at output byte {op})"
            )
        if op + length > size:
            raise LzfError(f"a back-reference at byte {start} would make the output longer than {size} bytes")
        if distance >= length:
            out[op : op + length] = out[ref : ref + length]
        else:  # overlapping: the last `distance` bytes repeat
            pattern = bytes(out[ref:op])
            out[op : op + length] = (pattern * (length // distance + 1))[:length]
        op += length
    if op != size:
        raise LzfError(f"the data decompresses to {op} bytes, not the {size} stated")
    return bytes(out)
