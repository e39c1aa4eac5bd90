"""``ccsbench verify``: check a bundle of ``ccsbench publish`` without trusting whoever made it.

``ccsbench verify DIR [--sample N] [--seed S] [--secret HEX] [--expect SHA256] [--json]`` installs nothing;
it checks, in this order, and reports each check as ok or failed:

1. **manifest**: its SHA-256 (``--expect``: the one cited with the table must match);
2. **rows**: every episode of ``rows.sqlite`` against its digest in the manifest (a changed reward, seed
   or timing, a deleted or an added row are named), and the digest of them all;
3. **scenario sets**: each set's file reproduces its content hash and configuration hash, and every row's
   realization is the set's scenario of its index;
4. **tables**: each published Markdown table equals the leaderboard's ranking of the rows (timings aside);
5. **distributions**: each distribution the manifest lists is installed here in the same version with the
   same files (``leaderboard.publish.distribution_record``; differing files are named);
6. **seeds**: every row's seeds derive from the store's secret (from the bundle when it was revealed, else
   ``--secret``, checked against the manifest's commitment) under the store's seed scheme;
7. **replays**: N episodes drawn at random (``--sample``, default 10; ``--seed`` makes the draw
   repeatable, else it is printed) are played again as the leaderboard plays them (``leaderboard.replay``:
   the environment in workers of this verification, each agent in the runner's sandbox, which shows it
   neither the bundle nor this process; ``--workers``, ``--deadline`` and ``--memory-mb`` as for
   ``ccsbench run``) and compared here with the stored ones: reported as identical, as differing at step
   T (which of action, observation and reward, or the fault it ends in), or as not reproducible by nature
   (``time-dependent``: a CPU-seconds budget; ``not-replayable``: a fault the sandbox or the machine
   decides), or ``unavailable`` (the solver that played is not installed here in that version).

Exit status 0 when every check passed and no replay differs or was unavailable, 1 otherwise, 2 on bad
input (among it ``--sample`` > 0 for a bundle whose secret is withheld and no ``--secret``: its episodes
cannot be replayed, since their noise is keyed by that secret; and ``--sample`` > 0 where the agent
sandbox is not in force, ``leaderboard.replay.SandboxUnavailableError``: no solver is replayed outside
it).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import random
import secrets
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ccsbench_core.episode import parse_secret
from ccsbench_core.plugins import Registry
from ccsbench_core.scenarios import ScenarioSet, load_file
from leaderboard.catalog import Catalog, sandboxed_registry
from leaderboard.publish import (
    BUNDLE_FORMAT,
    MANIFEST_FILE,
    canonical_json,
    distribution_record,
    row_digest,
    rows_digest,
    secret_commitment,
)
from leaderboard.records import EpisodeRow
from leaderboard.replay import Replay, SandboxUnavailableError, expected_seeds, replay_rows
from leaderboard.runner import DEFAULT_DEADLINE_SECONDS, DEFAULT_MEMORY_MB, SANDBOX_ENV, RunOptions
from leaderboard.store import Store

__all__ = ["DEFAULT_SAMPLE", "Check", "EpisodeReplay", "Verification", "add_arguments", "main", "verify"]

#: Episodes replayed when ``--sample`` is not given.
DEFAULT_SAMPLE = 10
#: Replay outcomes that fail a verification (the others are identical or not reproducible by nature).
FAILING_REPLAYS = ("differs", "unavailable")
#: Rows or files named at most in one check's detail.
SHOWN = 5


@dataclass(frozen=True)
class Check:
    """One check of a bundle: its name, whether it passed, and what it found."""

    name: str
    ok: bool
    detail: str


@dataclass(frozen=True)
class EpisodeReplay:
    """The replay of one sampled episode."""

    episode: str
    status: str
    detail: str


@dataclass
class Verification:
    """Every check of a bundle and the replays of its sample; :attr:`passed` is the verdict."""

    bundle: str
    manifest_sha256: str
    checks: list[Check] = field(default_factory=list)
    replays: list[EpisodeReplay] = field(default_factory=list)
    sample_seed: int | None = None

    @property
    def passed(self) -> bool:
        """Every check passed and no replay differed or was unavailable."""
        return all(c.ok for c in self.checks) and not any(r.status in FAILING_REPLAYS for r in self.replays)

    def to_dict(self) -> dict[str, Any]:
        """The checks, the replays and the verdict, as JSON values."""
        return asdict(self) | {"passed": self.passed}

    def lines(self) -> list[str]:
        """The report as text: one line per check and per replay, and the verdict."""
        out = [f"{'ok' if c.ok else 'FAILED':<7} {c.name}: {c.detail}" for c in self.checks]
        if self.replays:
            out.append(f"replays of {len(self.replays)} episode(s) drawn with --seed {self.sample_seed}:")
            out += [f"  {r.status:<15} {r.episode}: {r.detail}" for r in self.replays]
        counts: dict[str, int] = {}
        for r in self.replays:
            counts[r.status] = counts.get(r.status, 0) + 1
        replayed = ", ".join(f"{n} {status}" for status, n in sorted(counts.items())) or "none replayed"
        failed = sum(not c.ok for c in self.checks)
        verdict = "verified" if self.passed else "NOT verified"
        out.append(
            f"{verdict}: {len(self.checks) - failed} of {len(self.checks)} checks passed; replays: {replayed}"
        )
        return out


def _describe(row: EpisodeRow) -> str:
    return _describe_identity(row.identity())


def _describe_identity(identity: Mapping[str, Any]) -> str:
    return (
        f"{identity['solver']} on {identity['scenario_set']} #{identity['scenario_index']} "
        f"rep {identity['repetition']}"
    )


def _shown(items: Sequence[str]) -> str:
    more = f" and {len(items) - SHOWN} more" if len(items) > SHOWN else ""
    return "; ".join(items[:SHOWN]) + more


def _load_manifest(bundle: Path) -> tuple[dict[str, Any], bytes]:
    if not bundle.is_dir():
        raise ValueError(f"DIR: expected the directory of a ccsbench bundle, got {bundle}")
    path = bundle / MANIFEST_FILE
    try:
        data = path.read_bytes()
        manifest = json.loads(data)
    except OSError:
        raise ValueError(f"DIR: {bundle} has no {MANIFEST_FILE}: not a bundle of ccsbench publish") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"DIR: {path} is not valid JSON ({error})") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("format"), int):
        raise ValueError(f"DIR: {path} is not the manifest of a ccsbench bundle")
    if manifest["format"] > BUNDLE_FORMAT:
        raise ValueError(
            f"DIR: {path} has bundle format {manifest['format']}, newer than this ccsbench's {BUNDLE_FORMAT}"
        )
    return manifest, data


def _check_rows(rows: Sequence[EpisodeRow], manifest: Mapping[str, Any]) -> Check:
    listed = {canonical_json({k: v for k, v in e.items() if k != "sha256"}): e["sha256"]
              for e in manifest["rows"]["episodes"]}  # fmt: skip
    present = {canonical_json(row.identity()): row for row in rows}
    changed = [
        _describe(present[k])
        for k, digest in listed.items()
        if k in present and row_digest(present[k]) != digest
    ]
    missing = [_describe_identity(json.loads(k)) for k in listed if k not in present]
    extra = [_describe(present[k]) for k in present if k not in listed]
    problems = [f"changed: {_shown(changed)}"] if changed else []
    problems += [f"missing from the rows: {_shown(missing)}"] if missing else []
    problems += [f"not in the manifest: {_shown(extra)}"] if extra else []
    entries = manifest["rows"]["episodes"]
    if (
        rows_digest(e["sha256"] for e in entries) != manifest["rows"]["sha256"]
        or len(entries) != manifest["rows"]["count"]
    ):
        problems.append("the manifest's digest of all rows does not match its own row digests")
    if problems:
        return Check(
            "rows", False, f"{len(rows)} row(s) against {len(listed)} in the manifest; " + "; ".join(problems)
        )
    return Check(
        "rows", True, f"{len(rows)} row(s), each matching its digest; all rows {manifest['rows']['sha256']}"
    )


def _scenario_sets(
    bundle: Path, manifest: Mapping[str, Any], rows: Sequence[EpisodeRow]
) -> tuple[Check, dict[str, ScenarioSet]]:
    """The bundle's scenario sets by hash, and the check that they and the rows agree."""
    from ccsbench_core.ccs import config_hash

    sets: dict[str, ScenarioSet] = {}
    problems = []
    for listed in manifest["scenario_sets"]:
        try:
            scenario_set = load_file(bundle / listed["file"])
        except ValueError as error:
            problems.append(f"{listed['id']}: {error}")
            continue
        if scenario_set.hash != listed["hash"]:
            problems.append(
                f"{listed['id']}: the file's content hash is {scenario_set.hash}, "
                f"the manifest's {listed['hash']}"
            )
            continue
        if config_hash(scenario_set.config) != listed["config_hash"]:
            problems.append(
                f"{listed['id']}: configuration {scenario_set.config_name} "
                f"does not hash to {listed['config_hash']}"
            )
        sets[scenario_set.hash] = scenario_set
    strays = []
    for row in rows:
        played_on = sets.get(row.key.scenario_set_hash)
        if played_on is None or not 0 <= row.key.scenario_index < len(played_on):
            strays.append(f"{_describe(row)}: no such scenario in the bundle's sets")
        elif json.loads(json.dumps(row.scenario)) != played_on.realizations[row.key.scenario_index].to_dict():
            strays.append(f"{_describe(row)}: its realization is not the set's")
        elif row.config_hash != config_hash(played_on.config):
            strays.append(f"{_describe(row)}: played on another configuration ({row.config_hash})")
    problems += [_shown(strays)] if strays else []
    names = ", ".join(f"{s.id} ({s.hash[:12]}…)" for s in sets.values())
    if problems:
        return Check("scenario sets", False, "; ".join(problems)), sets
    return Check(
        "scenario sets",
        True,
        f"{names}: content and configuration hashes reproduced, every row's realization is its set's",
    ), sets


def _check_tables(
    bundle: Path,
    manifest: Mapping[str, Any],
    sets: Mapping[str, ScenarioSet],
    rows: Sequence[EpisodeRow],
    secret_status: str,
    selections: Sequence[dict[str, Any]],
) -> Check:
    from leaderboard import report
    from leaderboard.commands import rank_scenario_set
    from leaderboard.published import table_differences

    problems, equal = [], []
    for listed in manifest["scenario_sets"]:
        scenario_set = sets.get(listed["hash"])
        of_set = [row for row in rows if row.key.scenario_set_hash == listed["hash"]]
        if scenario_set is None or not of_set:
            problems.append(f"{listed['id']}: no scenario set or no rows to rank")
            continue
        ranking = rank_scenario_set(scenario_set, of_set, secret_status, selections=selections)
        ranked = report.render(ranking, of_set, "md")
        try:
            published = (bundle / listed["table"]).read_text(encoding="utf-8")
        except OSError:
            problems.append(f"{listed['id']}: {listed['table']} is missing")
            continue
        differences = table_differences(ranked, published)
        if differences:
            changed = [line for line in differences if line[:1] in "+-" and line[:3] not in ("+++", "---")]
            problems.append(f"{listed['table']} differs from the ranking of the rows: {_shown(changed)}")
        else:
            equal.append(listed["table"])
    if problems:
        return Check("tables", False, "; ".join(problems))
    return Check("tables", True, f"{', '.join(equal)} equal(s) the ranking of the rows (timings aside)")


def _check_distributions(manifest: Mapping[str, Any]) -> Check:
    problems, same = [], []
    for listed in manifest["distributions"]:
        name = listed["name"]
        if not listed.get("installed"):
            problems.append(f"{name}: was not installed when the bundle was published (its code is unknown)")
            continue
        here = distribution_record(name)
        if not here["installed"]:
            problems.append(f"{name}: not installed here (the bundle lists {name} {listed['version']})")
        elif here["version"] != listed["version"]:
            problems.append(f"{name}: {here['version']} is installed, the bundle lists {listed['version']}")
        elif here["files_sha256"] != listed["files_sha256"]:
            theirs, ours = listed.get("files", {}), here["files"]
            differing = sorted(p for p in theirs.keys() | ours.keys() if theirs.get(p) != ours.get(p))
            problems.append(f"{name} {here['version']}: other files than the bundle's: {_shown(differing)}")
        else:
            same.append(f"{name} {here['version']}")
    if problems:
        return Check(
            "distributions", False, "; ".join(problems) + (f" (the same: {', '.join(same)})" if same else "")
        )
    return Check("distributions", True, f"{', '.join(same)} installed with the bundle's files")


def _secret(
    bundle_store: Store, manifest: Mapping[str, Any], given: str | None, sample: int
) -> tuple[bytes | None, Check | None]:
    """The store's secret (from the bundle or ``--secret``) and the check of it; ValueError when replays
    are asked for and it is withheld and not given."""
    commitment = manifest["secret"]["sha256"]
    if given is not None:
        secret = parse_secret(given)
        if secret_commitment(secret) != commitment:
            raise ValueError(
                "--secret: not the secret of the bundle's store (it does not match the manifest's commitment)"
            )
        return secret, Check("secret", True, "--secret matches the manifest's commitment")
    if bundle_store.secret:
        ok = secret_commitment(bundle_store.secret) == commitment
        detail = (
            "revealed; the bundle's secret matches the manifest's commitment"
            if ok
            else "the bundle's secret does not match the manifest's commitment"
        )
        return bundle_store.secret, Check("secret", ok, detail)
    if sample > 0:
        raise ValueError(
            f"--secret: the bundle's secret is withheld ({manifest['secret']['status']}): every episode's "
            "noise and agent seed are keyed by it, so no episode can be replayed without it. Ask the store's "
            "owner to reveal it (ccsbench secret) and pass --secret HEX, or check the digests alone with "
            "--sample 0"
        )
    return None, None


def _check_seeds(rows: Sequence[EpisodeRow], secret: bytes, scheme: str) -> Check:
    wrong = [_describe(r) for r in rows if expected_seeds(r, secret, scheme).to_dict() != r.seed]
    if wrong:
        return Check("seeds", False, f"{len(wrong)} row(s) not seeded by the secret: {_shown(wrong)}")
    return Check("seeds", True, f"every row's seeds derive from the secret (seed scheme {scheme})")


def _replays(
    rows: Sequence[EpisodeRow],
    sets: Mapping[str, ScenarioSet],
    secret: bytes,
    scheme: str,
    sample: int,
    seed: int,
    registry: Registry,
    options: RunOptions,
) -> list[EpisodeReplay]:
    chosen = random.Random(seed).sample(list(rows), min(sample, len(rows)))
    outcomes: dict[int, Replay] = {}
    played = []
    for i, row in enumerate(chosen):
        scenario_set = sets.get(row.key.scenario_set_hash)
        if scenario_set is None:
            outcomes[i] = Replay("unavailable", "its scenario set is not in the bundle")
        else:
            played.append((i, row, scenario_set.config_name))
    replayed = replay_rows([(row, name) for _, row, name in played], secret, scheme, registry, options)
    outcomes |= {i: result for (i, _, _), result in zip(played, replayed, strict=True)}
    out = []
    for i, row in enumerate(chosen):
        result = outcomes[i]
        detail = result.describe() if result.status != "identical" else f"{result.steps} steps"
        out.append(EpisodeReplay(_describe(row), result.status, detail))
    return out


def _sandboxed_solvers(bundle: Path, options: RunOptions) -> Catalog:
    """The installed solvers as the agent sandbox describes them (the bundle hidden from the describing
    processes); :class:`~leaderboard.replay.SandboxUnavailableError` when the sandbox is not in force."""
    if not options.sandbox:
        raise SandboxUnavailableError(f"none: disabled by {SANDBOX_ENV}=0")
    catalog = sandboxed_registry(sandbox=True, hidden_paths=options.hidden_paths)
    if catalog.sandbox.startswith("none"):
        raise SandboxUnavailableError(catalog.sandbox)
    return catalog


def verify(
    bundle: str | Path,
    sample: int = DEFAULT_SAMPLE,
    seed: int | None = None,
    secret: str | None = None,
    expect: str | None = None,
    options: RunOptions | None = None,
) -> Verification:
    """Check the bundle in directory ``bundle`` (module docstring); ValueError on bad input, among it
    :class:`~leaderboard.replay.SandboxUnavailableError` when episodes are to be replayed and the agent
    sandbox is not in force. ``options``: the replays' agent limits and workers (default: the runner's);
    the bundle's directory is added to what the agents must not read."""
    if isinstance(sample, bool) or not isinstance(sample, int) or sample < 0:
        raise ValueError(f"--sample: expected an integer >= 0, got {sample!r}")
    bundle = Path(bundle)
    manifest, data = _load_manifest(bundle)
    digest = hashlib.sha256(data).hexdigest()
    sample_seed = seed if seed is not None else secrets.randbelow(2**32)
    result = Verification(str(bundle), digest, sample_seed=sample_seed)
    if expect is not None:
        ok = expect.strip().lower() == digest
        result.checks.append(
            Check("manifest", ok, f"sha256 {digest}" + (" as expected" if ok else f", expected {expect}"))
        )
    rows_path = bundle / manifest["rows"]["file"]
    if not rows_path.is_file():
        raise ValueError(f"DIR: {bundle} has no {manifest['rows']['file']}")
    with Store(rows_path, readonly=True) as store:
        rows = store.rows()
        key, key_check = _secret(store, manifest, secret, sample)
        scheme, secret_status, selections = store.seed_scheme, store.secret_status, store.selections()
    options = options or RunOptions()
    options = dataclasses.replace(options, hidden_paths=(*options.hidden_paths, str(bundle.resolve())))
    registry = _sandboxed_solvers(bundle, options) if key is not None and sample > 0 else Catalog()
    result.checks.append(_check_rows(rows, manifest))
    sets_check, sets = _scenario_sets(bundle, manifest, rows)
    result.checks += [
        sets_check,
        _check_tables(bundle, manifest, sets, rows, secret_status, selections),
        _check_distributions(manifest),
    ]
    if key is None:
        result.checks.append(
            Check("secret", True, "withheld: the seeds and replays are not checked (--sample 0)")
        )
        return result
    if key_check is not None:
        result.checks.append(key_check)
    result.checks.append(_check_seeds(rows, key, scheme))
    result.replays = _replays(rows, sets, key, scheme, sample, sample_seed, registry, options)
    return result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``ccsbench verify``."""
    parser.add_argument("bundle", type=Path, metavar="DIR", help="the directory ccsbench publish wrote")
    parser.add_argument(
        "--sample", type=int, default=DEFAULT_SAMPLE, metavar="N",
        help=f"episodes drawn at random and replayed (default {DEFAULT_SAMPLE}; 0: check the digests only)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=int, default=None, help="seed of the draw (default: a fresh one, printed)"
    )
    parser.add_argument(
        "--secret", default=None, metavar="HEX",
        help="the store's secret, when the bundle withholds it (its owner reveals it with ccsbench secret)",
    )  # fmt: skip
    parser.add_argument(
        "--expect", default=None, metavar="SHA256", help="the manifest's SHA-256 as cited with the table"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="environment workers of the replays (default: one per core)"
    )
    parser.add_argument(
        "--deadline", type=float, default=DEFAULT_DEADLINE_SECONDS,
        help="per-decision deadline of a replayed agent in seconds (a slower one ends its replay in a fault)",
    )  # fmt: skip
    parser.add_argument(
        "--memory-mb", type=int, default=DEFAULT_MEMORY_MB, help="memory cap of each replayed agent"
    )
    parser.add_argument("--json", action="store_true", help="the checks and replays as JSON")


def main(args: argparse.Namespace) -> int:
    """``ccsbench verify``: 0 when verified, 1 when anything differs."""
    options = RunOptions(workers=args.workers, deadline_seconds=args.deadline, memory_mb=args.memory_mb)
    result = verify(args.bundle, args.sample, args.seed, args.secret, args.expect, options)
    if args.json:
        print(json.dumps(result.to_dict(), indent=1))
    else:
        print("\n".join(result.lines()))
    return 0 if result.passed else 1
