"""Report formats: every format parses, has one row per solver, and the HTML is self-contained."""

from __future__ import annotations

import base64
import csv
import io
import json
import math
from html.parser import HTMLParser

import numpy as np
import pytest
from PIL import Image as PILImage
from rich.console import Console

from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
from ccsbench_core.ccs.policies import ScheduleAgent
from ccsbench_core.simulate import simulate
from leaderboard import report
from leaderboard.ranking import COLUMNS, rank
from leaderboard.records import EpisodeKey, EpisodeRow
from leaderboard.report import plots

B = 200
SOLVERS = {"drill-0.5": (0.5, 3), "drill-0.3[observe_every=2]": (0.3, 2), "drill-0.7": (0.7, 4)}
N_SCENARIOS = 3


def episode_row(pomdp, solver, theta, scenario, *, set_hash="set1", fault=None):
    """A stored-episode row from a real simulated episode of the demo schedule policy."""
    drill_x, observe_every = SOLVERS.get(solver, (0.5, 3))
    state = pomdp.state_from_realization(*theta)
    episode = simulate(
        pomdp, ScheduleAgent(pomdp, drill_x, observe_every), state, np.random.default_rng(scenario)
    )
    metrics = dict(episode.metrics)
    metrics["mean_decision_seconds"] = float(np.mean(episode.act_wall_seconds))
    metrics["max_decision_seconds"] = float(np.max(episode.act_wall_seconds))
    return EpisodeRow(
        key=EpisodeKey(solver, "paper-v1", set_hash, scenario, 0),
        solver_name=solver.split("[")[0],
        solver_version="0.1.0",
        distribution="ccsbench",
        parameters={},
        budget={},
        ccsbench_version="0.1.0",
        pomdp_config=pomdp.config.to_dict(),
        config_hash="config1",
        seed=[0, scenario, 0],
        metrics={} if fault else metrics,
        trajectory={} if fault else episode.to_json_dict(),
        fault=fault,
        fault_detail="",
        machine={},
        started_at="2024-01-01T00:00:00+00:00",
        finished_at=f"2024-01-0{2 if set_hash == 'set1' else 1}T00:00:00+00:00",
        wall_seconds=0.1,
        scenario=dict(zip(("lobe", "center", "elev", "porosity"), map(float, theta), strict=True))
        | {"seed": 0},
    )


@pytest.fixture(scope="module")
def rows():
    pomdp = SpillpointPOMDP(CCSConfig.paper())
    thetas = pomdp.sample_prior_params(np.random.default_rng(11), N_SCENARIOS)
    out = [episode_row(pomdp, s, thetas[i], i) for s in SOLVERS for i in range(N_SCENARIOS)]
    out.append(episode_row(pomdp, "crashy", thetas[0], 0, fault="crash"))
    out.append(episode_row(pomdp, "drill-0.5", thetas[0], 0, set_hash="set0"))  # stale content: excluded
    return out


@pytest.fixture(scope="module")
def ranking(rows):
    return rank(rows, "paper-v1", n_bootstrap=B)


@pytest.fixture(scope="module")
def html_text(ranking, rows):
    """The report as it is without vl-convert: matplotlib PNGs."""
    return report.to_html(ranking, rows, interactive=False)


@pytest.fixture(scope="module")
def interactive_html(ranking, rows):
    """The report with vl-convert: Vega-Lite charts."""
    pytest.importorskip("vl_convert")
    return report.to_html(ranking, rows, interactive=True)


# ---------------------------------------------------------------------------------------------------------
# text formats


def test_terminal_table_shows_every_solver_in_wide_and_narrow_consoles(ranking):
    for width in (200, 80):
        buffer = io.StringIO()
        report.print_table(ranking, Console(file=buffer, width=width, color_system=None))
        text = buffer.getvalue()
        for entry in ranking.entries:
            # brackets survive (cells are never read as markup); narrow tables fold after 14 characters
            assert (entry.solver if width == 200 else entry.solver[:14]) in text
        assert "incompatible" in text
        assert max(len(line) for line in text.splitlines()) <= width


def test_markdown_has_one_table_row_per_solver_ties_and_exclusions(ranking):
    md = report.to_markdown(ranking)
    lines = md.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| Rank |"))
    table = [line for line in lines[start + 2 :] if line.startswith("|")][: len(ranking.entries)]
    assert len(table) == 4
    flagged = [f"`{e.solver}`" + (" ⚠" if e.flagged else "") for e in ranking.entries]
    assert [line.split("|")[2].strip() for line in table] == flagged
    assert any(e.flagged for e in ranking.entries) and "`crashy` ⚠" in md  # a solver fault is flagged
    assert lines[start + 1].count("---") == lines[start].count("|") - 1
    assert "`crashy`" in md and "1 crash" in md
    assert "## Excluded rows" in md and "set0" in md
    assert "P(row > column)" in md


def test_markdown_marks_ties():
    base = rank(
        [_row("a", s, float(s)) for s in range(5)] + [_row("b", s, float(s)) for s in range(5)], n_bootstrap=B
    )
    table = [line for line in report.to_markdown(base).splitlines() if line.startswith("| 1=")]
    assert len(table) == 2


def test_json_parses_with_every_column(ranking):
    data = json.loads(report.to_json(ranking))
    assert [e["solver"] for e in data["entries"]] == [e.solver for e in ranking.entries]
    for entry in data["entries"]:
        assert set(COLUMNS) <= set(entry)
    assert data["excluded"][0]["scenario_set_hash"] == "set0"
    assert data["n_bootstrap"] == B and data["scenario_set"] == "paper-v1"


def test_csv_has_stable_columns_and_one_row_per_solver(ranking):
    records = list(csv.DictReader(io.StringIO(report.to_csv(ranking))))
    assert list(records[0]) == list(COLUMNS)
    assert [r["solver"] for r in records] == [e.solver for e in ranking.entries]
    for record, entry in zip(records, ranking.entries, strict=True):
        assert int(record["rank"]) == entry.rank
        assert record["tied"] in ("true", "false")
        if entry.completed:
            assert float(record["return_mean"]) == entry.return_mean  # full precision round trip
    crashy = records[-1]
    assert crashy["return_mean"] == "" and crashy["faults_crash"] == "1"


def test_render_dispatches_and_rejects_unknown_formats(ranking, rows):
    assert report.render(ranking, rows, "json") == report.to_json(ranking)
    assert report.render(ranking, rows, "md") == report.to_markdown(ranking)
    assert "ccsbench leaderboard" in report.render(ranking, rows, "table")
    with pytest.raises(ValueError, match="fmt"):
        report.render(ranking, rows, "pdf")


# ---------------------------------------------------------------------------------------------------------
# HTML


class _Page(HTMLParser):
    """Collects what the HTML tests check: leaderboard rows, images, metas and external references."""

    def __init__(self):
        super().__init__()
        self.table_stack: list[str | None] = []
        self.in_tbody = False
        self.leaderboard_rows = 0
        self.images: list[dict[str, str]] = []
        self.metas: list[dict[str, str]] = []
        self.external: list[str] = []
        self.scripts = 0
        self.json_scripts: dict[str, str] = {}
        self.charts: list[dict[str, str]] = []
        self.cells: list[dict[str, str]] = []
        self._json: str | None = None

    def handle_starttag(self, tag, attrs):
        attrs = {k: v or "" for k, v in attrs}
        if tag == "table":
            self.table_stack.append(attrs.get("id"))
        elif tag == "tbody":
            self.in_tbody = True
        elif tag == "tr" and self.in_tbody and self.table_stack[-1:] == ["leaderboard"]:
            self.leaderboard_rows += 1
        elif tag == "img":
            self.images.append(attrs)
        elif tag == "meta":
            self.metas.append(attrs)
        for key in ("src", "href"):
            if key in attrs and not attrs[key].startswith("data:"):
                self.external.append(attrs[key])
        if tag == "link":
            self.external.append(tag)
        if tag == "script":
            self.scripts += 1
            if attrs.get("type") == "application/json":
                self._json = attrs["id"]
                self.json_scripts[self._json] = ""
        if tag == "div" and "chart" in attrs.get("class", "").split():
            self.charts.append(attrs)
        if tag == "td" and self.in_tbody and self.table_stack[-1:] == ["leaderboard"]:
            self.cells.append(attrs)

    def handle_data(self, data):
        if self._json is not None:
            self.json_scripts[self._json] += data

    def handle_endtag(self, tag):
        if tag == "script":
            self._json = None
        if tag == "table":
            self.table_stack.pop()
        elif tag == "tbody":
            self.in_tbody = False


def test_html_has_one_leaderboard_row_per_solver_and_a_viewport(html_text, ranking):
    page = _Page()
    page.feed(html_text)
    assert html_text.startswith("<!DOCTYPE html>")
    assert page.leaderboard_rows == len(ranking.entries) == 4
    assert {"name": "viewport", "content": "width=device-width, initial-scale=1"} in page.metas
    assert page.external == []  # self-contained: no script file, stylesheet link or remote image
    assert page.scripts == 1 and 'table id="leaderboard" class="sortable"' in html_text  # sorts inline
    assert "overflow-x: auto" in html_text


def test_html_images_are_valid_png_data_uris_with_alt_text(html_text):
    page = _Page()
    page.feed(html_text)
    # return distribution, leak vs trap, safety frontier, CO2 over the steps, episode pictures
    assert len(page.images) == 5
    for image in page.images:
        assert image["alt"].strip()
        prefix = "data:image/png;base64,"
        assert image["src"].startswith(prefix)
        png = base64.b64decode(image["src"][len(prefix) :], validate=True)
        with PILImage.open(io.BytesIO(png)) as decoded:
            decoded.verify()
            assert decoded.format == "PNG" and min(decoded.size) > 100


def test_interactive_html_embeds_every_chart_spec_and_the_vega_bundle_inline(interactive_html, rows):
    page = _Page()
    page.feed(interactive_html)
    assert page.external == []  # the bundle is inline: no script file, no stylesheet, no remote image
    assert "<script src" not in interactive_html and "vegaEmbed" in interactive_html
    names = [c["id"].removeprefix("chart-") for c in page.charts]
    assert names == ["return-distribution", "leak-vs-trap", "safety-frontier", "co2-over-steps-1"]
    for chart in page.charts:
        spec = json.loads(page.json_scripts[chart["data-spec"]])  # strict JSON: no NaN
        assert spec["$schema"].startswith("https://vega.github.io/schema/vega-lite/") and chart["aria-label"]
    first = json.loads(page.json_scripts["spec-return-distribution"])
    points = first["layer"][1]["data"]["values"]
    ranked = [r for r in rows if r.key.scenario_set_hash == "set1"]  # the stale row is not ranked
    assert len(points) == sum(1 for r in ranked if math.isfinite(r.metrics.get("return", math.nan)))
    assert len(page.images) == 1  # the reservoir pictures stay matplotlib images
    assert page.scripts == 3 + len(page.charts)  # the table's, the bundle, the charts' and one spec each


def test_without_vl_convert_the_report_falls_back_to_png_images(monkeypatch, ranking, rows):
    from leaderboard.report import charts

    monkeypatch.setattr(charts, "available", lambda: False)
    page = _Page()
    page.feed(report.to_html(ranking, rows))
    assert len(page.images) == 5 and page.charts == [] and page.scripts == 1


def test_cells_sort_by_their_numbers(ranking, html_text):
    page = _Page()
    page.feed(html_text)
    width = len(page.cells) // len(ranking.entries)
    by_row = [page.cells[i * width : (i + 1) * width] for i in range(len(ranking.entries))]
    for entry, cells in zip(ranking.entries, by_row, strict=True):
        assert float(cells[0]["data-value"]) == entry.rank
        assert "data-value" not in cells[1]  # the solver column sorts by its text
        assert cells[3]["data-value"] == ("" if math.isnan(entry.return_ci[0]) else repr(entry.return_ci[0]))
        decision = cells[11]["data-value"]  # seconds, whatever unit the text shows
        assert decision == (
            "" if math.isnan(entry.mean_decision_seconds) else repr(entry.mean_decision_seconds)
        )
    assert 'id="leaderboard-filter"' in html_text and 'id="leaderboard-filter-column"' in html_text


def test_the_report_says_how_to_rerun_it(html_text):
    assert '<pre id="rerun">' in html_text and "ccsbench leaderboard --scenarios paper-v1" in html_text


@pytest.mark.parametrize("interactive", [True, False])
def test_write_html_writes_every_figure_as_svg_and_pdf_linked_from_the_page(
    tmp_path, ranking, rows, interactive
):
    if interactive:
        pytest.importorskip("vl_convert")
    paths = report.write_html(ranking, rows, tmp_path / "r.html", tmp_path / "figs", interactive=interactive)
    assert paths[0] == tmp_path / "r.html"
    names = ["return-distribution", "leak-vs-trap", "safety-frontier", "co2-over-steps-1", "episodes-1"]
    assert sorted(p.name for p in paths[1:]) == sorted(f"{n}.{x}" for n in names for x in ("svg", "pdf"))
    page = (tmp_path / "r.html").read_text()
    for name in names:
        svg = (tmp_path / "figs" / f"{name}.svg").read_text()
        assert svg.lstrip().startswith(("<svg", "<?xml")) and "</svg>" in svg
        assert (tmp_path / "figs" / f"{name}.pdf").read_bytes().startswith(b"%PDF")
        assert f'href="figs/{name}.svg"' in page and f'href="figs/{name}.pdf"' in page
    assert not list((tmp_path / "figs").glob(".*partial"))


def test_html_escapes_solver_strings(ranking):
    page = report.to_html(ranking)  # no rows: tables only, no plots
    assert "drill-0.3[observe_every=2]" in page
    assert "<img" not in page


def test_write_all_writes_the_four_files(tmp_path, rows):
    small = rank([r for r in rows if r.key.scenario_index == 0], "paper-v1", n_bootstrap=B)
    paths = report.write_all(small, [], tmp_path / "out")  # no rows: no plots (the HTML tests cover them)
    assert sorted(p.name for p in paths) == sorted(report.FILES.values())
    assert not (tmp_path / "out" / report.FIGURES_DIR).exists()
    assert all(p.stat().st_size > 0 for p in paths)
    json.loads((tmp_path / "out" / "leaderboard.json").read_text())
    assert not list((tmp_path / "out").glob(".*partial"))
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="out_dir"):
        report.write_all(small, rows, tmp_path / "file")


# ---------------------------------------------------------------------------------------------------------
# plots


def test_episode_picture_reproduces_the_stored_final_state(rows, ranking):
    top = ranking.entries[0].solver
    for row in (r for r in rows if r.key.solver == top and ranking.selects(r)):
        frame = plots.final_frame(row)
        assert frame.x_inj == SOLVERS[top][0]
        assert frame.plume.trapped == pytest.approx(row.metrics["trapped"], abs=1e-12)
        assert frame.plume.exited == pytest.approx(row.metrics["exited"], abs=1e-12)
        last = row.trajectory["actions"][-1]
        expected = set(last["locations"]) if last["type"] == "Observe" else set()
        assert {loc for loc, _, _ in frame.sensors} == expected


def test_small_multiples_are_split_into_images(rows, ranking):
    images = plots.co2_over_steps(ranking, rows, panels_per_image=2)
    assert len(images) == math.ceil(N_SCENARIOS / 2)
    assert "scenarios 0, 1" in images[0].alt
    with pytest.raises(ValueError, match="panels_per_image"):
        plots.episode_pictures(ranking, rows, panels_per_image=0)


def test_episode_rows_pick_the_lowest_completed_repetition(rows, ranking):
    base = next(
        r for r in rows if r.key.solver == "drill-0.5" and r.key.scenario_index == 1 and ranking.selects(r)
    )
    later = _replace_key(base, repetition=3)
    chosen = plots.episode_rows(ranking, [later, base])
    assert chosen["drill-0.5"][1] is base
    assert chosen["crashy"] == {}


# ---------------------------------------------------------------------------------------------------------
# helpers


def _replace_key(row: EpisodeRow, **changes) -> EpisodeRow:
    from dataclasses import replace

    return replace(row, key=replace(row.key, **changes))


def _row(solver: str, scenario: int, ret: float) -> EpisodeRow:
    metrics = {"return": ret, "discounted_return": ret, "observations": 0.0, "leaked": 0.0}
    metrics |= {"trap_efficiency": 0.5, "steps": 1.0, "mean_decision_seconds": 0.1}
    return EpisodeRow(
        key=EpisodeKey(solver, "paper-v1", "h", scenario, 0),
        solver_name=solver,
        solver_version="1",
        distribution="d",
        parameters={},
        budget={},
        ccsbench_version="0.1.0",
        pomdp_config={},
        config_hash="c",
        seed=[0],
        metrics=metrics,
        trajectory={},
        fault=None,
        fault_detail="",
        machine={},
        started_at="",
        finished_at="2024-01-01T00:00:00",
        wall_seconds=0.0,
    )


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--format", "md"], "--figures: the figures belong to the HTML report: give --format html"),
        (["--out", "report.csv"], "--figures: the figures belong to the HTML report"),
        (["--out", "reports"], "--figures: --out reports is a directory: its figures go to reports/figures"),
        (["--format", "html", "--figures", "a-file"], "--figures: expected a directory, got the file a-file"),
    ],
)
def test_figures_need_an_html_report_and_a_directory(tmp_path, monkeypatch, capsys, options, message):
    from leaderboard.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "a-file").write_text("x")
    figures = [] if "--figures" in options else ["--figures", "figs"]
    assert main(["leaderboard", "--no-run", "--db", "missing.sqlite", *options, *figures]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "figs").exists()
