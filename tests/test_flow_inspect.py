"""The inspection end to end on the session's tiny twin: every stage, the tables, a flight
without GCPs placed with the dam's current transform, a failed stage, schedules."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import pandas as pd
import pytest

from damwatch import store
from damwatch.damconfig import load_dam_config
from damwatch.dataset import DamData, InspectionOutputs
from damwatch.errors import ConfigError
from damwatch.params import Params
from damwatch.query import named_query
from tests._procs import alive

pytestmark = [pytest.mark.flow, pytest.mark.usefixtures("prefect_server")]
EPOCH = "2024-05-06"


def _cli(*args: str, cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=os.environ | env,
        timeout=600,
        check=False,
    )


@pytest.fixture(scope="module")
def inspected(tiny_inspection: tuple[Path, dict, Path]) -> tuple[Path, dict]:  # type: ignore[type-arg]
    """The session's inspection of the tiny twin (the tests here re-run it into its folder)."""
    results, summary, _ = tiny_inspection
    return results, summary


def test_every_stage_runs_and_the_tables_hold_the_flight(tiny_twin: Path, inspected: tuple) -> None:  # type: ignore[type-arg]
    results, summary = inspected
    stages = summary["stages"]
    assert summary["status"] == "complete" and summary["failed"] == []
    assert {n: s["status"] for n, s in stages.items()} == {
        "sfm": "done",
        "localise": "done",
        "detect": "done",  # the shipped detector, sliced
        "thermal": "done",
        "compare": "done",
        "trend": "done",
        "report": "done",
    }
    assert summary["transform_source"] == f"fitted on this flight ({EPOCH})"
    dam = InspectionOutputs(results, load_dam_config(DamData(tiny_twin).dam_config).name)
    run = dam.epoch(EPOCH)
    assert json.loads(run.summary.read_text()) == summary
    assert dam.current_transform.read_bytes() == run.sfm.transform.read_bytes()
    assert stages["localise"]["targets"] > 0 and stages["sfm"]["registered"] >= 0.9 * stages["sfm"]["images"]
    # the detector searched the zoom shots (8, one per person) and not the 800 px wide frames
    # (7-34 cm a pixel, coarser than detect.predict.max_gsd_m); what it found is in the
    # table and what localise placed
    from damwatch.detect.weights import model_hash, resolve_weights

    assert (stages["detect"]["images"], stages["detect"]["too_coarse"]) == (8, stages["sfm"]["images"])
    assert stages["detect"]["model"] == model_hash(resolve_weights(Params().detect.predict.weights))
    found = store.read(dam.tables, "detections", dam=dam.dam)
    assert len(found) == stages["detect"]["detections"] and set(found["epoch"]) <= {EPOCH}
    on_boards = json.loads(run.detect.summary.read_text())["on_gcp_boards"]  # the registration's boards
    assert stages["detect"]["on_gcp_boards"] == len(on_boards)
    assert all(set(h) == {"image", "line", "gcp", "score"} for h in on_boards)
    located = json.loads(run.localise.summary.read_text())
    assert located["labels"] == str(run.detect.labels)  # what the detector found, placed
    assert stages["thermal"]["anomalies"] >= 1
    # each stage's own JSON: its counts and its wall time
    for doc in (run.sfm.registration, run.detect.summary, run.localise.summary, run.thermal.summary):
        assert json.loads(doc.read_text())["seconds"] > 0, doc
    for doc in (run.compare.summary, dam.trend.summary):
        assert json.loads(doc.read_text())["seconds"] > 0, doc
    assert all(s["seconds"] > 0 for s in stages.values()), stages
    # the registered cloud sits on the scan, and no worse than the GNSS-only one
    assert abs(stages["compare"]["after_median_m"]) < 0.05
    assert stages["compare"]["after_rms_m"] <= stages["compare"]["before_rms_m"] + 0.01
    # one tables folder for the dam's stages, queryable across them
    for table in ("transform_residuals", "targets", "alerts", "seepage", "surface_compare"):
        rows = store.read(dam.tables, table, dam=dam.dam)
        assert not rows.empty and set(rows["epoch"]) <= {EPOCH, f"{EPOCH}.gcp"}, table
    assert not named_query(dam.tables, "seepage_per_epoch").empty

    # the report: one page that needs nothing from outside
    assert stages["report"]["page"] == str(results / "report" / dam.dam / EPOCH / "index.html")
    page = dam.report(EPOCH).read_text(encoding="utf-8")
    assert re.search(r"<(script|img|link)[^>]+(src|href)=[\"']https?:", page) is None
    assert page.count("data:image/png;base64,") >= 3  # the plan view, thumbnails, figures
    assert "Plotly.newPlot" in page and f"{dam.dam} — inspection of {EPOCH}" in page
    registration = json.loads(run.sfm.registration.read_text())
    for gcp in registration["registration"]["report"]["points"]:
        assert f"<td>{gcp['name']}</td>" in page  # each GCP's residuals, Table 6 form
    assert dam.inspected() == [EPOCH]
    from flows.inspect import pending_epochs

    assert pending_epochs(DamData(tiny_twin).dam_config, results) == []


def _dam_folder(twin: Path, folder: Path) -> Path:
    """A folder of dam files holding the twin's, unscheduled, its data named (and its GCP
    file beside it: a dam file's own files lie in its folder)."""
    folder.mkdir()
    config = DamData(twin).dam_config
    text = config.read_text()
    unscheduled = "".join(line for line in text.splitlines(keepends=True) if not line.startswith("schedule:"))
    (folder / "twin.yaml").write_text(unscheduled + f"\ndata: {twin}\n")
    gcps = load_dam_config(config).gcp_file  # resolved: inside the twin's folder
    if gcps is not None:
        shutil.copy(gcps, folder / gcps.name)
    return folder


def test_damwatch_run_killed_at_three_stages_then_run_again(
    tiny_twin: Path, tiny_inspection: tuple, tmp_path: Path
) -> None:  # type: ignore[type-arg]
    """`damwatch run` killed with SIGKILL once its SfM, its localisation and its thermal
    stage have written their outputs, then run to the end: no server left running, no
    temporary file left, the tables as the uninterrupted run wrote them.

    The first and the last run start their own temporary Prefect server (an empty home,
    as a new user has): the first one's is orphaned by the kill and the last run ends it;
    the two between use the session's server (a server start each would add ~30 s, and
    what they show is the kill). All share this session's task results (cache hits), so
    a kill lands while outputs are written."""
    clean = tiny_inspection[2] / "tables"  # as the uninterrupted inspection wrote them
    name = load_dam_config(DamData(tiny_twin).dam_config).name
    dams, out = _dam_folder(tiny_twin, tmp_path / "dams"), tmp_path / "results"
    run = InspectionOutputs(out, name).epoch(EPOCH)
    home = tmp_path / "home"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_API")} | {
        "PREFECT_HOME": str(home),
        "PREFECT_RESULTS_LOCAL_STORAGE_PATH": str(Path(os.environ["PREFECT_HOME"]) / "storage"),
    }
    cmd = [
        sys.executable,
        "-m",
        "cli",
        "run",
        "--dam",
        name,
        "--dams",
        str(dams),
        "--results",
        str(out),
    ]
    session = env | {"PREFECT_API_URL": os.environ["PREFECT_API_URL"]}
    records, servers = home / "damwatch-servers", set()
    for stage, last_file, run_env in (
        ("sfm", run.sfm.transform, env),
        ("localise", run.localise.summary, session),
        ("thermal", run.thermal.summary, session),
    ):
        proc = subprocess.Popen(
            cmd, env=run_env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        deadline = time.monotonic() + 300
        while not last_file.is_file():
            assert proc.poll() is None, f"the run ended before its {stage} stage was done"
            assert time.monotonic() < deadline, f"no {stage} result in 5 minutes"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        assert not run.summary.is_file(), f"the run finished before it was killed after its {stage} stage"
        servers |= {int(json.loads(r.read_text())["server_pid"]) for r in records.glob("*.json")}

    last = subprocess.run(
        cmd, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False
    )
    assert last.returncode == 0, last.stdout + last.stderr
    assert json.loads(run.summary.read_text())["status"] == "complete"
    assert "images registered" in last.stdout and "fence alert" in last.stdout  # the stages in words
    # the killed first run's server was ended by the last run, which ended its own too
    assert len(servers) == 1 and not [pid for pid in servers if alive(pid)]
    assert list(records.glob("*.json")) == []
    assert [p for p in out.rglob("*") if p.name.endswith(".tmp")] == []
    for table in sorted(store.TABLES):
        got, want = store.read(out / "tables", table), store.read(clean, table)
        assert len(got) == len(want), (table, len(got), len(want))
        if len(want):
            got, want = (f.sort_values(list(f.columns)).reset_index(drop=True) for f in (got, want))
            pd.testing.assert_frame_equal(got, want, check_exact=False, atol=1e-9)


def test_an_inspection_on_record_is_not_run_again_until_something_changes(
    tiny_twin: Path,
    inspected: tuple,  # type: ignore[type-arg]
) -> None:
    from damwatch.params import FenceParams
    from flows.inspect import inspect_flow

    results, first = inspected
    dam = InspectionOutputs(results, load_dam_config(DamData(tiny_twin).dam_config).name)
    again = inspect_flow(DamData(tiny_twin).dam_config, EPOCH, results)
    assert again["up_to_date"] is True and again["stages"] == first["stages"]
    assert again["seconds"] < 5 and json.loads(dam.epoch(EPOCH).summary.read_text()) == first

    dam.report(EPOCH).unlink()  # an output gone: the stages run (from the task cache) and remake it
    remade = inspect_flow(DamData(tiny_twin).dam_config, EPOCH, results)
    assert "up_to_date" not in remade and remade["stages"]["sfm"]["cached"] is True
    assert dam.report(EPOCH).is_file() and remade["inputs"]["key"] == first["inputs"]["key"]
    assert inspect_flow(DamData(tiny_twin).dam_config, EPOCH, results)["up_to_date"] is True

    changed = Params(fence=FenceParams(dwell_radius_m=3.0))  # a param: run again
    rerun = inspect_flow(DamData(tiny_twin).dam_config, EPOCH, results, changed)
    assert "up_to_date" not in rerun and rerun["inputs"]["key"] != first["inputs"]["key"]
    forced = inspect_flow(DamData(tiny_twin).dam_config, EPOCH, results, changed, force=True)
    assert (
        "up_to_date" not in forced
        and forced["stages"]["localise"]["targets"] == rerun["stages"]["localise"]["targets"]
    )


def test_the_inspection_key_follows_what_the_inspection_depends_on(tiny_twin: Path, tmp_path: Path) -> None:
    from flows.inspect import inspection_key

    twin = tmp_path / "D"
    shutil.copytree(tiny_twin, twin, copy_function=shutil.copyfile)
    data = DamData(twin)
    cfg = load_dam_config(data.dam_config)
    flight, results = data.epoch(EPOCH).path, tmp_path / "results"

    def key(**change: object) -> str:
        args: dict[str, object] = {"params": Params(), "use_gcps": True, "results": results} | change
        return inspection_key(load_dam_config(data.dam_config), flight, **args)["key"]  # type: ignore[arg-type]

    base = key()
    assert key() == base and inspection_key(cfg, flight, Params(), True, results)["key"] == base
    assert key(use_gcps=False) != base and key(results=tmp_path / "elsewhere") != base
    assert key(params=Params(fence={"dwell_radius_m": 3.0})) != base  # type: ignore[arg-type]
    image = sorted(data.epoch(EPOCH).images().glob("*.JPG"))[0]
    image.write_bytes(image.read_bytes() + b"\0")  # one byte of one image
    assert key() != base
    after_image = key()
    assert cfg.gcp_file is not None
    cfg.gcp_file.write_text(cfg.gcp_file.read_text() + "\n")  # the GCP file the dam file names
    assert key() != after_image


def test_a_flight_without_gcps_is_placed_with_the_current_transform(
    tiny_twin: Path, inspected: tuple
) -> None:  # type: ignore[type-arg]
    from flows.inspect import inspect_flow

    results, first = inspected
    again = inspect_flow(DamData(tiny_twin).dam_config, EPOCH, results, use_gcps=False)
    assert again["status"] == "complete" and again["stages"]["sfm"]["cached"] is True
    assert again["transform_source"] == "the dam's current transform (this flight has no GCPs)"
    name = load_dam_config(DamData(tiny_twin).dam_config).name
    assert again["transform"] == str(InspectionOutputs(results, name).current_transform)
    # the same transform, so the same people
    assert again["stages"]["localise"]["targets"] == first["stages"]["localise"]["targets"]
    # placed with the current transform: up to date only while that transform is unchanged
    config = DamData(tiny_twin).dam_config
    assert inspect_flow(config, EPOCH, results, use_gcps=False)["up_to_date"] is True
    current = InspectionOutputs(results, name).current_transform
    current.write_text(current.read_text() + "\n")
    assert "up_to_date" not in inspect_flow(config, EPOCH, results, use_gcps=False)


def test_without_gcps_or_a_current_transform_the_flight_is_refused(tiny_twin: Path, tmp_path: Path) -> None:
    from flows.inspect import inspect_flow

    with pytest.raises(ConfigError, match="no GCPs seen in this flight and no current transform"):
        inspect_flow(DamData(tiny_twin).dam_config, EPOCH, tmp_path / "r", use_gcps=False)
    with pytest.raises(ConfigError, match=r"no epoch '2030-01-01' \(epochs there: 2024-05-06\)"):
        inspect_flow(DamData(tiny_twin).dam_config, "2030-01-01", tmp_path / "r")


def test_a_failed_stage_is_recorded_and_the_others_run(
    tiny_twin: Path, inspected: tuple, tmp_path: Path
) -> None:  # type: ignore[type-arg]
    from flows.inspect import inspect_flow

    results, _ = inspected
    twin = tmp_path / "D"
    shutil.copytree(tiny_twin, twin, copy_function=shutil.copyfile)
    for tif in DamData(twin).epoch(EPOCH).thermal.glob("*.tif"):
        tif.write_bytes(b"not a TIFF")  # every thermal image unreadable
    summary = inspect_flow(DamData(twin).dam_config, EPOCH, results)
    assert summary["status"] == "partial" and summary["failed"] == ["thermal"]
    assert summary["stages"]["thermal"]["error"].startswith("no thermal image could be used (")
    assert (
        summary["stages"]["localise"]["status"] == "done" and summary["stages"]["compare"]["status"] == "done"
    )


def test_the_run_and_serve_commands(tiny_twin: Path, inspected: tuple, tmp_path: Path) -> None:  # type: ignore[type-arg]
    from flows.inspect import dam_deployments

    results, _ = inspected
    dams = _dam_folder(tiny_twin, tmp_path / "dams")
    text = DamData(tiny_twin).dam_config.read_text()
    name = load_dam_config(DamData(tiny_twin).dam_config).name
    (dams / "west.yaml").write_text(text.replace(f"name: {name}", "name: west"))  # its schedule kept
    done = _cli("run", "--dam", name, "--dams", str(dams), "--results", str(results), cwd=tmp_path)
    assert done.returncode == 0 and "every flight is inspected already" in done.stdout, done.stderr
    unknown = _cli("run", "--dam", "east", "--dams", str(dams), cwd=tmp_path)
    assert (
        unknown.returncode == 1
        and "no dam named 'east'" in unknown.stderr
        and f"{name}, west" in unknown.stderr
    )
    no_server = _cli("serve", str(dams), cwd=tmp_path, PREFECT_API_URL="")
    assert no_server.returncode == 1 and "needs a Prefect server that keeps running" in no_server.stderr
    assert "Traceback" not in unknown.stderr + no_server.stderr

    deployments = {d.name: d for d in dam_deployments(dams, results)}
    assert set(deployments) == {name, "west"}
    west = deployments["west"]
    assert [s.schedule.cron for s in west.schedules] == ["0 9 * * 1"] and not deployments[name].schedules
    assert west.parameters["dam_config"] == str((dams / "west.yaml").resolve())
    assert west.parameters["results"] == str(results.resolve())


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for(
    check: Callable[[], object], what: str, seconds: float, *procs: subprocess.Popen[str]
) -> object:
    """Poll ``check`` until it returns something truthy; fail naming ``what`` (and a dead process)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        for p in procs:
            if p.poll() is not None:
                pytest.fail(f"{what}: {p.args[:3]} exited with {p.returncode}")
        try:
            found = check()
        except httpx.HTTPError:
            found = None
        if found:
            return found
        time.sleep(1.0)
    pytest.fail(f"{what}: not within {seconds:.0f} s")


def test_a_served_deployment_runs_on_a_real_prefect_server(
    tiny_twin: Path,
    inspected: tuple,  # type: ignore[type-arg]
    tmp_path: Path,
) -> None:
    """``prefect server start`` on 127.0.0.1 with a new home; ``damwatch serve`` on it; a run of
    the dam's deployment triggered through the server's API completes and writes the tables.

    The module's results folder with the flight's inspection record and every table taken
    away, so that the flight is to be inspected again and the tables must be written anew;
    the serving process shares the session's result storage, so the stages the module's
    inspection computed are cache hits (the reconstruction's among them).
    """
    from prefect.settings import PREFECT_LOCAL_STORAGE_PATH

    from flows.inspect import pending_epochs

    name = load_dam_config(DamData(tiny_twin).dam_config).name
    dams = tmp_path / "dams"
    dams.mkdir()
    (dams / "dam.yaml").symlink_to(DamData(tiny_twin).dam_config)  # its GCP and zone files beside it
    results = inspected[0]
    dam = InspectionOutputs(results, name)
    dam.epoch(EPOCH).summary.unlink()
    shutil.rmtree(dam.tables)
    assert pending_epochs(DamData(tiny_twin).dam_config, results) == [EPOCH]
    port = str(_free_port())
    api = f"http://127.0.0.1:{port}/api"
    home = tmp_path / "server-home"  # no database yet: the server migrates a new one
    env = os.environ | {
        "PREFECT_HOME": str(home),
        "PREFECT_API_URL": api,
        "PREFECT_LOCAL_STORAGE_PATH": str(PREFECT_LOCAL_STORAGE_PATH.value()),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    }
    env.pop("PREFECT_API_DATABASE_CONNECTION_URL", None)
    env.pop("PREFECT_SERVER_DATABASE_CONNECTION_URL", None)
    logs = {n: (tmp_path / f"{n}.log").open("w") for n in ("server", "serve")}
    prefect = str(Path(sys.executable).parent / "prefect")
    server = subprocess.Popen(
        [prefect, "server", "start", "--host", "127.0.0.1", "--port", port],
        env=env, cwd=tmp_path, stdout=logs["server"], stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    served = None
    try:
        _wait_for(lambda: httpx.get(f"{api}/health", timeout=5).is_success, "the server", 300, server)
        served = subprocess.Popen(
            [sys.executable, "-m", "cli", "serve", str(dams), "--results", str(results)],
            env=env, cwd=tmp_path, stdout=logs["serve"], stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        url = f"{api}/deployments/name/scheduled-inspection/{name}"
        deployment = _wait_for(
            lambda: (r := httpx.get(url, timeout=5)).is_success and r.json(), "the deployment", 120, served
        )
        assert isinstance(deployment, dict) and deployment["parameters"]["results"] == str(results.resolve())
        create = f"{api}/deployments/{deployment['id']}/create_flow_run"
        run = _wait_for(  # a server still busy with its start answers 503 for a while
            lambda: (r := httpx.post(create, json={}, timeout=10)).is_success and r.json(),
            "the run",
            120,
            served,
        )
        assert isinstance(run, dict)
        run_url = f"{api}/flow_runs/{run['id']}"

        def finished() -> dict | None:  # type: ignore[type-arg]
            state = httpx.get(run_url, timeout=5).json()["state"]
            return state if state["type"] in ("COMPLETED", "FAILED", "CRASHED", "CANCELLED") else None

        state = _wait_for(finished, "the flow run", 600, served)
        assert isinstance(state, dict) and state["type"] == "COMPLETED", (tmp_path / "serve.log").read_text()
        # SIGTERM (a service manager's stop) ends `damwatch serve` within 10 s
        t0 = time.monotonic()
        served.send_signal(signal.SIGTERM)
        code = served.wait(timeout=30)
        stopped_s = time.monotonic() - t0
        assert stopped_s < 10.0 and code in (0, 128 + signal.SIGTERM, -signal.SIGTERM), (code, stopped_s)
    finally:
        for p in (served, server):
            if p is not None:
                p.terminate()
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
        for f in logs.values():
            f.close()
    assert dam.inspected() == [EPOCH]
    summary = json.loads(dam.epoch(EPOCH).summary.read_text())
    assert summary["status"] == "complete" and summary["failed"] == []
    sfm = summary["stages"]["sfm"]
    assert sfm["cached"] is True and sfm["registered"] >= 0.9 * sfm["images"]
    assert summary["stages"]["localise"]["targets"] > 0
    first_detect = inspected[1]["stages"]["detect"]  # the same model, the same images
    assert summary["stages"]["detect"]["detections"] == first_detect["detections"]
    for table in ("targets", "alerts", "detections", "seepage", "surface_compare"):
        assert not store.read(dam.tables, table, dam=name).empty, table
