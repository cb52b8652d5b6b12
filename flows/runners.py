"""Where a flow's per-image tasks run (threads in this process, or Dask workers), and how
their results are gathered.

Every stage that works image by image (``detect``, ``localise``, ``thermal-detect``)
maps its task over the flight's images in a small subflow whose task runner is
:func:`task_runner`'s, and collects the results with :func:`gather`, in the images' order.

``--dask ADDRESS`` (a running ``dask.distributed`` scheduler, e.g. ``tcp://host:8786``)
spreads them over its workers, on this machine or others (each needs damwatch installed
and the files at the same paths); ``--dask local`` starts a two-worker cluster here for
the run. Each task runs torch on one thread, so the results are the same bits wherever
they run.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from prefect.futures import PrefectFuture, as_completed

from damwatch.progress import advance

__all__ = ["LOCAL_WORKERS", "Gathered", "gather", "task_runner"]

LOCAL_WORKERS = 2
"""Workers of the ``--dask local`` cluster (one thread each)."""


def task_runner(dask: str | None) -> Any:
    """A Prefect task runner: threads (``None``; one per core), a local Dask cluster
    (``"local"``) or the Dask scheduler at ``dask``."""
    if dask is None:
        from prefect.task_runners import ThreadPoolTaskRunner

        return ThreadPoolTaskRunner(max_workers=os.cpu_count() or 1)
    from prefect_dask.task_runners import DaskTaskRunner

    if dask == "local":
        return DaskTaskRunner(
            cluster_kwargs={"n_workers": LOCAL_WORKERS, "threads_per_worker": 1, "processes": True}
        )
    return DaskTaskRunner(address=dask)


@dataclass(frozen=True)
class Gathered:
    """The results of a stage's per-image tasks, in the order mapped, and how many of them
    came from the task cache."""

    results: list[Any]
    cached: int


def gather(futures: Sequence[PrefectFuture[Any]], stage: str) -> Gathered:
    """Wait for every per-image task of ``stage``, telling the progress display as each
    finishes (:func:`damwatch.progress.advance`); their results in the order mapped.

    Raises
    ------
    Exception
        The first failed task's error (a task reports an image it cannot read in its
        result instead, so this is a fault, not a bad image).
    """
    total = len(futures)
    advance(stage, 0, total)
    for done, _ in enumerate(as_completed(list(futures)), start=1):
        advance(stage, done, total)
    return Gathered([f.result() for f in futures], sum(f.state.name == "Cached" for f in futures))
