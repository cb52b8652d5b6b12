"""Writing a file whole or not at all.

The bytes go to a temporary file in the destination's folder, which is then renamed
over the destination with ``os.replace``: a reader sees the old file or the new one,
never half of one, and a failed write leaves nothing behind. A writer killed outright
(SIGKILL, a power cut) leaves its temporary file: each temporary's name holds its
writer's process id, and the next write into the same folder removes those whose writer
is gone (:func:`remove_stale_temporaries`).
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO

__all__ = ["atomic_file", "pid_running", "remove_stale_temporaries", "write_json_atomic"]

_TEMPORARY = re.compile(r"^\..+\.pid(\d+)\.[^.]+\.tmp$")


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Remove the temporary files of :func:`atomic_file` in ``folder`` whose writer process
    is gone (killed before it could rename or remove them); those removed.

    A temporary of a running process (this one included) is left alone.
    """
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMPORARY.match(entry.name)
        if m is None or pid_running(int(m.group(1))):
            continue
        try:
            os.unlink(entry.path)
        except OSError:
            continue
        removed.append(Path(entry.path))
    return removed


def pid_running(pid: int) -> bool:
    """Whether a process ``pid`` exists (another user's counts; a zombie too)."""
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):  # gone, or a number no pid can be
        return False
    except PermissionError:  # another user's process
        return True
    return True


@contextmanager
def atomic_file(path: str | Path, *, durable: bool = True) -> Iterator[BinaryIO]:
    """Open a binary file that replaces ``path`` when the ``with`` block ends without error.

    Parameters
    ----------
    path
        Destination; its folder is created if needed.
    durable
        Also ``fsync`` the file before the rename and the folder after it, so that the
        new file survives a power cut (results, tables); ``False`` for bulk files that
        can be made again (the twin's images).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> with atomic_file(target) as fh:
    ...     _ = fh.write(b"whole")
    >>> target.read_bytes()
    b'whole'
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(target.parent)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.pid{os.getpid()}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable:
        folder = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)


def write_json_atomic(doc: dict[str, Any], path: str | Path) -> None:
    """Write JSON (indented, no NaN) whole or not at all (:func:`atomic_file`)."""
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    with atomic_file(path) as fh:
        fh.write(text.encode("utf-8"))
