"""The inspection report in a real browser: headless Chromium (Debian's ``chromium``) opens
the page of an inspected tiny twin with the network closed, lets its scripts run, and the
test checks the screenshot, every section and the 3D view — and that the page asked for
nothing beyond itself.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``):
no port is opened, and the page's own requests are the ``Network.requestWillBeSent``
events of its tab. Besides, every name resolves to nothing and every connection goes to
a closed local port (``--host-resolver-rules``, ``--proxy-server``), and Chromium's own
network log (``--log-net-log``) must hold no request that the page started.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import queue
import shutil
import socket
import subprocess
import threading
import time
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from damwatch.damconfig import load_dam_config
from damwatch.dataset import DamData, InspectionOutputs

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = [
    pytest.mark.flow,
    pytest.mark.usefixtures("prefect_server"),
    pytest.mark.skipif(
        CHROMIUM is None,
        reason="Debian's chromium is not installed (make test installs it: apt-get install chromium)",
    ),
]
EPOCH = "2024-05-06"
WIDTH, HEIGHT = 1280, 4000
SECTIONS = (
    "The run",
    "GCP residuals (registration, dam frame)",
    "Transform",
    "People located",
    "Plan: fence zones, people, alerts, seepage",
    "Seepage anomalies",
    "SfM cloud against the laser scan",
    "3D view",
)
"""The page's section headings, in order (damwatch.report.render_report)."""

# What each section holds after the page's scripts ran, read in the page itself.
_SECTIONS_JS = """
(() => {
  const out = [];
  for (const h of document.querySelectorAll('h2')) {
    const s = {title: h.textContent.trim(), text: '', rows: 0, images: 0, plots: 0, gl: 0, svgs: 0};
    for (let n = h.nextElementSibling; n && n.tagName !== 'H2'; n = n.nextElementSibling) {
      if (n.tagName !== 'SCRIPT') s.text += (n.innerText ?? n.textContent ?? '').trim();
      s.rows += n.querySelectorAll('tbody tr').length;
      s.images += (n.tagName === 'IMG' ? 1 : 0) + n.querySelectorAll('img').length;
      s.plots += n.querySelectorAll('.plot-container').length;
      s.gl += n.querySelectorAll('.plot-container canvas').length;
      s.svgs += n.querySelectorAll('.plot-container svg').length;
    }
    out.push(s);
  }
  const webglMissing = [...document.querySelectorAll('p')].some(
    p => p.textContent.includes('WebGL is not supported'));
  return JSON.stringify({sections: out, webglMissing, ready: document.readyState});
})()
"""


class _Browser:
    """Headless Chromium on a DevTools pipe: commands out on fd 3, answers in on fd 4."""

    def __init__(self, profile: Path, net_log: Path) -> None:
        assert CHROMIUM is not None
        with socket.socket() as s:  # a local port that nothing listens on
            s.bind(("127.0.0.1", 0))
            closed_port = s.getsockname()[1]
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()
        args = [
            CHROMIUM,
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-unsafe-swiftshader",  # WebGL in software, for plotly's 3D scene
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-default-apps",
            "--disable-extensions",
            "--host-resolver-rules=MAP * ~NOTFOUND",
            f"--proxy-server=http://127.0.0.1:{closed_port}",
            f"--user-data-dir={profile}",
            f"--log-net-log={net_log}",
            f"--window-size={WIDTH},{HEIGHT}",
            "--remote-debugging-pipe",
            "about:blank",
        ]
        # the pipes put on fds 3 and 4 by a shell just before it becomes chromium
        on_3_and_4 = f'exec "$@" 3<&{to_chrome_r} 4>&{from_chrome_w}'
        self._proc = subprocess.Popen(
            ["bash", "-c", on_3_and_4, "chromium", *args],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            pass_fds=(to_chrome_r, from_chrome_w),
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._next_id = 0
        self._answers: dict[int, dict[str, Any]] = {}
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self._cv = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        buffer = b""
        while chunk := os.read(self._from_chrome, 1 << 20):
            buffer += chunk
            *messages, buffer = buffer.split(b"\0")
            for raw in messages:
                msg = json.loads(raw)
                if "id" in msg:
                    with self._cv:
                        self._answers[msg["id"]] = msg
                        self._cv.notify_all()
                else:
                    self.events.put(msg)

    def call(self, method: str, session: str | None = None, timeout: float = 120, **params: Any) -> Any:
        """Send one command and wait for its answer's ``result``."""
        self._next_id += 1
        ident = self._next_id
        msg: dict[str, Any] = {"id": ident, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._to_chrome, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        with self._cv:
            while ident not in self._answers:
                left = deadline - time.monotonic()
                if left <= 0 or self._proc.poll() is not None:
                    raise TimeoutError(f"chromium gave no answer to {method}")
                self._cv.wait(min(left, 1.0))
            answer = self._answers.pop(ident)
        if "error" in answer:
            raise RuntimeError(f"{method}: {answer['error']}")
        return answer.get("result", {})

    def close(self) -> None:
        with contextlib.suppress(TimeoutError, RuntimeError, OSError):
            self.call("Browser.close", timeout=20)
        try:
            self._proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        os.close(self._to_chrome)


def _open_page(page: Path, work: Path, *, wait_for_plot: bool = True) -> dict[str, Any]:
    """Load ``page`` in headless Chromium, wait for plotly; the page's requests, its
    sections as rendered, a screenshot (and one of the 3D view) and the DOM after scripts."""
    browser = _Browser(work / "profile", work / "net-log.json")
    try:
        target = browser.call("Target.createTarget", url="about:blank")["targetId"]
        session = browser.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Network", "Page", "Runtime"):
            browser.call(f"{domain}.enable", session)
        browser.call(
            "Emulation.setDeviceMetricsOverride",
            session,
            width=WIDTH,
            height=HEIGHT,
            deviceScaleFactor=1,
            mobile=False,
        )
        browser.call("Page.navigate", session, url=page.resolve().as_uri())
        deadline = time.monotonic() + 120
        rendered: dict[str, Any] = {}
        while time.monotonic() < deadline:  # plotly draws after the load event
            value = browser.call("Runtime.evaluate", session, expression=_SECTIONS_JS, returnByValue=True)
            if "exceptionDetails" in value:
                raise AssertionError(f"the page's sections: {value['exceptionDetails']}")
            rendered = json.loads(value["result"]["value"])
            three_d = [s for s in rendered["sections"] if s["title"] == "3D view"]
            drawn = bool(three_d and three_d[0]["gl"] and three_d[0]["svgs"])
            if rendered["ready"] == "complete" and (drawn or not wait_for_plot):
                break
            time.sleep(0.5)
        if wait_for_plot:
            time.sleep(1.0)  # a frame for WebGL to draw into
        shot = browser.call("Page.captureScreenshot", session, format="png")["data"]
        view = ""
        if wait_for_plot:
            box = browser.call(
                "Runtime.evaluate",
                session,
                expression="JSON.stringify(document.querySelector('.plot-container').getBoundingClientRect())",
                returnByValue=True,
            )["result"]["value"]
            rect = json.loads(box)
            clip = {k: rect[k] for k in ("x", "y", "width", "height")} | {"scale": 1}
            view = browser.call(
                "Page.captureScreenshot", session, format="png", clip=clip, captureBeyondViewport=True
            )["data"]
        dom = browser.call(
            "Runtime.evaluate", session, expression="document.documentElement.outerHTML", returnByValue=True
        )["result"]["value"]
    finally:
        browser.close()
    requests = []
    while not browser.events.empty():
        event = browser.events.get()
        if event.get("method") == "Network.requestWillBeSent":
            requests.append(event["params"]["request"]["url"])
    return {
        "requests": requests,
        "rendered": rendered,
        "png": base64.b64decode(shot),
        "png_3d": base64.b64decode(view),
        "dom": dom,
        "net_log": json.loads((work / "net-log.json").read_text(encoding="utf-8")),
    }


def _page_requests_in_net_log(net_log: dict[str, Any]) -> list[str]:
    """URLs of network requests that a page started (Chromium's own housekeeping, such as
    its update check, has no initiator origin; file: and data: never reach the network)."""
    kinds = {v: k for k, v in net_log["constants"]["logEventTypes"].items()}
    urls = []
    for event in net_log["events"]:
        params = event.get("params") or {}
        started = kinds.get(event["type"]) == "URL_REQUEST_START_JOB" and "url" in params
        if started and params.get("initiator") != "not an origin":
            urls.append(params["url"])
    return urls


class _Headings(HTMLParser):
    """Every ``<h2>``'s text, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.found: list[str] = []
        self._in = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "h2":
            self._in, self.found = True, [*self.found, ""]

    def handle_endtag(self, tag: str) -> None:
        self._in = self._in and tag != "h2"

    def handle_data(self, data: str) -> None:
        if self._in:
            self.found[-1] += data


@pytest.fixture(scope="module")
def opened(
    tiny_twin: Path,
    tiny_inspection: tuple[Path, dict[str, Any], Path],
    tmp_path_factory: pytest.TempPathFactory,
) -> dict[str, Any]:
    """The session's inspection of the tiny twin, its report page (as first written) opened in Chromium."""
    _, summary, pristine = tiny_inspection
    dam = InspectionOutputs(pristine, load_dam_config(DamData(tiny_twin).dam_config).name)
    page = dam.report(EPOCH)
    assert summary["stages"]["report"]["status"] == "done" and page.is_file()
    return _open_page(page, tmp_path_factory.mktemp("chromium")) | {"summary": summary}


def test_the_page_asks_for_nothing_beyond_itself(opened: dict[str, Any]) -> None:
    assert opened["requests"], "the tab reported no request at all: the page itself should be one"
    assert all(url.startswith(("file:", "data:")) for url in opened["requests"]), opened["requests"]
    assert _page_requests_in_net_log(opened["net_log"]) == []


def test_the_screenshot_is_the_rendered_page(opened: dict[str, Any]) -> None:
    import cv2

    png = opened["png"]
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")  # IHDR
    assert (width, height) == (WIDTH, HEIGHT)
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[:2] == (HEIGHT, WIDTH)
    assert float(image.std()) > 10.0  # not one colour
    ink = (image < 200).any(axis=2)  # text, tables, figures
    rows_with_ink = ink.any(axis=1).mean()
    assert ink.mean() > 0.01 and rows_with_ink > 0.3, (ink.mean(), rows_with_ink)


def test_every_section_is_there_and_holds_something(opened: dict[str, Any]) -> None:
    headings = _Headings()
    headings.feed(opened["dom"])
    assert [h.strip() for h in headings.found] == list(SECTIONS)
    sections = {s["title"]: s for s in opened["rendered"]["sections"]}
    assert list(sections) == list(SECTIONS)
    for title, s in sections.items():
        assert s["text"] or s["images"] or s["plots"], f"section '{title}' is empty"
    stages = opened["summary"]["stages"]
    assert sections["The run"]["rows"] == len(stages) - 1  # every stage but the report itself
    assert sections["GCP residuals (registration, dam frame)"]["rows"] >= 3
    assert sections["Transform"]["rows"] >= 4 and "σ₀" in sections["Transform"]["text"]
    assert sections["Plan: fence zones, people, alerts, seepage"]["images"] == 1
    assert sections["Seepage anomalies"]["rows"] == stages["thermal"]["anomalies"]
    assert sections["Seepage anomalies"]["images"] >= 1  # the trend's figures
    assert sections["SfM cloud against the laser scan"]["rows"] >= 2  # before and after
    if stages["detect"]["status"] == "done" and stages["localise"]["targets"]:
        assert sections["People located"]["images"] >= 1  # thumbnails from the images
    else:
        assert "no people located" in sections["People located"]["text"]


def test_plotly_drew_the_3d_view(opened: dict[str, Any]) -> None:
    view = next(s for s in opened["rendered"]["sections"] if s["title"] == "3D view")
    assert view["plots"] == 1 and view["svgs"] >= 1 and view["gl"] >= 1
    assert not opened["rendered"]["webglMissing"]
    assert 'class="plot-container plotly"' in opened["dom"]
    import cv2

    image = cv2.imdecode(np.frombuffer(opened["png_3d"], np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 300
    # the cloud's points drawn by WebGL: many pixels neither the white background nor grey axes
    coloured = (image.max(axis=2).astype(int) - image.min(axis=2)) > 30
    assert coloured.mean() > 0.002, coloured.mean()


def test_the_checks_see_a_page_that_asks_for_more(tmp_path: Path) -> None:
    """The same two checks on a page with a remote image and script: both see them."""
    page = tmp_path / "remote.html"
    page.write_text(
        '<!doctype html><html><body><h2>x</h2><img src="http://example.com/a.png">'
        '<script src="https://cdn.example.org/plotly.js"></script></body></html>',
        encoding="utf-8",
    )
    work = tmp_path / "chromium"
    work.mkdir()
    seen = _open_page(page, work, wait_for_plot=False)
    remote = ["http://example.com/a.png", "https://cdn.example.org/plotly.js"]
    assert sorted(u for u in seen["requests"] if not u.startswith("file:")) == remote
    assert sorted(_page_requests_in_net_log(seen["net_log"])) == remote
