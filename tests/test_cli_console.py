"""Long commands: a fresh machine's first Prefect run, progress on the terminal, the full log in a file."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from cli.console import run_console
from damwatch.params import PairsParams, SynthParams
from damwatch.progress import listening
from damwatch.synth.write import write_pairs_dataset

COLMAP_LINE = "I20261216 17:09:09.620094 1404 feature_extraction.cc:270] Processed file [3/25]"


def _cli(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
        check=False,
    )


def _env(home: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    return env | {"PREFECT_HOME": str(home), "PREFECT_SERVER_ANALYTICS_ENABLED": "false"} | extra


@pytest.mark.flow
def test_the_first_flow_on_a_machine_where_prefect_never_ran(tmp_path: Path) -> None:
    """An empty Prefect home, as a new user has: the database is made first, the flow runs."""
    data = tmp_path / "data"
    write_pairs_dataset(data, SynthParams(pairs=PairsParams(n_pairs=14, n_check=20)))
    home = tmp_path / "prefect-home"  # does not exist yet
    out = tmp_path / "out" / "T.json"
    args = ["flow", "fit-transform", "--dam", str(data / "dam.yaml"), "--pairs", str(data / "pairs.csv")]
    r = _cli([*args, "--out", str(out), "--tables", str(tmp_path / "tables")], _env(home), tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Traceback" not in r.stdout + r.stderr and r.stderr == ""
    assert "first run: creating Prefect's database" in r.stdout
    assert (home / "prefect.db").is_file() and out.is_file()
    log = (out.parent / "damwatch.log").read_text()
    assert "Beginning flow run" in log and "Finished in state Completed" in log
    # the second run finds the database: nothing to prepare, and the fit is a cache hit
    again = _cli([*args, "--out", str(out), "--tables", str(tmp_path / "tables")], _env(home), tmp_path)
    assert again.returncode == 0 and "first run" not in again.stdout and "cache hit" in again.stdout


@pytest.mark.flow
def test_an_unreachable_prefect_server_is_one_line(tmp_path: Path) -> None:
    data = tmp_path / "data"
    write_pairs_dataset(data, SynthParams(pairs=PairsParams(n_pairs=14, n_check=20)))
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = _env(tmp_path / "home", PREFECT_API_URL=f"http://127.0.0.1:{port}/api")
    args = ["flow", "fit-transform", "--dam", str(data / "dam.yaml"), "--pairs", str(data / "pairs.csv")]
    r = _cli([*args, "--out", str(tmp_path / "T.json")], env, tmp_path)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "PREFECT_API_URL" in lines[0] and "no Prefect server answers" in lines[0]
    assert not (tmp_path / "T.json").exists()


@pytest.mark.parametrize("verbose", [False, True])
def test_native_stderr_goes_to_the_log_and_counts_as_progress(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], verbose: bool
) -> None:
    """What native code writes on file descriptor 2 (COLMAP, a subprocess) is logged, counted,
    and shown only with --verbose."""
    seen: list[tuple[str, int, int | None]] = []
    log = tmp_path / "run" / "damwatch.log"
    with listening(lambda *a: seen.append(a)), run_console(log, verbose=verbose):
        subprocess.run(["sh", "-c", f"echo '{COLMAP_LINE}' >&2"], check=True)
        subprocess.run(
            [
                "sh",
                "-c",
                "echo 'I2026 incremental_pipeline.cc:620] Registering image #3 (num_reg_frames=4)' >&2",
            ],
            check=True,
        )
    out, err = capfd.readouterr()
    assert COLMAP_LINE in log.read_text()
    assert ("sfm: features", 3, 25) in seen and ("sfm: mapping", 5, None) in seen
    assert err == ""
    assert (COLMAP_LINE in out) is verbose
