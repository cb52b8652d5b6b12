"""The Prefect server the flows report to: the user's (``PREFECT_API_URL``) or a temporary local one.

A new Prefect home's database is created and migrated here before a temporary server
starts (said on the terminal: it happens once), because on two cores the migration takes
longer than Prefect's own 20-second start-up allowance; the temporary server is then
started with a generous allowance, for the whole command, and stopped when it ends. A
server that cannot be reached or started is one :class:`~damwatch.errors.DamwatchError`
line saying what to do.

Prefect keeps its state (the database, cached results) in ``PREFECT_HOME``, by default
``~/.prefect``.

The temporary server must not outlive the command. SIGTERM is turned into ``SystemExit``
for the block, so the server is stopped as on any other exit; and each server started
is recorded in ``PREFECT_HOME/damwatch-servers/<pid>.json`` with the command's own pid,
so that one left running by a command killed outright (SIGKILL, a crash) is found and
ended by the next command that starts one.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType

from damwatch.atomic import pid_running
from damwatch.errors import DamwatchError

__all__ = ["STARTUP_TIMEOUT_S", "configure_prefect", "end_orphaned_servers", "prefect_home", "prefect_server"]

STARTUP_TIMEOUT_S = 180
"""How long the temporary server may take to answer, seconds (Prefect's own default is 20)."""


def configure_prefect() -> None:
    """Prefect's settings for damwatch, as defaults the environment may override; call
    before Prefect is imported.

    * No usage statistics from the local server (dams are often offline).
    * Results that no task serializer covers — the exception of a failed task — are
      written as JSON, not pickled: nothing in the result storage is a pickle.
    """
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("PREFECT_RESULTS_DEFAULT_SERIALIZER", "json")


def prefect_home() -> Path:
    """Where Prefect keeps its state (``PREFECT_HOME``, default ``~/.prefect``)."""
    from prefect.settings import PREFECT_HOME

    return Path(PREFECT_HOME.value()).expanduser()


def _sqlite_file() -> Path | None:
    """The SQLite database file of the local server, or ``None`` for another database."""
    from prefect.settings import PREFECT_API_DATABASE_CONNECTION_URL

    url = str(PREFECT_API_DATABASE_CONNECTION_URL.value() or "")
    prefix = "sqlite+aiosqlite:///"
    return Path(url[len(prefix) :]).expanduser() if url.startswith(prefix) else None


def _migrate() -> None:
    from prefect.server.database.alembic_commands import alembic_upgrade
    from prefect.utilities.asyncutils import run_sync_in_worker_thread

    asyncio.run(run_sync_in_worker_thread(alembic_upgrade))


def _check_reachable(url: str) -> None:
    import httpx

    try:
        response = httpx.get(url.rstrip("/") + "/health", timeout=10)
        response.raise_for_status()
    except httpx.HTTPError as exc:
        raise DamwatchError(
            f"PREFECT_API_URL={url}: no Prefect server answers there ({type(exc).__name__}); "
            "start it (`prefect server start`) or unset PREFECT_API_URL to use a temporary local one"
        ) from None


@contextmanager
def prefect_server(say: Callable[[str], None] = lambda _line: None) -> Iterator[str]:
    """Make sure the flows have a Prefect server for the duration of the block.

    Parameters
    ----------
    say
        Told, in one line each, what is being prepared (the first run's migration).

    Yields
    ------
    str
        The API URL in use.

    Raises
    ------
    DamwatchError
        If ``PREFECT_API_URL`` names a server that does not answer, or the temporary
        server does not start within :data:`STARTUP_TIMEOUT_S`.
    """
    configure_prefect()
    from prefect.settings import PREFECT_API_URL

    url = PREFECT_API_URL.value()
    if url:
        _check_reachable(str(url))
        yield str(url)
        return

    database = _sqlite_file()
    if database is not None and not database.exists():
        say(f"first run: creating Prefect's database in {database.parent} (once, ~10–30 s)")
        database.parent.mkdir(parents=True, exist_ok=True)
        _migrate()

    from prefect.server.api.server import SubprocessASGIServer

    records = prefect_home() / "damwatch-servers"
    end_orphaned_servers(records)
    with _sigterm_as_exit():
        server = SubprocessASGIServer()
        record: Path | None = None
        try:
            try:
                server.start(timeout=STARTUP_TIMEOUT_S)
            except RuntimeError as exc:
                raise DamwatchError(
                    f"Prefect's temporary server did not start within {STARTUP_TIMEOUT_S} s "
                    f"({str(exc).splitlines()[0][:200]}); see the log file, or run a server "
                    "(`prefect server start`) and set PREFECT_API_URL"
                ) from None
            record = _record_server(records, server.server_process)
            os.environ["PREFECT_API_URL"] = server.api_url
            try:
                yield server.api_url
            finally:
                _drain()  # the runs' logs and events still queued go to the server before it stops
                del os.environ["PREFECT_API_URL"]
        finally:  # also when the start failed half-way
            server.stop()
            if record is not None:
                record.unlink(missing_ok=True)


def end_orphaned_servers(records: Path) -> list[int]:
    """End the temporary servers whose damwatch command has gone (killed, crashed).

    Parameters
    ----------
    records
        The folder of ``<pid>.json`` records (``PREFECT_HOME/damwatch-servers``).

    Returns
    -------
    list of int
        The server pids ended. A record whose command still runs is left alone; one whose
        server is gone, or is no longer a Prefect server, is removed.
    """
    ended: list[int] = []
    for path in sorted(records.glob("*.json")) if records.is_dir() else []:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            server, owner = int(doc["server_pid"]), int(doc["owner_pid"])
        except (OSError, ValueError, KeyError, TypeError):
            path.unlink(missing_ok=True)
            continue
        if pid_running(owner) and owner != os.getpid():
            continue
        if pid_running(server) and _is_prefect_server(server):
            _end(server)
            ended.append(server)
        path.unlink(missing_ok=True)
    return ended


def _record_server(records: Path, process: object) -> Path | None:
    pid = getattr(process, "pid", None)
    if pid is None:
        return None
    records.mkdir(parents=True, exist_ok=True)
    path = records / f"{pid}.json"
    path.write_text(json.dumps({"server_pid": pid, "owner_pid": os.getpid()}), encoding="utf-8")
    return path


def _is_prefect_server(pid: int) -> bool:
    """Whether a pid is still a Prefect server (``uvicorn … prefect.server.api.server``)."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    return b"uvicorn" in cmdline and any(b"prefect.server.api.server" in part for part in cmdline)


def _end(pid: int, wait_s: float = 5.0) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline and pid_running(pid) and _is_prefect_server(pid):
        time.sleep(0.1)
    if pid_running(pid) and _is_prefect_server(pid):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


@contextmanager
def _sigterm_as_exit() -> Iterator[None]:
    """SIGTERM raises ``SystemExit(143)`` in the block (main thread only), so that the
    ``finally`` clauses that stop the server run."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _exit(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, _exit)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _drain() -> None:
    """Send the runs' queued logs and events to the server before it stops (the workers'
    "Still processing items" while they drain is kept off the console by the CLI, which
    quiets those loggers for every run: :func:`cli.main`)."""
    from prefect.events.worker import EventsWorker
    from prefect.logging.handlers import APILogWorker

    for worker in (APILogWorker, EventsWorker):
        worker.drain_all(timeout=10)
