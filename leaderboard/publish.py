"""``ccsbench publish``: a results store as a bundle that a reader checks without trusting its authors.

``ccsbench publish --db STORE --out DIR [--scenarios SET ...]`` writes into DIR (new or empty):

* ``rows.sqlite``: a copy of the store (SQLite's backup API, one file, no WAL) with every episode of the
  published scenario sets. The store's secret is left out (and the copy vacuumed, so that no free page
  keeps it) unless it was already revealed (``ccsbench secret``); the manifest says which;
* ``scenarios/<id>-<hash>.json``: each published scenario set, whose content hash the rows carry;
* ``index.html`` and ``leaderboard.md``: the leaderboard's HTML report (its tables filter and sort, its
  charts show values on hover, and it lists the commands that rerun it) and Markdown table of the
  scenario set; with several sets, ``index.html`` links one directory
  per set holding both;
* ``manifest.json`` (:func:`build_manifest`): the ccsbench version, Python and platform, the distributions
  that played (:func:`distribution_record`: name, version and a SHA-256 over their files), the scenario
  sets (id, content hash, configuration and its hash), the secret's status, seed scheme and a commitment
  to it (:func:`secret_commitment`), and the SHA-256 of every row's canonical JSON (:func:`row_digest`) with
  a digest of them all (:func:`rows_digest`);
* ``README.md``: what the bundle holds and the command that checks it, ``ccsbench verify DIR``
  (``leaderboard.verify``).

**Distribution hash.** A distribution's ``files_sha256`` is the SHA-256 of the lines
``<path> <sha256 of the file>`` (sorted by path) of every file of its top-level import packages (its
``top_level.txt``, else the modules its entry points name), found where Python imports them from, without
``__pycache__``: the code that runs, read from disk, the same for a wheel install and an editable install
of the same source. Files outside the packages (metadata, console scripts whose first line names the
interpreter) are left out: they differ from one install to the next without changing what runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import hashlib
import html
import importlib.util
import json
import os
import platform
import sqlite3
import sys
from collections.abc import Iterable, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import ccsbench_core
from ccsbench_core.ccs import config_hash
from ccsbench_core.scenarios import PRIOR_DRAW, ScenarioSet, content_hash, registered, resolve
from leaderboard.records import EpisodeRow
from leaderboard.store import DEFAULT_DB, Store

if TYPE_CHECKING:
    from leaderboard.report.rerun import StoreFacts

__all__ = [
    "BUNDLE_FORMAT",
    "CORE_DISTRIBUTION",
    "MANIFEST_FILE",
    "ROWS_FILE",
    "add_arguments",
    "build_manifest",
    "canonical_json",
    "distribution_record",
    "main",
    "publish",
    "row_digest",
    "rows_digest",
    "scenario_set_of",
    "secret_commitment",
]

#: Version of the bundle's layout and manifest.
BUNDLE_FORMAT = 1
MANIFEST_FILE = "manifest.json"
ROWS_FILE = "rows.sqlite"
SCENARIOS_DIR = "scenarios"
#: The distribution of ccsbench itself (the environment, the runner, the ranking).
CORE_DISTRIBUTION = "ccsbench"
#: How ``files_sha256`` is computed (written into the manifest).
FILES_HASH_METHOD = (
    "sha256 of the lines '<path> <sha256 of the file>' (sorted by path) of every file of the distribution's "
    "top-level import packages as Python imports them, __pycache__ left out"
)


# ---------------------------------------------------------------------------------------------------------
# digests


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and no whitespace: one text for one value."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def _sha256(text: str | bytes) -> str:
    return hashlib.sha256(text.encode() if isinstance(text, str) else text).hexdigest()


def row_digest(row: EpisodeRow) -> str:
    """SHA-256 of the canonical JSON of every field of ``row`` (a changed reward, seed or timing changes
    it)."""
    return _sha256(canonical_json(dataclasses.asdict(row)))


def rows_digest(digests: Iterable[str]) -> str:
    """SHA-256 of the row digests, one a line, in the manifest's order."""
    return _sha256("\n".join(digests))


def secret_commitment(secret: bytes) -> str:
    """SHA-256 of the secret behind a domain prefix: a bundle published before its secret is revealed
    commits to it, so that a secret handed over later is checked to be the one that seeded the rows."""
    return _sha256(b"ccsbench store secret\x00" + secret)


# ---------------------------------------------------------------------------------------------------------
# distributions


def _top_level_names(distribution: metadata.Distribution) -> list[str]:
    text = distribution.read_text("top_level.txt") or ""
    names = [name for name in text.split() if name]
    if not names:  # a distribution without top_level.txt: the modules its entry points name
        names = sorted({ep.value.split(":")[0].split(".")[0].strip() for ep in distribution.entry_points})
    return sorted(set(names))


def _package_files(name: str) -> dict[str, Path]:
    """Relative path -> file of a top-level import package or module (none when it cannot be found)."""
    spec = importlib.util.find_spec(name)  # a top-level name: found, not imported
    if spec is None:
        return {}
    if spec.submodule_search_locations:
        files: dict[str, Path] = {}
        for location in spec.submodule_search_locations:
            for folder, dirs, names in os.walk(location):
                dirs[:] = sorted(d for d in dirs if d != "__pycache__")
                for file_name in names:
                    path = Path(folder, file_name)
                    if path.suffix != ".pyc":
                        files[f"{name}/{path.relative_to(location).as_posix()}"] = path
        return files
    return {Path(spec.origin).name: Path(spec.origin)} if spec.origin else {}


def distribution_record(name: str) -> dict[str, Any]:
    """What is installed of distribution ``name``: ``{"name", "installed": False}`` when nothing is, else
    its version, its top-level ``packages``, the SHA-256 of each of their ``files`` and ``files_sha256``
    over them all (module docstring)."""
    try:
        distribution = metadata.distribution(name)
    except metadata.PackageNotFoundError:
        return {"name": name, "installed": False}
    packages = _top_level_names(distribution)
    files: dict[str, str] = {}
    for package in packages:
        for relative, path in _package_files(package).items():
            files[relative] = _sha256(path.read_bytes())
    listing = "".join(f"{path} {digest}\n" for path, digest in sorted(files.items()))
    return {
        "name": name,
        "installed": True,
        "version": distribution.version,
        "packages": packages,
        "files_sha256": _sha256(listing),
        "files": dict(sorted(files.items())),
    }


# ---------------------------------------------------------------------------------------------------------
# scenario sets


def scenario_set_of(set_id: str, set_hash: str, given: Sequence[ScenarioSet], secret: bytes) -> ScenarioSet:
    """The scenario set of stored episodes (id and content hash): one of ``given`` with that hash, else
    the registered set or the store's secret draw of that id; ValueError naming ``--scenarios`` when none
    has the hash."""
    for scenario_set in given:
        if scenario_set.hash == set_hash:
            return scenario_set
    candidates = [registered().get(set_id)]
    draw = PRIOR_DRAW.match(_prior_text(set_id) or "")
    if draw is not None:
        candidates.append(resolve(draw.group(0), secret=secret))
    for candidate in candidates:
        if candidate is not None and candidate.hash == set_hash:
            return candidate
    raise ValueError(
        f"--scenarios: the store holds episodes of {set_id} (content hash {set_hash[:12]}…), which is "
        "neither a registered set nor a secret draw of the store: give its scenario-set file "
        "(--scenarios FILE.json)"
    )


def _prior_text(set_id: str) -> str | None:
    """``prior:N@preset`` of a secret draw's id ``prior-<preset>-n<N>-v1`` (None for other ids)."""
    from ccsbench_core.ccs import CCSConfig

    if not set_id.startswith("prior-") or not set_id.endswith("-v1"):
        return None
    preset, _, n = set_id[len("prior-") : -len("-v1")].rpartition("-n")
    names = [name for name in CCSConfig.preset_names() if name.lower() == preset] if n.isdigit() else []
    return f"prior:{n}@{names[0]}" if names else None


def _scenario_file(scenario_set: ScenarioSet) -> str:
    return f"{SCENARIOS_DIR}/{scenario_set.id}-{scenario_set.hash[:12]}.json"


# ---------------------------------------------------------------------------------------------------------
# the bundle


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} is a file; expected a new or empty directory")
    if out.is_dir() and any(out.iterdir()):
        raise ValueError(f"--out: {out} is not empty; publish into a new or empty directory")
    if not out.resolve().parent.is_dir():
        raise ValueError(f"--out: the directory {out.resolve().parent} does not exist")


def _copy_rows(store: Store, target: Path, sets: Iterable[tuple[str, str]], keep_secret: bool) -> None:
    """Copy the store into ``target`` with SQLite's backup API, keep the episodes of ``sets`` (id, hash)
    only, drop the secret unless ``keep_secret``, and vacuum (no free page keeps what was dropped)."""
    source = sqlite3.connect(f"file:{store.path.resolve()}?mode=ro", uri=True, timeout=60)
    copy = sqlite3.connect(target, isolation_level=None)
    try:
        source.backup(copy)
        copy.execute("PRAGMA journal_mode = DELETE")
        copy.execute("PRAGMA secure_delete = ON")
        copy.execute("BEGIN")
        copy.execute("CREATE TEMP TABLE published (scenario_set TEXT, scenario_set_hash TEXT)")
        copy.executemany("INSERT INTO published VALUES (?, ?)", sorted(sets))
        copy.execute(
            "DELETE FROM episodes WHERE (scenario_set, scenario_set_hash) NOT IN "
            "(SELECT scenario_set, scenario_set_hash FROM published)"
        )
        if not keep_secret:
            copy.execute("DELETE FROM meta WHERE key = 'secret'")
        copy.execute("COMMIT")
        copy.execute("VACUUM")
    finally:
        copy.close()
        source.close()


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def build_manifest(
    rows: Sequence[EpisodeRow],
    scenario_sets: Sequence[ScenarioSet],
    store: Store,
    secret_included: bool,
    reports: Mapping[str, dict[str, str]],
) -> dict[str, Any]:
    """The manifest of a bundle of ``rows`` (module docstring); ``reports`` gives the report files of each
    scenario set by its hash."""
    distributions = sorted({row.distribution for row in rows} - {"unknown", CORE_DISTRIBUTION})
    entries = [row.identity() | {"sha256": row_digest(row)} for row in rows]
    sets = []
    for scenario_set in scenario_sets:
        of_set = [row for row in rows if row.key.scenario_set_hash == scenario_set.hash]
        sets.append(
            {
                "id": scenario_set.id,
                "hash": scenario_set.hash,
                "public": scenario_set.public,
                "config": scenario_set.config_name,
                "config_hash": config_hash(scenario_set.config),
                "file": _scenario_file(scenario_set),
                "rows": len(of_set),
                "solvers": sorted({row.key.solver for row in of_set}),
            }
            | reports[scenario_set.hash]
        )
    return {
        "format": BUNDLE_FORMAT,
        "created_at": _now(),
        "ccsbench_version": ccsbench_core.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "numpy": np.__version__,
        "files_hash_method": FILES_HASH_METHOD,
        "distributions": [distribution_record(name) for name in [CORE_DISTRIBUTION, *distributions]],
        "secret": {
            "included": secret_included,
            "status": store.secret_status,
            "seed_scheme": store.seed_scheme,
            "sha256": secret_commitment(store.secret),
        },
        "scenario_sets": sets,
        "rows": {
            "file": ROWS_FILE,
            "count": len(entries),
            "sha256": rows_digest(entry["sha256"] for entry in entries),
            "episodes": entries,
        },
    }


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def _write_reports(
    out: Path,
    scenario_sets: Sequence[ScenarioSet],
    rows: Sequence[EpisodeRow],
    secret_status: str,
    selections: Sequence[dict[str, Any]],
    facts: StoreFacts | None = None,
) -> dict[str, dict[str, str]]:
    """The HTML report and Markdown table of each scenario set; returns their paths by the set's hash.
    ``facts``: what the store records beyond its rows, for the reports' rerun commands."""
    from leaderboard import report
    from leaderboard.commands import rank_scenario_set

    single = len(scenario_sets) == 1
    written: dict[str, dict[str, str]] = {}
    for scenario_set in scenario_sets:
        of_set = [row for row in rows if row.key.scenario_set_hash == scenario_set.hash]
        ranking = rank_scenario_set(scenario_set, of_set, secret_status, selections=selections)
        folder = "" if single else f"{scenario_set.id}-{scenario_set.hash[:12]}/"
        paths = {"report": f"{folder}index.html", "table": f"{folder}leaderboard.md"}
        _write(out / paths["report"], report.render(ranking, of_set, "html", store=facts))
        _write(out / paths["table"], report.render(ranking, of_set, "md"))
        written[scenario_set.hash] = paths
    if not single:
        _write(out / "index.html", _index_page(scenario_sets, written))
    return written


def _index_page(scenario_sets: Sequence[ScenarioSet], reports: Mapping[str, dict[str, str]]) -> str:
    items = "".join(
        f'<li><a href="{html.escape(reports[s.hash]["report"])}">{html.escape(s.id)}</a> '
        f"(content hash <code>{s.hash[:12]}…</code>, {len(s)} scenarios)</li>"
        for s in scenario_sets
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        "<title>ccsbench leaderboards</title></head><body><main>"
        f"<h1>ccsbench leaderboards</h1><ul>{items}</ul>"
        f"<p>Every episode is in <code>{ROWS_FILE}</code>; <code>ccsbench verify .</code> checks them "
        f"against <code>{MANIFEST_FILE}</code> and replays a sample.</p></main></body></html>\n"
    )


def _readme(manifest: Mapping[str, Any]) -> str:
    secret = manifest["secret"]
    if secret["included"]:
        replay = f"The store's secret was revealed ({secret['status']}); it is in `{ROWS_FILE}`."
    else:
        replay = (
            f"The store's secret is not in the bundle ({secret['status']}); the replays need it from its "
            "owner: `ccsbench verify . --secret HEX` (checked against the manifest's commitment)."
        )
    distributions = "\n".join(
        f"- {d['name']} {d.get('version', '(not installed when published)')}"
        for d in manifest["distributions"]
    )
    return (
        f"# A ccsbench results bundle\n\n{manifest['rows']['count']} episodes of "
        f"{', '.join(s['id'] for s in manifest['scenario_sets'])} (`{ROWS_FILE}`), their leaderboard "
        f"(`index.html`), the scenario sets (`{SCENARIOS_DIR}/`) and `{MANIFEST_FILE}`: the digest of every "
        "episode and of the code that played them.\n\nTo check it, install these distributions (the "
        f"same versions):\n\n{distributions}\n\nand run `ccsbench verify . --sample 20`: it checks the "
        "digests, the installed code, the tables and the seeds, and replays 20 random episodes, which must "
        f"be bit-identical in their actions, observations and rewards. {replay}\n"
    )


def publish(db: str | Path, out: str | Path, scenarios: Sequence[str] = ()) -> dict[str, Any]:
    """Write the bundle of store ``db`` into ``out`` (module docstring); returns its manifest.

    ``scenarios`` selects the scenario sets to publish (ids, files or ``prior:N``, as ``--scenarios``
    names them; default: every set with episodes in the store). ValueError on bad input, before anything is
    written."""
    out = Path(out)
    _check_out(out)
    if not Path(db).is_file():
        raise ValueError(f"--db: {db} does not exist")
    with Store(db, readonly=True) as store:
        stored = {(r.key.scenario_set, r.key.scenario_set_hash) for r in store.rows()}
        if not stored:
            raise ValueError(f"--db: {db} holds no episodes: nothing to publish")
        given = [resolve(text, secret=store.secret) for text in scenarios]
        for scenario_set in given:
            if (scenario_set.id, scenario_set.hash) not in stored:
                raise ValueError(f"--scenarios: {db} holds no episodes of {scenario_set.id} (this content)")
        chosen = {(s.id, s.hash) for s in given} if given else stored
        sets = [scenario_set_of(i, h, given, store.secret) for i, h in sorted(chosen)]
        for scenario_set in sets:
            if content_hash(scenario_set.to_dict()) != scenario_set.hash:
                raise ValueError(f"--scenarios: {scenario_set.id} does not reproduce its content hash")
        # a published secret (a public set's default store) is public already
        revealed = store.secret_revealed_at is not None or store.secret_origin == "published"
        out.mkdir(exist_ok=True)
        _copy_rows(store, out / ROWS_FILE, chosen, keep_secret=revealed)
        with Store(out / ROWS_FILE, readonly=True) as copy:
            rows = copy.rows()
        for scenario_set in sets:
            _write(out / _scenario_file(scenario_set), json.dumps(scenario_set.to_dict(), indent=1) + "\n")
        from leaderboard.report.rerun import store_facts

        facts = store_facts(db, store)
        reports = _write_reports(out, sets, rows, store.secret_status, store.selections(), facts)
        manifest = build_manifest(rows, sets, store, revealed, reports)
    _write(out / MANIFEST_FILE, json.dumps(manifest, indent=1) + "\n")
    _write(out / "README.md", _readme(manifest))
    return manifest


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``ccsbench publish``."""
    parser.add_argument(
        "--db", type=Path, default=DEFAULT_DB, help=f"the results store (default {DEFAULT_DB})"
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="the bundle's directory (new or empty)"
    )
    parser.add_argument(
        "--scenarios",
        action="append",
        default=[],
        metavar="SET",
        help="publish this scenario set only (repeatable): a registered id, a scenario-set .json file "
        "(needed for a private set) or prior:N[@preset]; default: every set with episodes in the store",
    )


def main(args: argparse.Namespace) -> int:
    """``ccsbench publish``."""
    manifest = publish(args.db, args.out, args.scenarios)
    secret = manifest["secret"]
    withheld = (
        "included (it was revealed)"
        if secret["included"]
        else "withheld (private; the manifest commits to it)"
    )
    for scenario_set in manifest["scenario_sets"]:
        print(
            f"{scenario_set['id']}: {scenario_set['rows']} episode(s), "
            f"report {args.out / scenario_set['report']}"
        )
    print(
        f"wrote {args.out}: {manifest['rows']['count']} episode(s), "
        f"rows digest {manifest['rows']['sha256']}, secret {withheld}",
        file=sys.stderr,
    )
    digest = hashlib.sha256((args.out / MANIFEST_FILE).read_bytes()).hexdigest()
    print(
        f"manifest sha256 {digest} (cite it with the table: ccsbench verify --expect checks it)",
        file=sys.stderr,
    )
    return 0
