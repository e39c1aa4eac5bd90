"""The leaderboard's HTML report in a real browser: headless Chromium (Debian's ``chromium``) driven over
the DevTools protocol on a pipe (``--remote-debugging-pipe``, standard library only).

A small leaderboard (two solver strings on paper-v1) is run with ``ccsbench leaderboard --format html``;
the page is loaded at a laptop viewport (1366×768) and at a phone viewport (390×844, mobile emulation, so
the page's viewport meta tag applies). Checked: one table row per solver, every image loaded
(``complete`` and ``naturalWidth > 0``), no horizontal scrolling of the page itself (wide tables scroll in
their own box), images no wider than the screen, readable text size. Screenshots (viewport and full page)
are saved under ``artifacts/browser/`` (ignored by git through the ``.gitignore`` written there), or under
``$CCSBENCH_ARTIFACTS`` when set. Skipped, saying why, when chromium is not installed (CI installs it).
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOLVERS = ("random", "random[stop_on_leak=false]")
VIEWPORTS = {"laptop": (1366, 768, False), "phone": (390, 844, True)}
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)

#: Evaluated in the page after its load event: everything the assertions need, as JSON.
PAGE_FACTS = """(() => {
  const images = Array.from(document.images).map(i => ({
    alt: i.alt, complete: i.complete, naturalWidth: i.naturalWidth,
    width: i.getBoundingClientRect().width}));
  const rows = Array.from(document.querySelectorAll('table#leaderboard tbody tr'))
    .map(r => r.querySelector('td.solver').textContent);
  const boxes = Array.from(document.querySelectorAll('.scroll')).map(b => b.getBoundingClientRect().right);
  return {rows, images, boxes, innerWidth: window.innerWidth,
    scrollWidth: document.documentElement.scrollWidth, scrollHeight: document.documentElement.scrollHeight,
    fontSize: parseFloat(getComputedStyle(document.body).fontSize)};
})()"""


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class DevTools:
    """A headless Chromium and one page, driven by DevTools protocol messages on fds 3 (in) and 4 (out)."""

    def __init__(self, executable: str, profile: Path, timeout: float = 60.0) -> None:
        self.timeout = timeout
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()

        def wire_pipes() -> None:  # runs in the child before exec: the protocol's fds are 3 and 4
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        args = [executable, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--remote-debugging-pipe"]
        self.process = subprocess.Popen(
            [*args, "about:blank"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            close_fds=False,
            preexec_fn=wire_pipes,
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buffer = b""
        self._next_id = 0
        self._events: list[dict[str, Any]] = []
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self.call("Page.enable", session=True)

    def _read_message(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([self._from_chrome], [], [], remaining)[0]:
                raise TimeoutError("chromium did not answer in time")
            chunk = os.read(self._from_chrome, 1 << 20)
            if not chunk:
                raise ConnectionError("chromium closed the DevTools pipe")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(
        self, method: str, params: dict[str, Any] | None = None, session: bool = False
    ) -> dict[str, Any]:
        """Send one command and return its result (events that arrive meanwhile are kept)."""
        self._next_id += 1
        message: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = self.session
        os.write(self._to_chrome, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self._events.append(reply)

    def wait_for(self, event: str) -> None:
        deadline = time.monotonic() + self.timeout
        while True:
            for i, message in enumerate(self._events):
                if message.get("method") == event and message.get("sessionId") == self.session:
                    del self._events[: i + 1]
                    return
            self._events.append(self._read_message(deadline))

    def open(self, url: str, width: int, height: int, mobile: bool) -> dict[str, Any]:
        """Load ``url`` in a viewport of width × height CSS pixels; returns the page facts."""
        metrics = {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": mobile}
        self.call("Emulation.setDeviceMetricsOverride", metrics, session=True)
        self._events.clear()
        self.call("Page.navigate", {"url": url}, session=True)
        self.wait_for("Page.loadEventFired")
        result = self.call(
            "Runtime.evaluate", {"expression": PAGE_FACTS, "returnByValue": True}, session=True
        )
        return result["result"]["value"]

    def screenshot(self, path: Path, full_height: int | None = None) -> None:
        params: dict[str, Any] = {"format": "png"}
        if full_height is not None:
            metrics = self.call("Page.getLayoutMetrics", session=True)["cssLayoutViewport"]
            width = metrics["clientWidth"]
            clip = {"x": 0, "y": 0, "width": width, "height": full_height, "scale": 1}
            params |= {"captureBeyondViewport": True, "clip": clip}
        data = self.call("Page.captureScreenshot", params, session=True)["data"]
        path.write_bytes(base64.b64decode(data))

    def close(self) -> None:
        with contextlib.suppress(OSError, TimeoutError, ConnectionError, RuntimeError):
            self.call("Browser.close")
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        os.close(self._to_chrome)
        os.close(self._from_chrome)


def artifacts_dir() -> Path:
    """Where screenshots go; the directory ignores itself in git."""
    base = Path(os.environ.get("CCSBENCH_ARTIFACTS", ROOT / "artifacts"))
    base.mkdir(parents=True, exist_ok=True)
    ignore = base / ".gitignore"
    if base == ROOT / "artifacts" and not ignore.exists():
        ignore.write_text("# screenshots and other test artifacts: never committed\n*\n")
    out = base / "browser"
    out.mkdir(exist_ok=True)
    return out


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    """The HTML report of a small leaderboard, produced by the ``ccsbench`` command line."""
    work = tmp_path_factory.mktemp("report")
    args = [sys.executable, "-m", "leaderboard.cli", "leaderboard", "--solvers", ",".join(SOLVERS)]
    args += ["--scenarios", "paper-v1", "--db", str(work / "results.sqlite"), "--format", "html", "--quiet"]
    result = subprocess.run([*args, "--workers", "2"], capture_output=True, text=True, cwd=work, timeout=1200)
    assert result.returncode == 0, result.stderr
    page = work / "leaderboard.html"
    page.write_text(result.stdout, encoding="utf-8")
    return page


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    executable = chromium_path()
    if executable is None:
        pytest.skip("chromium is not installed (apt-get install chromium; .ci/run installs it)")
    devtools = DevTools(executable, tmp_path_factory.mktemp("chromium-profile"))
    try:
        yield devtools
    finally:
        devtools.close()


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_report_renders_in_chromium(browser, report, viewport):
    width, height, mobile = VIEWPORTS[viewport]
    facts = browser.open(report.as_uri(), width, height, mobile)
    out = artifacts_dir()
    browser.screenshot(out / f"leaderboard-{viewport}.png")
    browser.screenshot(out / f"leaderboard-{viewport}-full.png", full_height=facts["scrollHeight"])
    assert facts["innerWidth"] == width
    assert sorted(facts["rows"]) == sorted(SOLVERS), "one table row per solver"
    assert facts["images"], "the report has figures"
    broken = [i["alt"][:60] for i in facts["images"] if not (i["complete"] and i["naturalWidth"] > 0)]
    assert broken == [], f"images that did not load: {broken}"
    assert facts["scrollWidth"] <= width, "the page itself must not scroll sideways"
    assert all(i["width"] <= width for i in facts["images"]), "figures fit the screen"
    assert all(right <= width + 0.5 for right in facts["boxes"]), (
        "table boxes fit the screen (they scroll inside)"
    )
    assert facts["fontSize"] >= 12
    assert (out / f"leaderboard-{viewport}.png").read_bytes().startswith(b"\x89PNG")


#: Clicks a header of the leaderboard table; returns the solver column and the header's aria-sort.
SORT_BY = """((name) => {
  const header = Array.from(document.querySelectorAll('table#leaderboard thead th'))
    .find((h) => h.textContent.trim() === name);
  header.click();
  const solvers = Array.from(document.querySelectorAll('table#leaderboard tbody tr'))
    .map((r) => r.querySelector('td.solver').textContent);
  return {solvers, order: header.getAttribute('aria-sort')};
})"""


@pytest.fixture(scope="module")
def sortable_report(tmp_path_factory) -> tuple[Path, list[str]]:
    """An HTML report of three solvers whose names sort otherwise than their returns (synthetic rows)."""
    from leaderboard.ranking import rank
    from leaderboard.report import to_html

    from ..leaderboard.test_ranking import make_row

    returns = {"alpha": 3.0, "beta": 9.0, "gamma": -4.0}
    rows = [
        make_row(solver, s, value + s, set_id="sort-v1")
        for solver, value in returns.items()
        for s in range(3)
    ]
    page = tmp_path_factory.mktemp("sortable") / "report.html"
    page.write_text(to_html(rank(rows, "sort-v1", n_bootstrap=50)), encoding="utf-8")  # no plots
    return page, sorted(returns, key=returns.__getitem__)


def test_the_leaderboard_table_sorts_by_a_clicked_column(browser, sortable_report):
    page, by_return = sortable_report
    browser.open(page.as_uri(), *VIEWPORTS["laptop"])

    def sort_by(name: str) -> dict[str, Any]:
        expression = f"{SORT_BY}({json.dumps(name)})"
        return browser.call("Runtime.evaluate", {"expression": expression, "returnByValue": True},
                            session=True)["result"]["value"]  # fmt: skip

    assert sort_by("Return") == {"solvers": by_return, "order": "ascending"}
    assert sort_by("Return") == {"solvers": by_return[::-1], "order": "descending"}
    assert sort_by("Solver") == {"solvers": ["alpha", "beta", "gamma"], "order": "ascending"}
    assert sort_by("Rank") == {"solvers": by_return[::-1], "order": "ascending"}
    browser.screenshot(artifacts_dir() / "leaderboard-sorted.png")
