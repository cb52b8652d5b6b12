"""Progress of long loops, reported to whoever listens (the CLI's display), if anyone.

The core calls :func:`advance` inside its long loops (images rendered, images located);
nothing happens unless a front end (the CLI's progress display) has installed a
listener with :func:`listening`. The listener is process-wide and called from whichever
thread does the work, so it must be thread-safe and quick.

Examples
--------
>>> seen = []
>>> with listening(lambda stage, done, total: seen.append((stage, done, total))):
...     for k in range(3):
...         advance("twin", k + 1, 3)
>>> seen[-1]
('twin', 3, 3)
>>> advance("twin", 1, 3)  # nobody listens: nothing happens
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["Listener", "advance", "listening"]

Listener = Callable[[str, int, int | None], None]
"""``(stage, done, total)``: ``total`` is ``None`` where it is not known."""

_listeners: list[Listener] = []


def advance(stage: str, done: int, total: int | None = None) -> None:
    """Say that ``done`` of ``total`` items of ``stage`` are finished."""
    for listener in tuple(_listeners):
        listener(stage, done, total)


@contextmanager
def listening(listener: Listener) -> Iterator[None]:
    """Call ``listener`` for every :func:`advance` made inside the block."""
    _listeners.append(listener)
    try:
        yield
    finally:
        _listeners.remove(listener)
