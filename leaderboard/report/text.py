"""Text renderings of a Ranking: terminal table (rich), Markdown, JSON and CSV.

Number formats follow the paper's Table 1 (two decimals, mean ± sample std); a value that cannot be
computed (no completed episode, a single episode's std, a CI from fewer than two scenarios) shows as "—"
in the human formats, ``null`` in JSON and an empty cell in CSV.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Mapping

from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

from leaderboard.ranking import Ranking, SolverStats

__all__ = ["format_table", "print_table", "rich_table", "to_csv", "to_json", "to_markdown"]

DASH = "—"
#: Marks a solver with episodes that a fault of its own ended.
FLAG = "⚠"
#: Marks a solver whose constraint violation is significantly above the budget (constrained variants).
OVER_BUDGET = "✗"


# ---------------------------------------------------------------------------------------------------------
# number formats shared by every human-readable format


def num(value: float, digits: int = 2) -> str:
    """``value`` with ``digits`` decimals, or a dash when it is not finite."""
    return f"{value:.{digits}f}" if math.isfinite(value) else DASH


def pm(mean: float, std: float, digits: int = 2, sep: str = " ± ") -> str:
    """ "mean ± std" as in the paper's Table 1 (the std part left out when it is undefined)."""
    if not math.isfinite(mean):
        return DASH
    return f"{mean:.{digits}f}{sep}{std:.{digits}f}" if math.isfinite(std) else f"{mean:.{digits}f}"


def interval(bounds: tuple[float, float], digits: int = 2) -> str:
    """ "[low, high]" or a dash."""
    low, high = bounds
    if not (math.isfinite(low) and math.isfinite(high)):
        return DASH
    return f"[{low:.{digits}f}, {high:.{digits}f}]"


def seconds(value: float) -> str:
    """A duration with a unit that keeps 3 significant figures readable (µs, ms or s)."""
    if not math.isfinite(value):
        return DASH
    for scale, unit in ((1.0, "s"), (1e-3, "ms"), (1e-6, "µs")):
        if value >= scale:
            return f"{value / scale:.3g} {unit}"
    return f"{value / 1e-6:.3g} µs"


def faults(counts: Mapping[str, int]) -> str:
    """ "2 deadline, 1 crash" or "0"."""
    if not counts:
        return "0"
    return ", ".join(f"{n} {kind}" for kind, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def faults_cell(entry: SolverStats) -> str:
    """The solver's faults by kind, then its planner errors when it reported any: "0", "1 crash" or
    "0; planner errors in 10 episodes (10 decisions)"."""
    cell = faults(entry.faults)
    if entry.planner_error_episodes:
        cell += (
            f"; planner errors in {entry.planner_error_episodes} episode"
            f"{'s' if entry.planner_error_episodes != 1 else ''} ({entry.planner_error_decisions} "
            f"decision{'s' if entry.planner_error_decisions != 1 else ''})"
        )
    return cell


def diff_to_above(entry: SolverStats) -> str:
    diff = entry.diff_to_above
    if diff is None or not math.isfinite(diff.mean):
        return DASH
    return f"{num(diff.mean)} {interval((diff.ci_low, diff.ci_high))}"


def level(ranking: Ranking) -> str:
    """The confidence level as a percentage label, e.g. "95%"."""
    return f"{ranking.confidence * 100:g}%"


def summary_lines(ranking: Ranking) -> list[str]:
    """Provenance of the ranking in short sentences (shared by the Markdown and HTML reports)."""
    lines = [
        f"Scenario set `{ranking.scenario_set}` (content hash `{ranking.scenario_set_hash[:12]}`), "
        f"POMDP config hash `{ranking.config_hash[:12]}`: {ranking.n_rows} episodes over "
        f"{ranking.n_scenarios} scenarios, latest finished {ranking.latest_finished_at}.",
        "Return: undiscounted sum of rewards (as the paper's Table 1), mean over scenarios of the "
        f"per-scenario mean ± sample std over episodes; {level(ranking)} CI: paired percentile bootstrap "
        f"over scenarios (B = {ranking.n_bootstrap}, seed {ranking.bootstrap_seed}).",
        f"Leak fraction with its {level(ranking)} Wilson interval. Every episode counts: one that a fault of "
        "the solver ended scores what was played up to the fault (as if the agent had stopped there"
        + (f", minus a fault penalty of {ranking.fault_penalty:g}" if ranking.fault_penalty else "")
        + f"), and the solver is marked {FLAG}; an infrastructure fault is counted apart and left out of "
        "every statistic. Paired comparisons use the scenarios where both solvers have a scored episode. "
        f"A solver that reports a decision as a fallback on an error of its own planner (`planner_error`) "
        f"is marked {FLAG} too, with its planner errors counted beside its faults.",
        "`=` marks a tie: the paired CI of the difference in mean return to the solver above contains 0 "
        "(ties chain down the table).",
        "Decision time: wall clock of act(); CPU per decision: measured by the environment over the agent's "
        "whole process tree, its observe() before the decision included.",
    ]
    if ranking.constrained:
        lines.append(
            f"Constraint: {ranking.constraint_description}. Cost: the mean discounted cost "
            "(sum over steps of gamma^t c_t) ± its standard error; over budget: episodes whose cost "
            "exceeds the budget (chance constraint: that failed), with the "
            f"{level(ranking)} Wilson interval. Solvers whose violation is significantly above the "
            "budget (Wilson interval above it; cost mean above it by more than z standard errors) are "
            f"ranked after the others and marked {OVER_BUDGET}."
        )
    if ranking.public_set is True:
        lines.append(
            "A public scenario set: its realizations are published, so a solver could have memorized them; "
            "final numbers belong on a private file or a secret draw (`--scenarios prior:N`)."
        )
    elif ranking.public_set is False:
        lines.append("A private scenario set: no agent could read its realizations.")
    lines.extend(ranking.notes)
    if ranking.secret_status:
        lines.append(f"Seed secret of the results store: {ranking.secret_status}.")
    for isolation, episodes in getattr(ranking, "isolation", ()):
        lines.append(f"Agent isolation ({episodes} episode(s)): {isolation}.")
    if math.isfinite(ranking.omniscient_bound):
        lines.append(
            f"Omniscient bound: {ranking.omniscient_bound:.2f} per episode, the return of the reference "
            "policy that is given the true realization (drill at the best location, fill to the true "
            "capacity with the available rates, never observe; not a solver). `Of bound`: the return as a "
            "fraction of it."
        )
    return lines


def solver_label(entry: SolverStats) -> str:
    """The solver string, marked when a fault of the solver ended one of its episodes or it reported a
    planner error (and when it is over the budget of a constrained variant)."""
    marks = ([FLAG] if entry.flagged else []) + ([OVER_BUDGET] if entry.over_budget else [])
    return " ".join([entry.solver, *marks])


def cost_cell(entry: SolverStats) -> str:
    """Mean discounted cost ± its standard error (constrained variants)."""
    c = entry.constraint
    if c is None:
        return DASH
    return f"{c.cost_mean:.2e} ± {c.cost_se:.1e}" if math.isfinite(c.cost_se) else f"{c.cost_mean:.2e}"


def over_budget_cell(entry: SolverStats) -> str:
    """k/n episodes over the budget with the Wilson interval (constrained variants)."""
    c = entry.constraint
    return DASH if c is None else f"{c.exceeded}/{c.episodes} {interval(c.exceeded_ci)}"


#: The constraint columns of the tables of a constrained variant.
CONSTRAINT_TABLE_COLUMNS = (("Cost", cost_cell), ("Over budget [{pct}]", over_budget_cell))


# ---------------------------------------------------------------------------------------------------------
# terminal


#: Width (characters) below which the terminal table drops its secondary columns.
COMPACT_BELOW = 150

_Column = tuple[str, Callable[[SolverStats], str]]  # header ("{pct}": the confidence level), cell

_WIDE: tuple[_Column, ...] = (
    ("Rank", lambda e: e.rank_label),
    ("Solver", solver_label),
    ("Return", lambda e: pm(e.return_mean, e.return_std)),
    ("{pct} CI", lambda e: interval(e.return_ci)),
    ("Disc. return", lambda e: pm(e.discounted_return_mean, e.discounted_return_std)),
    ("Obs.", lambda e: pm(e.observations_mean, e.observations_std, 1)),
    ("Leak", lambda e: num(e.leak_fraction)),
    ("Leak {pct}", lambda e: interval(e.leak_ci)),
    ("Trap eff.", lambda e: pm(e.trap_efficiency_mean, e.trap_efficiency_std)),
    ("Decision", lambda e: seconds(e.mean_decision_seconds)),
    ("CPU/decision", lambda e: seconds(e.mean_decision_cpu_seconds)),
    ("Episodes", lambda e: f"{e.completed}/{e.episodes}"),
    ("Faults", faults_cell),
)

# narrow terminals: the paper's Table 1 columns, the CI under the mean, "±" without spaces
_COMPACT: tuple[_Column, ...] = (
    ("Rank", lambda e: e.rank_label),
    ("Solver", solver_label),
    ("Return\n[{pct} CI]", lambda e: f"{pm(e.return_mean, e.return_std, 1)}\n{interval(e.return_ci, 1)}"),
    ("Obs.", lambda e: pm(e.observations_mean, e.observations_std, 1, "±")),
    ("Leak\n[{pct}]", lambda e: f"{num(e.leak_fraction)}\n{interval(e.leak_ci)}"),
    ("Trap eff.", lambda e: pm(e.trap_efficiency_mean, e.trap_efficiency_std, 2, "±")),
    ("Faults", faults_cell),
)


def rich_table(ranking: Ranking, compact: bool = False) -> Table:
    """The leaderboard as a rich Table (one row per solver, in rank order).

    ``compact`` (for terminals narrower than :data:`COMPACT_BELOW`) keeps the paper's Table 1 columns
    with the CIs under the values, plus rank and faults. Cells are plain text: solver strings such as
    ``pomcpow[tree_queries=100]`` are never read as rich markup.
    """
    pct = level(ranking)
    table = Table(
        title=f"ccsbench leaderboard · {ranking.scenario_set} · {ranking.n_scenarios} scenarios",
        caption=f"{pct} CIs: paired bootstrap over scenarios (return), Wilson (leaks); = marks a tie"
        + (f"; {OVER_BUDGET}: over budget, ranked after the others" if ranking.constrained else ""),
        box=box.SIMPLE_HEAD if compact else box.HEAVY_HEAD,
        padding=(0, 0) if compact else (0, 1),  # the box's blank separator is the one space between columns
        show_edge=not compact,
    )
    columns = _COMPACT if compact else _WIDE
    if ranking.constrained:
        columns = (*columns[:-1], *CONSTRAINT_TABLE_COLUMNS, columns[-1])
    # the solver column is as wide as the longest solver string (up to 24), so names fold only when long
    solver_width = min(24, max([14, *(len(solver_label(e)) for e in ranking.entries)]))
    for header, _ in columns:
        left = header in ("Solver", "Faults")
        # numbers never wrap at their inner spaces; the solver string and the fault list fold instead
        table.add_column(
            Text(header.format(pct=pct)),
            justify="left" if left else "right",
            overflow="fold",
            no_wrap=not left,
            min_width={"Solver": solver_width, "Faults": 7}.get(header),
        )
    for e in ranking.entries:
        table.add_row(*(Text(cell(e)) for _, cell in columns), style="red" if e.scored == 0 else None)
    return table


def _excluded_note(ranking: Ranking) -> str | None:
    if not ranking.excluded:
        return None
    rows = sum(x.rows for x in ranking.excluded)
    return f"{rows} stored episode(s) in {len(ranking.excluded)} incompatible group(s) not ranked"


def print_table(ranking: Ranking, console: Console | None = None) -> None:
    """Print the rich table (and a note on excluded rows) to ``console`` (default: stdout)."""
    console = console or Console()
    console.print(rich_table(ranking, compact=console.width < COMPACT_BELOW))
    note = _excluded_note(ranking)
    if note:
        console.print(f"[yellow]{note}:[/yellow]")
        for x in ranking.excluded:
            console.print(f"  {x.rows} row(s): {x.reason}", markup=False, highlight=False)


def format_table(ranking: Ranking, width: int = 160) -> str:
    """The terminal table as plain text (no colour codes), ``width`` characters wide."""
    buffer = io.StringIO()
    print_table(ranking, Console(file=buffer, width=width, color_system=None, force_terminal=False))
    return buffer.getvalue()


# ---------------------------------------------------------------------------------------------------------
# Markdown


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|")


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
    return lines


def _md_ranking(ranking: Ranking) -> list[str]:
    pct = level(ranking)
    header = [
        "Rank",
        "Method",
        "Return",
        f"Return {pct} CI",
        "Of bound",
        f"Δ to above [{pct} CI]",
        "Discounted return",
        "Observations",
        "Leak fraction",
        f"Leak {pct} CI",
        "Trap efficiency",
        "Decision time",
        "CPU per decision",
        "Episodes",
        "Faults",
    ]
    rows = [
        [
            e.rank_label,
            f"`{e.solver}`"
            + (f" {FLAG}" if e.flagged else "")
            + (f" {OVER_BUDGET}" if e.over_budget else ""),
            pm(e.return_mean, e.return_std),
            interval(e.return_ci),
            num(e.return_fraction_of_bound),
            diff_to_above(e),
            pm(e.discounted_return_mean, e.discounted_return_std),
            pm(e.observations_mean, e.observations_std),
            num(e.leak_fraction),
            interval(e.leak_ci),
            pm(e.trap_efficiency_mean, e.trap_efficiency_std),
            seconds(e.mean_decision_seconds),
            seconds(e.mean_decision_cpu_seconds),
            f"{e.completed}/{e.episodes}",
            faults_cell(e),
        ]
        + ([cost_cell(e), over_budget_cell(e)] if ranking.constrained else [])
        for e in ranking.entries
    ]
    if ranking.constrained:
        header += ["Discounted cost", f"Over budget [{pct} CI]"]
    return _md_table(header, rows)


def improvement_cells(ranking: Ranking) -> list[list[str]]:
    """Cells "p [low, high]" of the probability-of-improvement matrix (row solver beats column solver)."""
    imp = ranking.improvement
    n = len(imp.solvers)
    return [
        [
            DASH
            if i == j or not math.isfinite(imp.probability[i][j])
            else f"{imp.probability[i][j]:.2f} {interval((imp.ci_low[i][j], imp.ci_high[i][j]))}"
            for j in range(n)
        ]
        for i in range(n)
    ]


def to_markdown(ranking: Ranking) -> str:
    """The leaderboard as Markdown: Table 1 plus CI columns, the improvement matrix and exclusions."""
    lines = [f"# ccsbench leaderboard: {ranking.scenario_set}", ""]
    lines += [*(f"- {line}" for line in summary_lines(ranking)), "", *_md_ranking(ranking), ""]
    if len(ranking.entries) > 1:
        lines += [
            f"## Probability of improvement P(row > column) [{level(ranking)} CI]",
            "",
            "Fraction of common scenarios where the row solver's per-scenario return beats the column "
            "solver's (ties count ½).",
            "",
        ]
        names = [f"`{s}`" for s in ranking.improvement.solvers]
        cells = improvement_cells(ranking)
        lines += _md_table(["P(row > column)", *names], [[n, *c] for n, c in zip(names, cells, strict=True)])
        lines.append("")
    lines += ["## Excluded rows", ""]
    if ranking.excluded:
        lines += [
            f"- {x.rows} episode(s) of {x.solvers} solver(s), scenario set `{x.scenario_set}` "
            f"(hash `{x.scenario_set_hash[:12]}`, config `{x.config_hash[:12]}`): {x.reason}"
            for x in ranking.excluded
        ]
    else:
        lines.append("None: every stored row of this scenario set is compatible.")
    entries = sorted(ranking.entries, key=_by_name)
    versions = ", ".join(f"`{e.solver}` {'/'.join(e.versions)}" for e in entries)
    lines += ["", f"Solver versions of the rows: {versions}."]
    if ranking.secret_status.startswith("published"):
        lines += [
            "",
            "## Reproduce this table",
            "",
            f"Its store was created with the published secret of `{ranking.scenario_set}`, as every new "
            f"default store of `{ranking.scenario_set}` is: in a new directory, `ccsbench leaderboard "
            f"--scenarios {ranking.scenario_set} --check {ranking.scenario_set}.md` (this file) plays these "
            "very episodes (actions, observations, rewards and every metric but the timings) and compares "
            "its table with this one.",
        ]
    return "\n".join(lines) + "\n"


def _by_name(entry: SolverStats) -> str:
    return entry.solver


# ---------------------------------------------------------------------------------------------------------
# machine-readable


def to_json(ranking: Ranking) -> str:
    """The whole ranking as strict JSON (NaN as null), keys of :data:`leaderboard.ranking.COLUMNS`."""
    return json.dumps(ranking.to_dict(), indent=2, allow_nan=False, ensure_ascii=False) + "\n"


def _csv_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def to_csv(ranking: Ranking) -> str:
    """One row per solver in rank order with the columns :data:`leaderboard.ranking.COLUMNS` (and
    :data:`~leaderboard.ranking.CONSTRAINT_COLUMNS` on a constrained variant).

    Booleans are ``true``/``false``; a value that cannot be computed is an empty cell; floats keep full
    precision (shortest round-trip form).
    """
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(ranking.columns)
    for entry in ranking.entries:
        row = entry.to_row()
        writer.writerow([_csv_value(row[c]) for c in ranking.columns])
    return buffer.getvalue()
