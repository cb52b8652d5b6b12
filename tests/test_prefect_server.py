"""The temporary Prefect server never outlives its command: stopped on SIGTERM, and one
left by a command killed outright (SIGKILL) ended by the next command that starts one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from cli.prefect_server import end_orphaned_servers
from tests._procs import alive

# a command that holds a temporary server (an empty PREFECT_HOME, as a new user has)
_HOLD = textwrap.dedent(
    """
    import sys, time
    from cli.prefect_server import prefect_server
    with prefect_server():
        print("up", flush=True)
        time.sleep(600)
    """
)


def _sleeper(*argv: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)", *argv])


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _record(folder: Path, server: int, owner: int) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{server}.json"
    path.write_text(json.dumps({"server_pid": server, "owner_pid": owner}))
    return path


def test_only_a_server_whose_command_is_gone_is_ended(tmp_path: Path) -> None:
    records = tmp_path / "damwatch-servers"
    orphan = _sleeper("uvicorn", "--factory", "prefect.server.api.server:create_app")
    owned = _sleeper("uvicorn", "--factory", "prefect.server.api.server:create_app")
    stranger = _sleeper("something-else")  # a pid reused by another program: never touched
    owner = _sleeper()
    try:
        _record(records, orphan.pid, _dead_pid())
        kept = _record(records, owned.pid, owner.pid)
        _record(records, stranger.pid, _dead_pid())
        (records / "garbage.json").write_text("{not json")
        assert end_orphaned_servers(records) == [orphan.pid]
        orphan.wait(timeout=10)
        assert owned.poll() is None and stranger.poll() is None
        assert sorted(p.name for p in records.iterdir()) == [kept.name]
    finally:
        for p in (orphan, owned, stranger, owner):
            p.kill()
            p.wait()


@pytest.mark.flow
def test_sigterm_stops_the_server_and_sigkill_leaves_it_for_the_next_run(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_API")}
    env["PREFECT_HOME"] = str(tmp_path / "home")
    records = tmp_path / "home" / "damwatch-servers"

    def hold() -> tuple[subprocess.Popen[str], int]:
        proc = subprocess.Popen(
            [sys.executable, "-c", _HOLD],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        assert proc.stdout is not None and proc.stdout.readline().strip() == "up"
        (record,) = records.glob("*.json")
        doc = json.loads(record.read_text())
        assert doc["owner_pid"] == proc.pid and alive(doc["server_pid"])
        return proc, int(doc["server_pid"])

    proc, server = hold()
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 128 + signal.SIGTERM
    assert time.monotonic() - t0 < 15
    deadline = time.monotonic() + 10
    while alive(server) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive(server) and not list(records.glob("*.json"))

    proc, server = hold()
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert alive(server)  # orphaned: nothing ran to stop it
    proc, second = hold()  # the next command ends it before starting its own
    try:
        assert not alive(server) and second != server
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
