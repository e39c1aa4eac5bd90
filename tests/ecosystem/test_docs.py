"""Documentation that cannot drift: the generated CLI reference, links between the pages, docstrings."""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _generator():
    spec = importlib.util.spec_from_file_location(
        "generate_cli_reference", DOCS / "generate_cli_reference.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_cli_reference_matches_the_cli():
    generator = _generator()
    committed = (DOCS / "cli.md").read_text(encoding="utf-8")
    recorded = re.search(r"argparse of Python (\d+\.\d+)", committed)
    if recorded is None or recorded.group(1) != generator.python_version():
        pytest.skip(
            f"docs/cli.md was generated with another Python's argparse ({recorded and recorded.group(1)})"
        )
    assert committed == generator.reference(), (
        "docs/cli.md is out of date: run python docs/generate_cli_reference.py"
    )


def test_cli_reference_covers_every_subcommand():
    from leaderboard.cli import subcommands

    text = (DOCS / "cli.md").read_text(encoding="utf-8")
    for name in subcommands():
        assert f"## ccsbench {name}\n" in text and f"usage: ccsbench {name}" in text


def _anchors(markdown: str) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    headings = re.findall(r"^#+ (.+)$", markdown, flags=re.MULTILINE)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in headings}


@pytest.mark.parametrize("page", sorted(p.name for p in DOCS.glob("*.md")))
def test_links_resolve(page):
    text = (DOCS / page).read_text(encoding="utf-8")
    for target in LINK.findall(text):
        if target.startswith(("http://", "https://", "mailto:")):
            continue
        path, _, anchor = target.partition("#")
        file = (DOCS / page).parent / path if path else DOCS / page
        assert file.exists(), f"{page}: broken link {target}"
        if anchor and file.suffix == ".md":
            assert anchor in _anchors(file.read_text(encoding="utf-8")), f"{page}: no heading for {target}"


def test_doc_figures_exist_and_are_images():
    for name in ("spillpoint.png", "co2-curves.png", "belief-comparison.png"):
        assert (DOCS / "img" / name).read_bytes().startswith(b"\x89PNG"), name
    assert (DOCS / "img" / "episode.gif").read_bytes().startswith(b"GIF89a")


@pytest.mark.parametrize(
    "module",
    [
        "leaderboard.render",
        "leaderboard.newsolver",
        "leaderboard.gym",
        "leaderboard.publish",
        "leaderboard.verify",
        "leaderboard.merge",
        "leaderboard.replay",
    ],
)
def test_public_functions_have_docstrings(module):
    if module.endswith(".gym"):
        pytest.importorskip("gymnasium")
    mod = importlib.import_module(module)
    missing = []
    for name in mod.__all__:
        obj = getattr(mod, name)
        if callable(obj) and not inspect.getdoc(obj):
            missing.append(name)
        if inspect.isclass(obj):
            missing += [
                f"{name}.{m}"
                for m, member in vars(obj).items()
                if not m.startswith("_") and inspect.isfunction(member) and not inspect.getdoc(member)
            ]
    assert missing == []


def _python_blocks(markdown: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", markdown, flags=re.DOTALL)


def test_tutorial_edit_applies_to_the_skeleton_and_passes_the_kit(tmp_path, monkeypatch):
    """Step 4 of the tutorial, done by a program: the skeleton plus the two snippets passes the kit."""
    from ccsbench_core.testing import run_conformance
    from leaderboard.newsolver import write_skeleton

    imports, body = _python_blocks((DOCS / "tutorial.md").read_text(encoding="utf-8"))[:2]
    write_skeleton("tutorial-check", tmp_path / "plugin")
    agent = tmp_path / "plugin" / "ccsbench_tutorial_check" / "agent.py"
    text = agent.read_text(encoding="utf-8")
    anchor_import = "from ccsbench_core.beliefs import BootstrapFilter, SIRFilter\n"
    anchor_body = "        legal = list(self.pomdp.belief_actions(self.belief.particles))\n"
    assert anchor_import in text and anchor_body in text, "the tutorial's anchors left the skeleton"
    text = text.replace(anchor_import, anchor_import + imports).replace(anchor_body, anchor_body + body)
    agent.write_text(text, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path / "plugin"))
    plugin = importlib.import_module("ccsbench_tutorial_check.plugin")
    results = run_conformance(
        plugin.SOLVER, overrides={"particles": 20, "samples": 2}, gen_per_query=1, gen_allowance=20
    )
    assert [(r.check, r.status) for r in results if r.status == "failed"] == []
    assert any(r.check.startswith("alarms") and r.status == "passed" for r in results)
