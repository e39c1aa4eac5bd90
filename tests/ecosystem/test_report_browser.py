"""The leaderboard's HTML report and the decision inspector's page in a real browser: headless Chromium
(Debian's ``chromium``) driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``,
standard library only).

A small leaderboard (two solver strings on paper-v1) is run with ``ccsbench leaderboard --format html``;
the page is loaded at a laptop viewport (1366×768) and at a phone viewport (390×844, mobile emulation, so
the page's viewport meta tag applies). Checked: one table row per solver, every image loaded
(``complete`` and ``naturalWidth > 0``), every chart drawn, no horizontal scrolling of the page itself
(wide tables scroll in their own box), images and charts no wider than the screen, readable text size.
Every page is loaded with the network emulated offline and every request it makes recorded
(``Network.requestWillBeSent``): a page that asks for anything but its own file fails. On reports of
simulated episodes: a hover on a chart's mark shows its values in the tooltip, the filter box hides rows,
the headers sort numerically (by each cell's value, whatever its unit or interval); the inspector's page
renders the recorded tree with collapsible nodes. Screenshots (viewport and full page) are saved under
``artifacts/browser/`` (ignored by git through the ``.gitignore`` written there), or under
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
  const charts = Array.from(document.querySelectorAll('div.chart')).map(c => ({
    id: c.id, rendered: c.dataset.rendered || null, svgs: c.querySelectorAll('svg').length,
    right: c.closest('figure').getBoundingClientRect().right}));
  return {rows, images, boxes, charts, innerWidth: window.innerWidth,
    scrollWidth: document.documentElement.scrollWidth, scrollHeight: document.documentElement.scrollHeight,
    fontSize: parseFloat(getComputedStyle(document.body).fontSize)};
})()"""

#: Resolves once every chart of the page is drawn (or failed), after 30 s at the latest.
CHARTS_DRAWN = """new Promise((resolve) => {
  const start = Date.now();
  const tick = () => {
    const boxes = Array.from(document.querySelectorAll('div.chart'));
    if (boxes.every((b) => b.dataset.rendered) || Date.now() - start > 30000) resolve(boxes.length);
    else setTimeout(tick, 50);
  };
  tick();
})"""

#: URL schemes a self-contained page may request: its own file and inline data.
LOCAL_SCHEMES = ("file:", "data:", "about:", "blob:")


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
        self.requests: list[str] = []  # every URL the page asked for since the last open()
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self.call("Page.enable", session=True)
        self.call("Network.enable", session=True)
        offline = {"offline": True, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1}
        self.call("Network.emulateNetworkConditions", offline, session=True)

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
        decoded = json.loads(message)
        if decoded.get("method") == "Network.requestWillBeSent":
            self.requests.append(decoded["params"]["request"]["url"])
        return decoded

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
        self.requests.clear()
        self.call("Page.navigate", {"url": url}, session=True)
        self.wait_for("Page.loadEventFired")
        self.evaluate(CHARTS_DRAWN)
        return self.evaluate(PAGE_FACTS)

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (a promise is awaited)."""
        params = {"expression": expression, "returnByValue": True, "awaitPromise": True}
        result = self.call("Runtime.evaluate", params, session=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"the page threw: {result['exceptionDetails']}")
        return result["result"].get("value")

    def external_requests(self) -> list[str]:
        """The URLs requested since the last open() that are not the page's own file or inline data."""
        return [url for url in self.requests if not url.startswith(LOCAL_SCHEMES)]

    def move_mouse(self, x: float, y: float) -> None:
        """A real mouse move to (x, y) in CSS pixels of the viewport (pointer events included)."""
        params = {"type": "mouseMoved", "x": x, "y": y, "button": "none"}
        self.call("Input.dispatchMouseEvent", params, session=True)

    def type_text(self, selector: str, text: str) -> None:
        """Focus the element and type ``text`` into it, as a keyboard does (input events included)."""
        self.evaluate(f"document.querySelector({json.dumps(selector)}).focus()")
        self.evaluate(f"document.querySelector({json.dumps(selector)}).select()")
        self.call("Input.insertText", {"text": text}, session=True)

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
    assert browser.external_requests() == [], "the page loads nothing from outside its file"
    assert sorted(facts["rows"]) == sorted(SOLVERS), "one table row per solver"
    assert facts["images"], "the report has figures"
    broken = [i["alt"][:60] for i in facts["images"] if not (i["complete"] and i["naturalWidth"] > 0)]
    assert broken == [], f"images that did not load: {broken}"
    assert len(facts["charts"]) >= 4, "the plots are interactive charts (the charts extra is installed)"
    undrawn = [c["id"] for c in facts["charts"] if c["rendered"] != "true" or c["svgs"] == 0]
    assert undrawn == [], f"charts that were not drawn offline: {undrawn}"
    assert all(c["right"] <= width + 0.5 for c in facts["charts"]), "charts fit the screen (or scroll inside)"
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
    decision = {"alpha": 2.0, "beta": 5e-4, "gamma": 0.03}  # shown as 2 s, 500 µs and 30 ms
    rows = [
        make_row(solver, s, value + s, set_id="sort-v1", mean_decision_seconds=decision[solver])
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
    # by the seconds behind "500 µs", "30 ms" and "2 s", not by the figures 500, 30 and 2
    assert sort_by("Decision time") == {"solvers": ["beta", "gamma", "alpha"], "order": "ascending"}
    # an interval by its lower end, numerically: [-4.x, ...] before [3.x, ...] before [9.x, ...]
    assert sort_by("95% CI")["solvers"] == by_return
    assert browser.external_requests() == []
    browser.screenshot(artifacts_dir() / "leaderboard-sorted.png")


#: The solver cells of the rows the filter leaves visible.
VISIBLE_SOLVERS = """Array.from(document.querySelectorAll('table#leaderboard tbody tr'))
  .filter((r) => !r.hidden && r.offsetParent !== null).map((r) => r.querySelector('td.solver').textContent)"""


def test_the_filter_box_hides_the_rows_that_do_not_match(browser, sortable_report):
    page, by_return = sortable_report
    browser.open(page.as_uri(), *VIEWPORTS["laptop"])
    browser.type_text("#leaderboard-filter", "AL")  # case-insensitive, anywhere in the row
    assert browser.evaluate(VISIBLE_SOLVERS) == ["alpha"]
    assert browser.evaluate("document.getElementById('leaderboard-count').textContent") == (
        "1 of 3 solvers shown"
    )
    browser.type_text("#leaderboard-filter", "> 2")  # every column: the text "> 2" is in no row
    assert browser.evaluate(VISIBLE_SOLVERS) == []
    return_column = browser.evaluate(
        "Array.from(document.getElementById('leaderboard-filter-column').options)"
        ".find((o) => o.textContent === 'Return').value"
    )
    browser.evaluate(
        "(() => { const s = document.getElementById('leaderboard-filter-column'); "
        f"s.value = {json.dumps(return_column)}; s.dispatchEvent(new Event('change')); }})()"
    )
    assert sorted(browser.evaluate(VISIBLE_SOLVERS)) == ["alpha", "beta"]  # mean returns 4 and 10
    browser.type_text("#leaderboard-filter", "")
    assert sorted(browser.evaluate(VISIBLE_SOLVERS)) == sorted(by_return)
    browser.screenshot(artifacts_dir() / "leaderboard-filtered.png")


@pytest.fixture(scope="module")
def chart_report(tmp_path_factory) -> Path:
    """An interactive HTML report of simulated episodes (three schedule policies on three scenarios)."""
    pytest.importorskip("vl_convert")
    import numpy as np

    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
    from leaderboard.ranking import rank
    from leaderboard.report import to_html

    from ..leaderboard.test_report import N_SCENARIOS, episode_row
    from ..leaderboard.test_report import SOLVERS as SCHEDULES

    pomdp = SpillpointPOMDP(CCSConfig.paper())
    thetas = pomdp.sample_prior_params(np.random.default_rng(11), N_SCENARIOS)
    rows = [episode_row(pomdp, s, thetas[i], i) for s in SCHEDULES for i in range(N_SCENARIOS)]
    page = tmp_path_factory.mktemp("charts") / "report.html"
    page.write_text(to_html(rank(rows, "paper-v1", n_bootstrap=50), rows, interactive=True), encoding="utf-8")
    return page


#: The centre of the first mark of a chart's layer (scrolled into view), in viewport CSS pixels.
MARK_CENTER = """((chart, selector) => {
  const mark = document.querySelector(`#${chart} svg ${selector}`);
  mark.scrollIntoView({block: 'center'});
  const box = mark.getBoundingClientRect();
  return {x: box.left + box.width / 2, y: box.top + box.height / 2};
})"""

#: The tooltip of Vega-Embed's handler (vega-tooltip): shown, and its text.
TOOLTIP = """(() => {
  const tip = document.getElementById('vg-tooltip-element');
  return tip ? {visible: tip.classList.contains('visible'), text: tip.textContent} : null;
})()"""


def _hover(browser: DevTools, chart: str, selector: str) -> dict[str, Any] | None:
    point = browser.evaluate(f"{MARK_CENTER}({json.dumps(chart)}, {json.dumps(selector)})")
    browser.move_mouse(point["x"] + 1, point["y"] + 1)
    browser.move_mouse(point["x"], point["y"])
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        tip = browser.evaluate(TOOLTIP)
        if tip and tip["visible"]:
            return tip
        time.sleep(0.05)
    return browser.evaluate(TOOLTIP)


def test_a_hover_on_a_chart_mark_shows_its_values(browser, chart_report):
    facts = browser.open(chart_report.as_uri(), *VIEWPORTS["laptop"])
    assert browser.external_requests() == []
    assert [c["rendered"] for c in facts["charts"]] == ["true"] * 4
    # an episode's point of the strip plot: its solver, scenario and return
    tip = _hover(browser, "chart-return-distribution", ".mark-symbol path")
    assert tip is not None and tip["visible"], "no tooltip on hover"
    assert "scenario" in tip["text"] and "return" in tip["text"] and "drill-" in tip["text"]
    browser.screenshot(artifacts_dir() / "leaderboard-tooltip.png")
    browser.move_mouse(2, 2)  # away: the tooltip hides
    tip = _hover(browser, "chart-leak-vs-trap", ".mark-symbol path")
    assert tip is not None and tip["visible"] and "leak fraction" in tip["text"]


@pytest.fixture(scope="module")
def decision_page(tmp_path_factory) -> tuple[Path, dict[str, Any]]:
    """The inspector's page of a decision with a recorded tree (a simulated episode of a schedule policy,
    the tree of tests/test_inspect.py with cost estimates, a root policy and multipliers)."""
    import dataclasses

    import numpy as np

    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
    from ccsbench_core.planning import TREE_INFO, bounded_tree
    from leaderboard.report.decision import write_decision_page

    from ..leaderboard.test_report import episode_row
    from ..test_inspect import TREE

    pomdp = SpillpointPOMDP(CCSConfig.paper())
    theta = pomdp.sample_prior_params(np.random.default_rng(3), 1)[0]
    row = episode_row(pomdp, "drill-0.5", theta, 0)
    values = {"qc": [(0.25,), (0.0,), (1.5,)], "p": [0.5, 0.5, None]}
    tree = bounded_tree(**TREE, action_values=values, root_values={"lambda": (1000.0,)})
    infos = list(row.trajectory["agent_info"])
    infos[1] = {TREE_INFO: tree}
    row = dataclasses.replace(row, trajectory=row.trajectory | {"agent_info": infos})
    page = write_decision_page(row, 1, tmp_path_factory.mktemp("inspect") / "decision.html")
    return page, tree


#: The tree's nodes as the page shows them: kind, visits, label, and whether each is visible.
TREE_NODES = """Array.from(document.querySelectorAll('#tree .node')).map((n) => ({
  kind: n.dataset.kind, n: parseInt(n.dataset.n, 10), label: n.dataset.label || null,
  open: n.tagName === 'DETAILS' ? n.open : null, visible: n.checkVisibility()}))"""


def test_the_inspector_page_renders_the_recorded_tree(browser, decision_page):
    page, tree = decision_page
    facts = browser.open(page.as_uri(), *VIEWPORTS["laptop"])
    assert browser.external_requests() == []
    nodes = browser.evaluate(TREE_NODES)
    assert len(nodes) == tree["nodes"] - 1  # every recorded node below the root
    top = [n for n in nodes if n["label"] in ("'a1'", "'a0'")]
    assert [(n["label"], n["n"]) for n in top] == [("'a1'", 9), ("'a0'", 5)]  # most visited first
    assert all(n["visible"] for n in top) and all(n["open"] for n in top)  # the root's actions start open
    a2 = next(n for n in nodes if n["label"] == "'a2'")
    assert not a2["visible"], "a deeper level starts collapsed"
    assert "λ=[1000]" in browser.evaluate("document.getElementById('tree-root').textContent")
    assert "Qc=[0.000] π=0.50" in browser.evaluate("document.getElementById('tree').textContent")
    browser.evaluate("document.querySelector('#tree details.node[data-kind=\"belief\"] > summary').click()")
    a2 = next(n for n in browser.evaluate(TREE_NODES) if n["label"] == "'a2'")
    assert a2["visible"], "a click on a node's line opens it"
    browser.evaluate("document.getElementById('collapse-all').click()")
    assert not any(n["visible"] for n in browser.evaluate(TREE_NODES) if n["label"] == "'a2'")
    browser.evaluate("document.getElementById('expand-all').click()")
    assert all(n["visible"] for n in browser.evaluate(TREE_NODES))
    assert [i["complete"] and i["naturalWidth"] > 0 for i in facts["images"]] == [True]  # the reservoir
    assert {c["id"]: c["rendered"] for c in facts["charts"]} == {
        "chart-particles": "true",
        "chart-root-actions": "true",
    }
    assert browser.evaluate("document.querySelectorAll('#particles tbody tr').length") == 4
    browser.screenshot(artifacts_dir() / "inspect-decision.png", full_height=facts["scrollHeight"])
