"""Shared fixtures. Prefect gets a private home and one temporary server per session."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator

import pytest

from flows.prefect_server import configure_prefect

# Before anything imports prefect: a throw-away home, damwatch's settings, quiet logs.
os.environ["PREFECT_HOME"] = tempfile.mkdtemp(prefix="damwatch-prefect-")
configure_prefect()  # no analytics; a failed task's exception stored as JSON, not pickled
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")


@pytest.fixture(scope="session")
def prefect_server() -> Iterator[None]:
    """One Prefect test server for every flow test of the session (~10-25 s to start)."""
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=120):
        yield


@pytest.fixture(scope="session")
def projection():  # type: ignore[no-untyped-def]
    """CGCS2000 3-degree zone CM 105°E, the default dam's zone."""
    from damwatch.projection import Projection

    return Projection.from_spec("EPSG:4544")


SLOW_FIXTURES = {"twin": "sfm", "flight": "sfm", "prefect_server": "flow"}
"""Fixtures that render a twin flight or reconstruct one (``sfm``) or start Prefect (``flow``)."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test that uses a slow fixture, so that ``make test-fast`` leaves it out."""
    for item in items:
        for fixture in SLOW_FIXTURES.keys() & set(getattr(item, "fixturenames", ())):
            item.add_marker(SLOW_FIXTURES[fixture])
