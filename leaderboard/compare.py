"""``ccsbench compare``: two solvers, or two versions of one solver, on common random numbers.

Episodes seeded from the same store secret share their environment noise at every (scenario,
repetition): the same truth, the same sensor noise. Two solvers of one store, or one solver in two stores
with the same secret (an old and a new version: ``ccsbench secret --set`` gives the new store the old
one's secret), are then compared episode against episode, which removes the scenarios' variance from the
difference::

    ccsbench compare --db STORE A B                       # B against A, both in STORE
    ccsbench compare --db OLD.sqlite --against NEW.sqlite [SOLVER]

For every scenario both sides played, the difference B − A of the per-scenario means over the common
repetitions of: return, leak fraction, trap efficiency and CPU per decision, with a paired percentile
bootstrap CI over scenarios (as the leaderboard's, B = 10,000). An episode that a fault of B ended where
A's did not is a *new fault*. The verdict line says whether B is better, worse or not distinguishable in
return, and names significant leak increases and new faults; the exit status is 1 on a significant
regression (return lower, or leak fraction higher, with the CI excluding 0) or any new fault, else 0, so
the command works as a CI gate. Infrastructure faults take part in nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from leaderboard.ranking.statistics import bootstrap_ci, bootstrap_weights
from leaderboard.records import EpisodeRow
from leaderboard.store import DEFAULT_DB, Store

__all__ = ["Comparison", "MetricDifference", "add_arguments", "compare_rows", "main"]

#: (metric key, label, +1 when higher is better, -1 when lower is better, 0 when neither).
METRICS = (
    ("return", "Return", 1),
    ("leaked", "Leak fraction", -1),
    ("trap_efficiency", "Trap efficiency", 1),
    ("mean_decision_cpu_seconds", "CPU per decision [s]", 0),
)
#: Bootstrap resamples and seed (the leaderboard's).
N_BOOTSTRAP, BOOTSTRAP_SEED = 10_000, 20220401


@dataclass(frozen=True)
class MetricDifference:
    """Mean of A, mean of B and the paired difference B − A with its CI, over the common scenarios."""

    metric: str
    label: str
    a: float
    b: float
    difference: float
    ci: tuple[float, float]
    direction: int

    @property
    def significant(self) -> bool:
        return bool(self.ci[0] > 0 or self.ci[1] < 0)

    @property
    def worse(self) -> bool:
        """B is significantly worse in a metric with a direction."""
        return self.significant and self.direction * self.difference < 0

    @property
    def better(self) -> bool:
        return self.significant and self.direction * self.difference > 0


@dataclass
class Comparison:
    """The paired comparison of B against A (module docstring)."""

    a: str
    b: str
    scenario_set: str
    scenarios: int
    episodes: int
    metrics: list[MetricDifference]
    faults_a: int
    faults_b: int
    new_faults: list[dict[str, object]] = field(default_factory=list)
    confidence: float = 0.95

    @property
    def regression(self) -> bool:
        """B is significantly worse in return or leak fraction, or faults where A did not."""
        return bool(self.new_faults) or any(m.worse for m in self.metrics if m.metric in ("return", "leaked"))

    def verdict(self) -> str:
        """One line: the return's verdict, then significant leak changes and new faults."""
        ret = next(m for m in self.metrics if m.metric == "return")
        cell = f"{ret.difference:+.2f} [{ret.ci[0]:+.2f}, {ret.ci[1]:+.2f}]"
        if ret.better:
            text = f"{self.b} is better than {self.a}: return {cell}"
        elif ret.worse:
            text = f"{self.b} is worse than {self.a}: return {cell}"
        else:
            text = f"no significant difference in return between {self.b} and {self.a}: {cell}"
        text += f" over {self.scenarios} common scenarios"
        leak = next(m for m in self.metrics if m.metric == "leaked")
        if leak.significant:
            text += f"; leak fraction {leak.difference:+.3f} [{leak.ci[0]:+.3f}, {leak.ci[1]:+.3f}]"
        if self.new_faults:
            text += f"; {len(self.new_faults)} new fault(s) of {self.b}"
        return text + (" (regression)" if self.regression else "")

    def to_dict(self) -> dict[str, object]:
        out = asdict(self)
        out["verdict"] = self.verdict()
        out["regression"] = self.regression
        return out


def _scored(rows: Iterable[EpisodeRow]) -> dict[tuple[int, int], EpisodeRow]:
    return {(r.key.scenario_index, r.key.repetition): r for r in rows if r.scored}


def _value(row: EpisodeRow, metric: str) -> float:
    value = row.metrics.get(metric, math.nan)
    return float(value) if value is not None else math.nan


def compare_rows(
    rows_a: Sequence[EpisodeRow],
    rows_b: Sequence[EpisodeRow],
    a: str,
    b: str,
    confidence: float = 0.95,
    n_bootstrap: int = N_BOOTSTRAP,
) -> Comparison:
    """Compare the episodes ``rows_b`` against ``rows_a`` (one solver each, one scenario set and config,
    the same secret), paired on (scenario, repetition)."""
    for name, rows in (("A", rows_a), ("B", rows_b)):
        if not rows:
            raise ValueError(f"{name}: no stored episodes to compare")
    identities = {(r.key.scenario_set_hash, r.config_hash) for r in [*rows_a, *rows_b]}
    if len(identities) != 1:
        raise ValueError("the two sides were played on different scenario sets or POMDP configurations")
    side_a, side_b = _scored(rows_a), _scored(rows_b)
    common = sorted(set(side_a) & set(side_b))
    if not common:
        raise ValueError(f"{a} and {b} have no (scenario, repetition) in common to pair")
    scenarios = sorted({s for s, _ in common})
    per_scenario = np.full((len(scenarios), 3 * len(METRICS)), math.nan)
    for i, scenario in enumerate(scenarios):
        keys = [k for k in common if k[0] == scenario]
        for j, (metric, _, _) in enumerate(METRICS):
            va = np.array([_value(side_a[k], metric) for k in keys])
            vb = np.array([_value(side_b[k], metric) for k in keys])
            ok = np.isfinite(va) & np.isfinite(vb)
            if ok.any():
                per_scenario[i, 3 * j : 3 * j + 3] = va[ok].mean(), vb[ok].mean(), (vb[ok] - va[ok]).mean()
    weights = bootstrap_weights(len(scenarios), n_bootstrap, np.random.default_rng(BOOTSTRAP_SEED))
    ci = bootstrap_ci(weights, per_scenario, confidence)
    metrics = []
    for j, (metric, label, direction) in enumerate(METRICS):
        column = per_scenario[:, 3 * j : 3 * j + 3]
        means = [
            float(np.nanmean(column[:, c])) if np.isfinite(column[:, c]).any() else math.nan for c in range(3)
        ]
        k = 3 * j + 2
        metrics.append(MetricDifference(metric, label, *means, (float(ci[0, k]), float(ci[1, k])), direction))
    new_faults = [
        {
            "scenario": s,
            "repetition": r,
            "fault": side_b[(s, r)].fault,
            "detail": side_b[(s, r)].fault_detail[:200],
        }
        for s, r in common
        if side_b[(s, r)].fault is not None and side_a[(s, r)].fault is None
    ]
    return Comparison(
        a=a,
        b=b,
        scenario_set=rows_a[0].key.scenario_set,
        scenarios=len(scenarios),
        episodes=len(common),
        metrics=metrics,
        faults_a=sum(1 for k in common if side_a[k].fault is not None),
        faults_b=sum(1 for k in common if side_b[k].fault is not None),
        new_faults=new_faults,
        confidence=confidence,
    )


def to_markdown(comparison: Comparison) -> str:
    pct = f"{comparison.confidence * 100:g}%"
    lines = [
        f"# ccsbench compare: `{comparison.b}` against `{comparison.a}` on {comparison.scenario_set}",
        "",
        f"{comparison.episodes} paired episodes over {comparison.scenarios} scenarios (common noise); "
        f"paired percentile bootstrap over scenarios, {pct}.",
        "",
        f"| Metric | `{comparison.a}` | `{comparison.b}` | B - A [{pct} CI] |",
        "|---|---|---|---|",
    ]
    for m in comparison.metrics:
        digits = 3 if m.metric != "return" else 2
        mark = " ✓" if m.better else " ✗" if m.worse else ""
        lines.append(
            f"| {m.label} | {m.a:.{digits}f} | {m.b:.{digits}f} | {m.difference:+.{digits}f} "
            f"[{m.ci[0]:+.{digits}f}, {m.ci[1]:+.{digits}f}]{mark} |"
        )
    lines.append(f"| Solver faults | {comparison.faults_a} | {comparison.faults_b} | "
                 f"{len(comparison.new_faults)} new |")  # fmt: skip
    lines += ["", f"**Verdict:** {comparison.verdict()}"]
    for fault in comparison.new_faults:
        lines.append(f"- new fault at scenario {fault['scenario']}, repetition {fault['repetition']}: "
                     f"{fault['fault']}")  # fmt: skip
    return "\n".join(lines) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("solvers", nargs="*", metavar="SOLVER", help="A B (one store), or SOLVER (--against)")
    parser.add_argument("--db", type=Path, default=DEFAULT_DB, help="the results store (A's with --against)")
    parser.add_argument(
        "--against",
        type=Path,
        default=None,
        metavar="NEW.sqlite",
        help="compare one solver's episodes in this store (B) against --db's (A)",
    )
    parser.add_argument(
        "--scenarios", default=None, help="the scenario set id (needed when a store holds several)"
    )
    parser.add_argument("--format", choices=("md", "json"), default="md", help="output format")
    parser.add_argument("--confidence", type=float, default=0.95, help="CI level, in (0, 1)")


def _open(path: Path) -> Store:
    if not path.exists():
        raise ValueError(f"--db: {path} does not exist")
    return Store(path, readonly=True)


def _scenario_set(rows: Sequence[EpisodeRow], wanted: str | None) -> str:
    sets = sorted({r.key.scenario_set for r in rows})
    if wanted is not None:
        if wanted not in sets:
            raise ValueError(f"--scenarios: {wanted!r} has no episodes of these solvers (stored: {sets})")
        return wanted
    if len(sets) != 1:
        raise ValueError(f"--scenarios: the episodes span several scenario sets {sets}; name one")
    return sets[0]


def _sides(args: argparse.Namespace) -> tuple[list[EpisodeRow], list[EpisodeRow], str, str]:
    if args.against is None:
        if len(args.solvers) != 2:
            raise ValueError("solvers: expected two solver strings A B (or --against NEW.sqlite)")
        a, b = args.solvers
        with _open(args.db) as store:
            rows = store.rows()
        rows_a = [r for r in rows if r.key.solver == a]
        rows_b = [r for r in rows if r.key.solver == b]
        return rows_a, rows_b, a, b
    with _open(args.db) as old, _open(args.against) as new:
        if old.secret != new.secret:
            raise ValueError(
                f"--against: {args.against} has another secret than {args.db}: its episodes have other "
                "noise, so they cannot be paired (create it with `ccsbench secret --set` of the old store's)"
            )
        rows_old, rows_new = old.rows(), new.rows()
    solvers = sorted({r.key.solver for r in rows_old} & {r.key.solver for r in rows_new})
    if len(args.solvers) > 1:
        raise ValueError("solvers: with --against, expected at most one solver string")
    solver = args.solvers[0] if args.solvers else (solvers[0] if len(solvers) == 1 else None)
    if solver is None:
        raise ValueError(f"solvers: both stores hold {solvers}; name the one to compare")
    return ([r for r in rows_old if r.key.solver == solver], [r for r in rows_new if r.key.solver == solver],
            f"{solver} ({args.db.name})", f"{solver} ({args.against.name})")  # fmt: skip


def main(args: argparse.Namespace) -> int:
    if not 0 < args.confidence < 1:
        raise ValueError(f"--confidence: expected a value in (0, 1), got {args.confidence}")
    rows_a, rows_b, a, b = _sides(args)
    chosen = _scenario_set([*rows_a, *rows_b], args.scenarios)
    rows_a = [r for r in rows_a if r.key.scenario_set == chosen]
    rows_b = [r for r in rows_b if r.key.scenario_set == chosen]
    comparison = compare_rows(rows_a, rows_b, a, b, confidence=args.confidence)
    if args.format == "json":
        print(json.dumps(comparison.to_dict(), indent=2, default=str))
    else:
        print(to_markdown(comparison), end="")
    print(comparison.verdict(), file=sys.stderr)
    return 1 if comparison.regression else 0
