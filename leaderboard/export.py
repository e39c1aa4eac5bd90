"""Results as tables: one row per stored episode (and optionally one per step), for pandas and friends.

``ccsbench export --db STORE --format csv|parquet [--scenarios SET] [--steps FILE]`` writes the tables;
:func:`load_episodes` and :func:`load_steps` return them as ``pandas.DataFrame`` (pandas and pyarrow are
the optional extra ``ccsbench[data]``; CSV export needs neither).

**Episode table** (:func:`episode_records`), one row per stored episode, columns in this order:

* the stored key: ``solver`` (the solver string with its overrides), ``scenario_set``,
  ``scenario_set_hash``, ``config_hash``, ``scenario_index``, ``repetition``;
* provenance: ``solver_name``, ``solver_version``, ``distribution``, ``ccsbench_version``;
* ``param_<name>``: every resolved solver parameter; ``budget_<name>``: the planning budget;
* ``realization_<name>``: the scenario's realization (lobe, center, elev, porosity, seed);
* ``seed_environment``, ``seed_agent``: the episode's seeds (hex). The store's secret, from which they are
  derived, is never exported;
* every metric of the episode (``return``, ``discounted_return``, ``leaked``, ``trap_efficiency``, ...,
  and the decision times), the fault (``fault``, ``fault_detail``; empty for a completed episode);
* ``completed``: played to its end without a fault; ``scored``: counts in the leaderboard's statistics
  (completed, or ended by a fault of the solver: ``leaderboard.records.EpisodeRow.scored``). An
  infrastructure fault (``worker-lost``, ``environment-error``) is a placeholder that is never scored and
  has no metrics;
* ``started_at``, ``finished_at``, ``wall_seconds``.

The leaderboard ranks one compatible group (scenario set, ``scenario_set_hash``, ``config_hash``) and
averages each solver's return per scenario first: over the scored rows of that group,
``frame.groupby(["solver", "scenario_index"])["return"].mean().groupby("solver").mean()`` is the
leaderboard's ``return_mean`` (the plain mean when every scenario has the same number of repetitions).

**Step table** (:func:`step_records`), one row per played step t: the episode key, ``step`` = t, the
action and the observation (``action_type``, ``action_<field>``; ``observation_type``,
``observation_<field>``; list fields as JSON text), ``reward`` r_t, ``act_wall_seconds``,
``act_cpu_seconds`` (the decision's CPU measured from outside the agent), ``observe_wall_seconds``,
``state_<name>``: the state record after the step (for CCS: injected, trapped, exited), and ``agent_info``
(JSON text).

Both tables hold the realizations of the exported scenario set: exporting a secret draw
(``prior:N``) publishes its realizations, like ``ccsbench draw``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from leaderboard.records import EpisodeRow
from leaderboard.store import DEFAULT_DB, Store

if TYPE_CHECKING:  # pandas is the optional 'data' extra
    import pandas

__all__ = [
    "EXPORT_FORMATS",
    "KEY_COLUMNS",
    "episode_records",
    "load_episodes",
    "load_steps",
    "step_records",
    "write_table",
]

#: Formats of ``ccsbench export`` and :func:`write_table`.
EXPORT_FORMATS = ("csv", "parquet")
#: The columns that identify an episode (the store's unique key); the step table repeats them.
KEY_COLUMNS = ("solver", "scenario_set", "scenario_set_hash", "config_hash", "scenario_index", "repetition")
#: Metrics first in this order (the paper's Table 1, then the rest); any other metric follows, sorted.
_METRIC_ORDER = (
    "return",
    "discounted_return",
    "leaked",
    "trap_efficiency",
    "observations",
    "observe_actions",
    "trapped",
    "exited",
    "steps",
    "mean_decision_seconds",
    "max_decision_seconds",
    "mean_decision_cpu_seconds",
)
_DATA_EXTRA = "pip install 'ccsbench[data]'"


# ---------------------------------------------------------------------------------------------------------
# records


def _prefixed(prefix: str, values: dict[str, Any]) -> dict[str, Any]:
    return {f"{prefix}_{name}": _scalar(value) for name, value in sorted(values.items())}


def _scalar(value: Any) -> Any:
    """A table cell: numbers, strings, booleans and None as they are, anything else as JSON text."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return json.dumps(value, sort_keys=True)


def _metric_names(rows: Sequence[EpisodeRow]) -> list[str]:
    present = {name for row in rows for name in row.metrics}
    return [m for m in _METRIC_ORDER if m in present] + sorted(present - set(_METRIC_ORDER))


def episode_records(rows: Iterable[EpisodeRow]) -> list[dict[str, Any]]:
    """One dict per episode with the columns of the module docstring (the same keys in every dict; a
    value a row does not have, such as another solver's parameter, is None)."""
    rows = list(rows)
    metrics = _metric_names(rows)
    records = []
    for row in rows:
        record = row.identity() | {
            "solver_name": row.solver_name,
            "solver_version": row.solver_version,
            "distribution": row.distribution,
            "ccsbench_version": row.ccsbench_version,
        }
        record |= _prefixed("param", row.parameters) | _prefixed("budget", row.budget)
        record |= _prefixed("realization", row.scenario)
        record |= {"seed_environment": row.seed.get("environment"), "seed_agent": row.seed.get("agent")}
        record |= {name: _scalar(row.metrics.get(name)) for name in metrics}
        record |= {
            "fault": row.fault,
            "fault_detail": row.fault_detail,
            "completed": row.ok,
            "scored": row.scored,
            "started_at": row.started_at,
            "finished_at": row.finished_at,
            "wall_seconds": row.wall_seconds,
        }
        records.append(record)
    return _uniform(records, ("param_", "budget_", "realization_", "seed_"), before="return")


def _flat(prefix: str, value: Any) -> dict[str, Any]:
    """An action or observation in its JSON form as ``<prefix>_type`` and ``<prefix>_<field>`` cells."""
    if not isinstance(value, dict):
        return {prefix: _scalar(value)}
    return {f"{prefix}_{name}": _scalar(field) for name, field in value.items()}


def _at(values: Sequence[Any], index: int) -> Any:
    return values[index] if index < len(values) else None


def step_records(rows: Iterable[EpisodeRow]) -> list[dict[str, Any]]:
    """One dict per played step of every episode (columns: the module docstring)."""
    records = []
    for row in rows:
        trajectory = row.trajectory
        actions = trajectory.get("actions", [])
        states = trajectory.get("state_records", [])
        for t, action in enumerate(actions):
            record = row.identity() | {"step": t}
            record |= _flat("action", action) | _flat(
                "observation", _at(trajectory.get("observations", []), t)
            )
            record["reward"] = _at(trajectory.get("rewards", []), t)
            for timing in ("act_wall_seconds", "act_cpu_seconds", "observe_wall_seconds"):
                record[timing] = _at(trajectory.get(timing, []), t)
            after = _at(states, t + 1)
            record |= _prefixed("state", after) if isinstance(after, dict) else {}
            record["agent_info"] = json.dumps(_at(trajectory.get("agent_info", []), t), sort_keys=True)
            records.append(record)
    return _uniform(records, ("action_", "observation_"), before="reward")


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int | float):
        return "number"
    return "str"


def _uniform(records: list[dict[str, Any]], groups: Sequence[str], before: str) -> list[dict[str, Any]]:
    """Every record with every column (None where missing), and each column of one kind: a column mixing
    kinds (say a parameter that is a number for one solver, a string for another) becomes text, so that
    typed formats (Parquet) can store it. Columns keep their first-seen order, except that the columns of
    each prefix in ``groups`` are kept together, in that order, ahead of the column ``before``."""
    seen = list(dict.fromkeys(name for record in records for name in record))
    grouped = [name for prefix in groups for name in seen if name.startswith(prefix)]
    rest = [name for name in seen if name not in grouped]
    at = rest.index(before) if before in rest else len(rest)
    columns = rest[:at] + grouped + rest[at:]
    mixed = {
        name for name in columns if len({_kind(r[name]) for r in records if r.get(name) is not None}) > 1
    }
    out = []
    for record in records:
        full = {name: record.get(name) for name in columns}
        for name in mixed:
            if full[name] is not None and not isinstance(full[name], str):
                full[name] = json.dumps(full[name])
        out.append(full)
    return out


# ---------------------------------------------------------------------------------------------------------
# reading a store


def _stored_rows(db: str | Path, scenario_set: str | None) -> list[EpisodeRow]:
    """The stored rows (of ``scenario_set`` if given), read without writing anything to the store."""
    if not Path(db).exists():
        raise ValueError(f"--db: {db} does not exist")
    with Store(db, readonly=True) as store:
        rows = store.rows(scenario_set)
        if not rows:
            stored = sorted({r.key.scenario_set for r in store.rows()})
            which = f" of scenario set {scenario_set!r}" if scenario_set else ""
            raise ValueError(f"--scenarios: no stored episodes{which} in {db}; stored sets: {stored}")
    return rows


def _frame(records: list[dict[str, Any]]) -> pandas.DataFrame:
    try:
        import pandas
    except ImportError as error:
        raise ImportError(f"load_episodes needs pandas: {_DATA_EXTRA}", name="pandas") from error
    return pandas.DataFrame.from_records(records)


def load_episodes(db: str | Path = DEFAULT_DB, scenario_set: str | None = None) -> pandas.DataFrame:
    """The episode table of the results store ``db`` (of one scenario set id if given) as a DataFrame.

    Columns: the module docstring. Filter ``frame[frame.scored]`` for the rows the leaderboard scores.
    """
    return _frame(episode_records(_stored_rows(db, scenario_set)))


def load_steps(db: str | Path = DEFAULT_DB, scenario_set: str | None = None) -> pandas.DataFrame:
    """The step table (one row per played step) of the results store ``db`` as a DataFrame; join it to
    :func:`load_episodes` on :data:`KEY_COLUMNS`."""
    return _frame(step_records(_stored_rows(db, scenario_set)))


# ---------------------------------------------------------------------------------------------------------
# writing files


def write_table(records: Sequence[dict[str, Any]], path: str | Path, fmt: str) -> Path:
    """Write ``records`` (dicts with the same keys) as CSV or Parquet; written to a temporary name first
    and renamed, so a reader never sees half a file. Parquet needs pyarrow (``ccsbench[data]``)."""
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"fmt: expected one of {list(EXPORT_FORMATS)}, got {fmt!r}")
    path = Path(path)
    partial = path.with_name(f".{path.name}.partial")
    if fmt == "csv":
        _write_csv(records, partial)
    else:
        _write_parquet(records, partial)
    partial.replace(path)
    return path


def _write_csv(records: Sequence[dict[str, Any]], path: Path) -> None:
    columns = list(records[0]) if records else []
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(records)


def _write_parquet(records: Sequence[dict[str, Any]], path: Path) -> None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ValueError(f"--format parquet needs pyarrow: {_DATA_EXTRA}") from None
    pq.write_table(pa.Table.from_pylist(list(records)), path)


# ---------------------------------------------------------------------------------------------------------
# ccsbench export


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db", type=Path, default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})"
    )
    parser.add_argument(
        "--format",
        choices=EXPORT_FORMATS,
        default=None,
        help="file format (default: from the suffix of --out, else csv); parquet needs ccsbench[data]",
    )
    parser.add_argument(
        "--scenarios", default=None, metavar="SET", help="only the episodes of this scenario set id"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="the episode table, one row per episode (default ccsbench-episodes.csv or .parquet)",
    )
    parser.add_argument(
        "--steps",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the step table (one row per step of every episode) to FILE, in the same format",
    )


def _format(args: argparse.Namespace) -> str:
    """--format, or the one --out's suffix names; a contradiction is bad input."""
    suffixes = {f".{fmt}": fmt for fmt in EXPORT_FORMATS}
    named = {suffixes.get(p.suffix) for p in (args.out, args.steps) if p is not None} - {None}
    fmt = args.format or (named.pop() if len(named) == 1 else "csv")
    for option, path in (("--out", args.out), ("--steps", args.steps)):
        if path is not None and path.suffix != f".{fmt}":
            raise ValueError(f"{option}: expected a file name ending in .{fmt} (--format {fmt}), got {path}")
    return fmt


def main(args: argparse.Namespace) -> int:
    """``ccsbench export``."""
    fmt = _format(args)
    out = args.out or Path(f"ccsbench-episodes.{fmt}")
    for option, path in (("--out", out), ("--steps", args.steps)):
        if path is not None and not path.resolve().parent.is_dir():
            raise ValueError(f"{option}: the directory {path.resolve().parent} does not exist")
    rows = _stored_rows(args.db, args.scenarios)
    written = [write_table(episode_records(rows), out, fmt)]
    if args.steps is not None:
        written.append(write_table(step_records(rows), args.steps, fmt))
    sets = sorted({r.key.scenario_set for r in rows})
    print(
        f"wrote {len(rows)} episode(s) of {', '.join(sets)} to {', '.join(map(str, written))}",
        file=sys.stderr,
    )
    return 0
