"""Tasks that read or write files try again after a transient failure, and only then."""

from __future__ import annotations

import errno
from collections.abc import Callable
from pathlib import Path

import pytest
from prefect import flow, task

from damwatch.errors import InputFileError
from tasks import compare, detect, georeference, localise, sfm, thermal, transform
from tasks.retry import RETRY_TRANSIENT, is_transient, retry_if_transient


def _raised(exc: BaseException, inside: BaseException | None = None) -> BaseException:
    """``exc`` as raised (with ``raise … from None`` inside ``except inside``, as damwatch's readers do)."""
    try:
        if inside is None:
            raise exc
        try:
            raise inside
        except BaseException:
            raise exc from None
    except BaseException as caught:
        return caught


def test_what_counts_as_transient() -> None:
    for exc in (
        OSError(errno.EIO, "Input/output error"),
        OSError(errno.ESTALE, "Stale file handle"),
        TimeoutError("timed out"),
        ConnectionResetError(errno.ECONNRESET, "reset"),
        _raised(InputFileError(Path("a.jpg"), "cannot read"), OSError(errno.ETIMEDOUT, "timed out")),
    ):
        assert is_transient(exc), exc
    for exc in (
        None,
        FileNotFoundError(errno.ENOENT, "No such file"),
        PermissionError(errno.EACCES, "Permission denied"),
        OSError(errno.ENOSPC, "No space left"),
        ValueError("bad value"),
        _raised(InputFileError(Path("a.jpg"), "cannot read"), FileNotFoundError(errno.ENOENT, "gone")),
        _raised(InputFileError(Path("a.jpg"), "not a JPEG")),
    ):
        assert not is_transient(exc), exc


def _flaky(failures: list[BaseException]) -> tuple[Callable[[], str], list[int]]:
    """A flow around a task with damwatch's retry policy (no delay) that raises ``failures`` in
    turn, then succeeds; the flow says whether the task ended ``read`` or ``failed``."""
    calls: list[int] = []

    @task(**RETRY_TRANSIENT, persist_result=False)
    def read_flight() -> str:
        calls.append(1)
        if len(calls) <= len(failures):
            raise failures[len(calls) - 1]
        return "read"

    @flow(persist_result=False)
    def inspect_once() -> str:
        state = read_flight.with_options(retry_delay_seconds=0)(return_state=True)
        return "read" if state.is_completed() else "failed"

    return inspect_once, calls


@pytest.mark.flow
@pytest.mark.usefixtures("prefect_server")
def test_a_transient_failure_is_tried_again_and_a_user_mistake_is_not() -> None:
    eio = OSError(errno.EIO, "Input/output error")
    missing = _raised(
        InputFileError(Path("a.jpg"), "cannot read the file"), FileNotFoundError(errno.ENOENT, "x")
    )
    for failures, want_calls, want in (
        ([eio, eio], 3, "read"),  # a NAS hiccup twice, then the read works
        ([eio, eio, eio], 3, "failed"),  # still failing after the retries: the failure stands
        ([missing], 1, "failed"),  # a missing file fails at once
    ):
        inspect_once, calls = _flaky(failures)
        assert (inspect_once(), len(calls)) == (want, want_calls), failures


def test_every_task_that_touches_files_has_the_policy() -> None:
    touching = [
        sfm.ingest_task, sfm.sfm_task, georeference.georeference_task, transform.fit_transform_task,
        transform.save_transform_task, transform.save_residuals_task, detect.detect_task, detect.train_task,
        localise.localise_image_task, localise.save_table_task, thermal.thermal_image_task,
        compare.cloud_compare_task, compare.change_task, compare.save_compare_rows_task,
    ]  # fmt: skip
    for t in touching:
        assert (t.retries, t.retry_condition_fn) == (2, retry_if_transient), t.name
    assert localise.fence_task.retries == 0  # pure computation: nothing to retry
