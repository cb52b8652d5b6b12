"""What a long command shows on the terminal: one progress display per stage, then a summary.

Everything else — COLMAP's log lines (written by its C++ code to the process's standard
error), Prefect's and damwatch's own log records — goes to a log file in the command's
output folder; ``--verbose`` also shows them live. The capture works on file
descriptor 2 itself, so that native code and subprocesses (Prefect's temporary server)
are caught too: a thread reads what they write, copies it into the log, and turns the
lines that count work (COLMAP's ``Processed file [i/n]``) into progress.
"""

from __future__ import annotations

import io
import logging
import os
import re
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from damwatch.progress import advance, listening

__all__ = ["RunConsole", "run_console"]

# COLMAP's (glog) lines that count work: the stage each advances, and what to add to the
# count for the items it has finished (a block is announced when it starts; an image is
# registered beside the num_reg_frames already there)
_COUNTED = (
    (re.compile(r"Processed file \[(\d+)/(\d+)\]"), "sfm: features", 0),
    (re.compile(r"Processing block \[(\d+)/(\d+)"), "sfm: matching", -1),  # exhaustive
    (re.compile(r"Processing image \[(\d+)/(\d+)\]"), "sfm: matching", -1),  # spatial
    (re.compile(r"Registering image #\d+ \(num_reg_frames=(\d+)\)"), "sfm: mapping", 1),
)


class RunConsole:
    """The progress display of one command; see :func:`run_console`."""

    def __init__(self, console: Console, log: IO[str], verbose: bool) -> None:
        self.console = console
        self._log = log
        self._lock = threading.Lock()
        self._tasks: dict[str, TaskID] = {}
        self.progress = Progress(
            SpinnerColumn(finished_text="[green]✓[/]"),
            TextColumn("{task.description:<16}"),
            BarColumn(bar_width=30),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("eta"),
            TimeRemainingColumn(),
            console=console,
            transient=False,
            disable=verbose,  # the live log lines would tear a live display apart
        )
        self._verbose = verbose

    def update(self, stage: str, done: int, total: int | None) -> None:
        """A :data:`damwatch.progress.Listener`: show ``done`` of ``total`` for ``stage``."""
        with self._lock:
            for other, task in self._tasks.items():  # a new stage means the others are done
                if other != stage:
                    self._complete(task)
            if stage not in self._tasks:
                self._tasks[stage] = self.progress.add_task(stage, total=total)
            task = self._tasks[stage]
            known = total if total is not None else self.progress.tasks[task].total  # known before
            self.progress.update(task, completed=done, total=known)
        self.note(f"progress: {stage} {done}/{f'{known:g}' if known is not None else '?'}")

    def note(self, line: str) -> None:
        """One line into the log file."""
        if self._log.closed:  # a subprocess that outlived the command still writing
            return
        self._log.write(line.rstrip("\n") + "\n")
        self._log.flush()

    def captured(self, line: str) -> None:
        """A line written to standard error by anyone (COLMAP, Prefect): log it, count it."""
        self.note(line)
        if self._verbose:
            self.console.print(line.rstrip("\n"), markup=False, highlight=False, soft_wrap=True)
        for pattern, stage, offset in _COUNTED:
            m = pattern.search(line)
            if m:
                numbers = [int(g) for g in m.groups()] + [0]
                advance(stage, numbers[0] + offset, numbers[1] or None)
                break

    def finish(self) -> None:
        """Mark every stage done (a stage that ended without a last count shows complete)."""
        with self._lock:
            for task in self._tasks.values():
                self._complete(task)

    def _complete(self, task: TaskID) -> None:
        """Show a stage as done at the count it reached (caller holds the lock)."""
        t = self.progress.tasks[task]
        if not t.finished:
            self.progress.update(task, total=t.completed or 1, completed=t.completed or 1)


@contextmanager
def run_console(log_file: Path | None, *, verbose: bool = False) -> Iterator[RunConsole]:
    """Capture standard error and the log records into ``log_file``; show progress on stdout.

    Parameters
    ----------
    log_file
        Where the full log goes (its folder is created; an earlier log is replaced);
        ``None``: progress only, nothing captured.
    verbose
        Also show every log line live (and no progress bars).

    Yields
    ------
    RunConsole
        Its ``console`` prints what the command says while it runs.
    """
    console = Console(file=sys.stdout, highlight=False)
    if log_file is None:
        run = RunConsole(console, io.StringIO(), verbose)
        with run.progress, listening(run.update):
            yield run
            run.finish()
        return
    log_file.parent.mkdir(parents=True, exist_ok=True)
    with log_file.open("w", encoding="utf-8") as log:
        run = RunConsole(console, log, verbose)
        sys.stderr.flush()
        saved_fd = os.dup(2)
        read_fd, write_fd = os.pipe()
        os.dup2(write_fd, 2)
        os.close(write_fd)
        reader = threading.Thread(target=_pump, args=(read_fd, run), name="damwatch-log", daemon=True)
        reader.start()
        handler = _LogHandler(run)
        root = logging.getLogger()
        root.addHandler(handler)
        level = root.level
        root.setLevel(min(level, logging.INFO) if level else logging.INFO)
        chatty = logging.getLogger("httpx")  # a line per request to the Prefect server
        chatty_level = chatty.level
        chatty.setLevel(logging.WARNING)
        try:
            with run.progress, listening(run.update):
                yield run
                run.finish()
        finally:
            root.removeHandler(handler)
            root.setLevel(level)
            chatty.setLevel(chatty_level)
            sys.stderr.flush()
            os.dup2(saved_fd, 2)  # closes the pipe's last writer: the reader sees its end
            os.close(saved_fd)
            reader.join(timeout=5)


def _pump(fd: int, run: RunConsole) -> None:
    with os.fdopen(fd, "r", encoding="utf-8", errors="replace") as pipe:
        for line in pipe:
            run.captured(line)


class _LogHandler(logging.Handler):
    """Python log records (Prefect's, damwatch's) into the run's log file."""

    def __init__(self, run: RunConsole) -> None:
        super().__init__(logging.INFO)
        self.run = run
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith("prefect"):  # Prefect's own handler writes these to stderr
            return
        try:
            self.run.captured(self.format(record))
        except Exception:  # a log record must never break the run
            self.handleError(record)
