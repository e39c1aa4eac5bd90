"""The committed result tables of public scenario sets, the secrets of their stores, and the check that a
new run reproduces them.

A public scenario set (its realizations are published, such as ``paper-v1``) has a committed table,
``leaderboard/results/<set>.md``, made from a store whose secret was revealed with it. A run on such a set
without ``--db`` uses the set's own default store, ``ccsbench-<set>.sqlite``, created with that published
secret: ``ccsbench leaderboard`` then plays the committed table's very episodes (same environment noise,
same agent seeds), and its table equals the committed one but for the timings, which
:func:`table_differences` leaves out (``ccsbench leaderboard --check FILE``). Every other scenario set, and
every store named with ``--db``, gets a fresh secret: a secret draw ``prior:N`` stays secret.
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path

from leaderboard.store import DEFAULT_DB

__all__ = [
    "COMMITTED_TABLES",
    "PUBLISHED_SECRETS",
    "comparable_table",
    "default_db",
    "table_differences",
]

#: The secret of the store behind the committed table of each public scenario set that has one.
PUBLISHED_SECRETS: dict[str, str] = {
    "paper-v1": "8d2976c0ebafabc0a875a93f2a64af3beb861ae3013c292ba2a4061701eb59a7",
}
#: The committed table of each of them (Markdown, as ``ccsbench leaderboard --format md`` writes it).
COMMITTED_TABLES: dict[str, Path] = {
    name: Path(__file__).parent / "results" / f"{name}.md" for name in PUBLISHED_SECRETS
}
#: Columns of the Markdown tables that hold timings (they differ from machine to machine).
TIMING_COLUMNS = ("Decision time", "CPU per decision")
#: Placeholder of a left-out cell or value.
ELIDED = "…"
#: Report lines that describe the machine that ran, not the results (left out of the comparison).
MACHINE_LINES = ("- Agent isolation (",)


def default_db(scenarios: str) -> Path:
    """The store a run on ``scenarios`` uses when no ``--db`` is given: the set's own store when it has a
    published secret, else ``ccsbench-results.sqlite``."""
    if scenarios in PUBLISHED_SECRETS:
        return Path(f"ccsbench-{scenarios}.sqlite")
    return DEFAULT_DB


def published_secret(scenarios: str) -> bytes | None:
    """The published secret of a public set's default store, None for other sets."""
    text = PUBLISHED_SECRETS.get(scenarios)
    return bytes.fromhex(text) if text is not None else None


def comparable_table(markdown: str) -> list[str]:
    """The lines of a Markdown report with what differs between machines left out: the cells of the
    timing columns (:data:`TIMING_COLUMNS`), the time of the latest finished episode and the lines of the
    agents' isolation (:data:`MACHINE_LINES`: the sandbox and control groups of the machine that ran)."""
    lines, timing = [], set()
    for line in markdown.rstrip().splitlines():
        if line.startswith(MACHINE_LINES):
            continue
        line = re.sub(r"latest finished [0-9T:.+\-]+", f"latest finished {ELIDED}", line.rstrip())
        if not line.startswith("|"):
            timing = set()
            lines.append(line)
            continue
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        if not timing and any(name in cells for name in TIMING_COLUMNS):
            timing = {i for i, cell in enumerate(cells) if cell in TIMING_COLUMNS}
        elif timing and not set(line) <= set("|-: "):
            cells = [ELIDED if i in timing else cell for i, cell in enumerate(cells)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def table_differences(produced: str, committed: str) -> list[str]:
    """A unified diff of two Markdown reports without their timings (empty when they agree)."""
    return list(
        difflib.unified_diff(
            comparable_table(committed), comparable_table(produced), "committed", "produced", lineterm=""
        )
    )
