"""The ``damwatch`` command line: one module per command group, thin over the flows and the core.

User mistakes (a bad file, a degenerate point set, a typo in a config) end with one
line on stderr, ``damwatch: error: …``, and exit status 1; usage errors with status 2.
No traceback is shown for them. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import importlib
import logging
import sys

import typer

from cli.common import app
from damwatch.errors import DamwatchError

__all__ = ["app", "main"]

GROUPS = ("twin", "sfm", "transform", "detect", "localise", "thermal", "compare", "pipeline", "params")
"""The command groups' modules, in the order ``damwatch --help`` lists them (each adds
its commands to :data:`cli.common.app` when imported)."""
for _group in GROUPS:
    importlib.import_module(f"cli.{_group}")


class _NoTracebackForUserErrors(logging.Filter):
    """Prefect logs a failed run's traceback; for a damwatch error (a user mistake) the
    one-line message says all, so its traceback is left out. Other exceptions keep theirs."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if isinstance(exc, DamwatchError):
            record.exc_info = None
            record.exc_text = None
        return True


def _quiet_user_errors() -> None:
    # Before Prefect is imported (a command that runs no flow never imports it): its logging
    # set-up on import (dictConfig, existing loggers kept) leaves a logger's filters and the
    # levels of loggers it does not configure as they are.
    for name in ("prefect.task_runs", "prefect.flow_runs"):
        logging.getLogger(name).addFilter(_NoTracebackForUserErrors())
    # Prefect's background workers (named by their class) warn "Still processing items"
    # while they drain their queues at exit on a busy machine: housekeeping, not news for
    # the user, and it would follow a one-line error. Their errors still show.
    for name in ("EventsWorker", "APILogWorker"):
        logging.getLogger(name).setLevel(logging.ERROR)


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the CLI, turning damwatch errors into one line and exit 1."""
    from cli.prefect_server import configure_prefect

    configure_prefect()
    _quiet_user_errors()
    try:
        app(args=argv, prog_name="damwatch", standalone_mode=False)
    except DamwatchError as exc:
        typer.echo(f"damwatch: error: {' '.join(str(exc).split())}", err=True)
        sys.exit(1)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        typer.echo("damwatch: aborted", err=True)
        sys.exit(130)
    except typer.TyperException as exc:  # usage errors: typer's own message, exit 2
        show = getattr(exc, "show", None)
        if callable(show):
            show()
        else:
            typer.echo(f"damwatch: {exc}", err=True)
        sys.exit(int(getattr(exc, "exit_code", 2)))
