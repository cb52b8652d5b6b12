"""Retries for the failures that pass: a flaky network share, a busy disk, a dropped connection.

A flight often sits on a NAS or a synced folder; a read that fails with ``EIO`` or
``ETIMEDOUT`` there may well work a few seconds later, while a missing or corrupt file,
a bad parameter or a degenerate flight fails the same way every time. So the tasks that
read or write files take :data:`RETRY_TRANSIENT`: up to :data:`RETRIES` more tries, after
:data:`RETRY_DELAYS_S`, and only when the failure is transient (:func:`is_transient`); any
other failure is final at once, with its one-line reason.

damwatch's readers turn an ``OSError`` into a :class:`~damwatch.errors.DamwatchError` that
names the file (``raise … from None``); the ``OSError`` is still the error's
``__context__``, which is where :func:`is_transient` looks.
"""

from __future__ import annotations

import errno
from typing import Any

__all__ = [
    "RETRIES",
    "RETRY_DELAYS_S",
    "RETRY_TRANSIENT",
    "TRANSIENT_ERRNOS",
    "is_transient",
    "retry_if_transient",
]

RETRIES = 2
"""Further tries of a task whose failure is transient."""
RETRY_DELAYS_S = [2.0, 10.0]
"""Seconds before the first and the second retry."""
TRANSIENT_ERRNOS = frozenset(
    {
        errno.EAGAIN,
        errno.EBUSY,
        errno.EINTR,
        errno.EIO,
        errno.ESTALE,
        errno.ETIMEDOUT,
        errno.ECONNABORTED,
        errno.ECONNREFUSED,
        errno.ECONNRESET,
        errno.EHOSTUNREACH,
        errno.ENETDOWN,
        errno.ENETUNREACH,
    }
)
"""``OSError`` numbers that a storage or network hiccup gives (not ``ENOENT``, ``EACCES``, ``ENOSPC``)."""


def is_transient(exc: BaseException | None) -> bool:
    """Whether ``exc``, or an error it was raised from or during, may pass when tried again.

    Parameters
    ----------
    exc
        A task's exception (``None``: no exception, not transient).
    """
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, TimeoutError | ConnectionError):
            return True
        if isinstance(exc, OSError) and exc.errno in TRANSIENT_ERRNOS:
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def retry_if_transient(task: Any, task_run: Any, state: Any) -> bool:
    """Prefect ``retry_condition_fn``: retry a failed task run only on a transient failure."""
    del task, task_run
    data = getattr(state, "data", None)
    if not isinstance(data, BaseException):
        data = state.result(raise_on_failure=False)
    return is_transient(data if isinstance(data, BaseException) else None)


RETRY_TRANSIENT: dict[str, Any] = {
    "retries": RETRIES,
    "retry_delay_seconds": RETRY_DELAYS_S,
    "retry_condition_fn": retry_if_transient,
}
"""Keyword arguments of ``@task`` for a task that reads or writes files."""
