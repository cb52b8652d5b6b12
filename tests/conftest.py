"""Shared fixtures. Prefect gets a private home and one temporary server per session."""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from cli.prefect_server import configure_prefect

# Before anything imports prefect: a throw-away home, damwatch's settings, quiet logs.
os.environ["PREFECT_HOME"] = tempfile.mkdtemp(prefix="damwatch-prefect-")
configure_prefect()  # no analytics; a failed task's exception stored as JSON, not pickled
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")


@pytest.fixture(scope="session")
def prefect_server() -> Iterator[None]:
    """One Prefect test server for every flow test of the session (~10-25 s to start).

    The ``damwatch`` commands the tests run in subprocesses use it too (``PREFECT_API_URL``
    in the environment), instead of starting a temporary server each; a test of the
    commands' own server start leaves it out of their environment.
    """
    from prefect.settings import PREFECT_API_URL
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=120):
        os.environ["PREFECT_API_URL"] = str(PREFECT_API_URL.value())
        try:
            yield
        finally:
            del os.environ["PREFECT_API_URL"]


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """torch on one thread for the test (the machine's two cores are the test workers'; torch's
    own threads would only contend there), then as it was."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def projection():  # type: ignore[no-untyped-def]
    """CGCS2000 3-degree zone CM 105°E, the default dam's zone."""
    from damwatch.projection import Projection

    return Projection.from_spec("EPSG:4544")


def _once_per_session(factory: pytest.TempPathFactory, name: str, make: Callable[[Path], None]) -> Path:
    """``make(FOLDER)`` once per test session, also when pytest-xdist's workers all ask for it
    (the first one makes it under a file lock, the others wait and share it); ``FOLDER``."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        out = factory.mktemp(name) / "D"
        make(out)
        return out
    from filelock import FileLock

    root = factory.getbasetemp().parent / name  # the session's folder, above each worker's own
    with FileLock(str(root) + ".lock"):
        if not (root / ".done").is_file():
            shutil.rmtree(root, ignore_errors=True)
            make(root / "D")
            (root / ".done").touch()
    return root / "D"


def _write_shared_twin(out: Path, *, exact: bool) -> None:
    """Write the tiny twin of seed 1 (one epoch) and make its files read-only."""
    from damwatch.params import SensorParams, SynthParams
    from damwatch.synth.twin import write_twin

    sensors = SensorParams().exact() if exact else SensorParams()
    write_twin(out, SynthParams(seed=1, sensors=sensors))
    _read_only(out)


def _read_only(folder: Path) -> None:
    """Make a shared twin's files read-only (a test that changes one copies the twin first)."""
    for path in folder.rglob("*"):
        if path.is_file():
            path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


@pytest.fixture(scope="session")
def tiny_twin(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny twin as ``damwatch synth --profile tiny --seed 1`` writes it: one epoch, sensor noise.

    Written once per session (about 25 s) and shared by every module. Its files are
    read-only: a test that changes the twin copies it first (``shutil.copytree``).
    """
    return _once_per_session(tmp_path_factory, "tiny-twin", lambda out: _write_shared_twin(out, exact=False))


@pytest.fixture(scope="session")
def exact_twin(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same tiny twin without sensor noise (exact metadata, GCP and laser values); read-only."""
    return _once_per_session(tmp_path_factory, "exact-twin", lambda out: _write_shared_twin(out, exact=True))


@pytest.fixture(scope="session")
def three_flight_twin(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny twin of seed 2 with three flights 30 days apart (sensor noise); read-only."""
    from damwatch.params import SynthParams
    from damwatch.synth.twin import write_twin

    def make(out: Path) -> None:
        write_twin(out, SynthParams(seed=2, epochs=3))
        _read_only(out)

    return _once_per_session(tmp_path_factory, "three-flight-twin", make)


@pytest.fixture(scope="session")
def tiny_inspection(
    tiny_twin: Path, tmp_path_factory: pytest.TempPathFactory, prefect_server: None
) -> tuple[Path, dict[str, Any], Path]:
    """The tiny twin's first epoch inspected once per worker: ``(results, summary, pristine)``.

    ``tests/test_flow_inspect.py`` re-runs the inspection into ``results`` (a flight
    without GCPs, changed params, a failed stage); ``pristine`` is a copy of ``results``
    as the first inspection wrote it (tables, report page), for tests that need those.
    Both modules that use it run on one worker (:data:`SHARED_WORKER`): one inspection.
    """
    from damwatch.dataset import DamData
    from flows.inspect import inspect_flow

    data = DamData(tiny_twin)
    results = tmp_path_factory.mktemp("inspected")
    summary = inspect_flow(data.dam_config, data.epoch_ids()[0], results)
    pristine = results.parent / f"{results.name}-pristine"
    shutil.copytree(results, pristine)
    return results, summary, pristine


SHARED_WORKER = {
    "tests/test_flow_inspect.py": "tiny-inspection",
    "tests/test_report_browser.py": "tiny-inspection",
}
"""Test files that share a session fixture run on one pytest-xdist worker (one group);
every other file is its own group (``make test``'s ``--dist loadgroup``, as ``loadfile``)."""

SLOW_FIXTURES = {
    "twin": "sfm",
    "flight": "sfm",
    "tiny_twin": "sfm",
    "exact_twin": "sfm",
    "three_flight_twin": "sfm",
    "prefect_server": "flow",
}
"""Fixtures that render a twin flight or reconstruct one (``sfm``) or start Prefect (``flow``)."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test that uses a slow fixture, so that ``make test-fast`` leaves it out,
    and put it in its file's xdist group (:data:`SHARED_WORKER`)."""
    for item in items:
        for fixture in SLOW_FIXTURES.keys() & set(getattr(item, "fixturenames", ())):
            item.add_marker(SLOW_FIXTURES[fixture])
        path = item.nodeid.split("::", 1)[0]
        item.add_marker(pytest.mark.xdist_group(SHARED_WORKER.get(path, path)))
