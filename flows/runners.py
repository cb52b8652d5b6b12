"""Where a flow's per-image tasks run: threads in this process, or Dask workers.

``--dask ADDRESS`` (a running ``dask.distributed`` scheduler, e.g. ``tcp://host:8786``)
spreads them over its workers, on this machine or others (each needs damwatch installed
and the files at the same paths); ``--dask local`` starts a two-worker cluster here for
the run. Each task runs torch on one thread, so the results are the same bits wherever
they run.
"""

from __future__ import annotations

import os
from typing import Any

__all__ = ["LOCAL_WORKERS", "task_runner"]

LOCAL_WORKERS = 2
"""Workers of the ``--dask local`` cluster (one thread each)."""


def task_runner(dask: str | None) -> Any:
    """A Prefect task runner: threads (``None``; one per core), a local Dask cluster
    (``"local"``) or the Dask scheduler at ``dask``."""
    if dask is None:
        from prefect.task_runners import ThreadPoolTaskRunner

        return ThreadPoolTaskRunner(max_workers=os.cpu_count() or 1)
    from prefect_dask import DaskTaskRunner

    if dask == "local":
        return DaskTaskRunner(
            cluster_kwargs={"n_workers": LOCAL_WORKERS, "threads_per_worker": 1, "processes": True}
        )
    return DaskTaskRunner(address=dask)
