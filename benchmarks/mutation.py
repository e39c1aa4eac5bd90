"""Mutation testing of the modules the safety claims rest on, with cosmic-ray (``requirements/mutation.txt``).

    python benchmarks/mutation.py                      # every target module
    python benchmarks/mutation.py --changed main       # the target modules changed since main
    python benchmarks/mutation.py --report S.sqlite    # summarise a finished cosmic-ray session
    python benchmarks/mutation.py MODULE --survivors-of S.sqlite   # rerun only S's survivors
    python benchmarks/mutation.py MODULE --resume      # finish an interrupted session (in --out)

cosmic-ray changes the source one small mutation at a time (an operator, a comparison, a constant) and runs
the module's tests; a mutant the tests do not notice *survives*. Each run works in a copy of the checkout
(its working tree, uncommitted changes included), never in the checkout itself, with the copy first on
``PYTHONPATH``. A mutant inside a type annotation is not run: it is equivalent by construction (with
``from __future__ import annotations`` no annotation is evaluated). The summary counts killed and
surviving mutants, the score killed / (killed + survived), the mutants skipped (outside the target
functions, or in annotations) and lists every survivor with its line. Results and the justification
of every other survivor are in benchmarks/RESULTS.md ("Test power").
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import shlex
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Module -> the tests that hold it, as pytest arguments (fast ones: each mutant runs them once).
TARGETS: dict[str, tuple[str, ...]] = {
    "plugins/ccsbench-chance/ccsbench_chance/risk.py": ("plugins/ccsbench-chance/tests/test_risk.py",),
    "plugins/ccsbench-chance/ccsbench_chance/agent.py": (
        "plugins/ccsbench-chance/tests/test_reward_rule.py",
        "plugins/ccsbench-chance/tests/test_accounting.py",
        "plugins/ccsbench-chance/tests/test_agent.py",
        "-k",
        "accounting or worth or quantile or budget or observe_at_stop or risk or reward or step_check "
        "or value_check",
    ),
    "plugins/ccsbench-constrained/ccsbench_constrained/dual_ascent.py": (
        "plugins/ccsbench-constrained/tests/test_dual_step.py",
        "plugins/ccsbench-constrained/tests/test_cpomcpow.py",
        "-k",
        "dual or lambda or budget or cost",
    ),
    "ccsbench_core/beliefs/importance.py": (
        "tests/test_beliefs_importance_exact.py",
        "tests/test_beliefs_importance.py",
        "tests/test_beliefs_importance_ccs.py",
    ),
    "ccsbench_core/beliefs/particles.py": (
        "tests/test_beliefs_power.py",
        "tests/test_beliefs.py",
        "-k",
        "low_variance or weight or particle_belief or effective_sample_size or power",
    ),
    "ccsbench_core/beliefs/updater.py": (
        "tests/test_beliefs_power.py",
        "tests/test_beliefs.py::test_sir_or_bootstrap_picks_by_model_and_halves_the_decision_budget",
        "tests/test_beliefs_corrections.py::test_posterior_updater_builds_every_kind",
        "tests/test_beliefs_smc.py::test_posterior_updater_names_the_solvers_belief_choices",
    ),
    "ccsbench_core/beliefs/recovery.py": (
        "tests/test_beliefs_power.py",
        "tests/test_beliefs.py",
        "tests/test_beliefs_corrections.py",
        "-k",
        "refill or recover or deplet or power",
    ),
    "ccsbench_core/beliefs/sir.py": (
        "tests/test_beliefs_sir_exact.py",
        "tests/test_beliefs.py",
        "tests/test_beliefs_corrections.py",
        "-k",
        "sir or paper or corrected",
    ),
    # the CCS posterior tests take 10 to 30 s per mutant on a shared 2-core machine: the mutation run
    # holds smc.py with the exact checks on LightDark1D and the CCS tests that need no posterior
    "ccsbench_core/beliefs/smc.py": (
        "tests/test_beliefs_smc_exact.py",
        "tests/test_beliefs_smc.py",
        "-k",
        "exact or closed_form or peaked or known_ratios or acceptance or by_hand or min_alive or lightdark "
        "or next_temperature or invalid or impossible",
    ),
    "ccsbench_core/beliefs/bootstrap.py": (
        "tests/test_beliefs_bootstrap_exact.py",
        "tests/test_beliefs.py",
        "tests/test_beliefs_corrections.py",
        "-k",
        "bootstrap or filters",
    ),
    "ccsbench_core/beliefs/kde.py": ("tests/test_beliefs_kde_exact.py", "tests/test_beliefs.py", "-k", "kde"),
    "ccsbench_core/planning.py": ("tests/test_planning.py",),
}
#: Module -> the functions mutated in it (the module's accounting lines; None: the whole module).
FUNCTIONS: dict[str, tuple[str, ...] | None] = {
    "plugins/ccsbench-chance/ccsbench_chance/agent.py": (
        "observe", "absorb", "_observation_worth", "_inject", "_budget_quantile", "_checked_inject",
        "break_even_risk", "risk_level",
    ),
    "plugins/ccsbench-constrained/ccsbench_constrained/dual_ascent.py": (
        "lambda_clip", "dual_step", "policy_cost", "updated_budget",
    ),
    "ccsbench_core/beliefs/particles.py": (
        "low_variance_resample", "effective_sample_size", "normalised_log_weights", "__post_init__", "_draw",
        "n_unique",
    ),
    "ccsbench_core/beliefs/sir.py": (
        "iterate", "_add_proposal", "_log_proposal_sum", "_update_weights", "_log_mixture", "resample",
        "refit", "_refit_paper", "_refit_current_iteration", "_top_positive",
    ),
    "ccsbench_core/beliefs/smc.py": (
        "ess_of_log_weights", "next_temperature", "_temper", "_accept", "_score", "_increment", "run_from",
    ),
    "ccsbench_core/beliefs/bootstrap.py": (
        "update", "_check_degeneracy", "_hypothesis_ess", "_propagate", "_log_obs_weight", "_recover",
    ),
    "ccsbench_core/beliefs/importance.py": (
        "defensive_importance", "_log_mixture_density", "_mixture_kernel",
    ),
    "ccsbench_core/planning.py": (
        "leak_alarm", "search_budget", "search_cpu_seconds", "update_cpu_cap", "act", "observe",
        "max_depth_from_eps", "root_sampler", "best_root_action", "capacity_estimator", "estimate",
        "leaf_estimator",
    ),
}  # fmt: skip
#: Module -> seconds after which a mutant's test run counts as killed (a mutant can loop forever; 300 s
#: for the others).
TIMEOUTS: dict[str, float] = {"ccsbench_core/beliefs/smc.py": 60.0, "ccsbench_core/beliefs/recovery.py": 60.0}
#: Module -> environment variables of its test command ({copy}: the copy of the checkout). The CCS
#: reference of importance.py's tests (2,000,000 prior draws, about 30 s) is computed once, before the
#: mutants, and kept in the copy: it does not use importance.py, so a mutant cannot change it.
ENVIRONMENT: dict[str, dict[str, str]] = {
    "ccsbench_core/beliefs/importance.py": {
        "CCSBENCH_IMPORTANCE_REFERENCE_CACHE": "{copy}/importance-reference.pickle"
    },
}
#: Plugin source directories put on PYTHONPATH in the copy (so the copy's plugins are imported).
PLUGIN_PATHS = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "plugins").glob("ccsbench-*") if p.is_dir())


def _copy_checkout(destination: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    for name in files:
        source = ROOT / name
        if source.is_file():
            (destination / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, destination / name)


def _config(copy: Path, module: str, tests: tuple[str, ...]) -> str:
    path = os.pathsep.join([str(copy / p) for p in PLUGIN_PATHS] + [str(copy)])
    arguments = " ".join(shlex.quote(t) for t in tests)
    variables = "".join(f"{k}={v.format(copy=copy)} " for k, v in ENVIRONMENT.get(module, {}).items())
    command = (
        f"env {variables}PYTHONPATH={path} {sys.executable} -m pytest -x -q -p no:cacheprovider {arguments}"
    )
    return (
        f'[cosmic-ray]\nmodule-path = "{module}"\ntimeout = {TIMEOUTS.get(module, 300.0)}\n'
        f"excluded-modules = []\n"
        f'test-command = "{command}"\n\n[cosmic-ray.distributor]\nname = "local"\n'
    )


def run(module: str, out: Path, survivors_of: Path | None = None, resume: bool = False) -> Path:
    """Run cosmic-ray over ``module`` in a copy of the checkout; returns the session file (in ``out``).
    ``survivors_of``: an earlier session of the module; only its survivors are run again (after new
    tests, to see which they kill). ``resume``: run only the mutants an interrupted session in ``out``
    left pending."""
    cosmic_ray = Path(sys.executable).with_name("cosmic-ray")
    with tempfile.TemporaryDirectory(prefix="ccsbench-mutation-") as tmp:
        copy = Path(tmp)
        _copy_checkout(copy)
        config = copy / "mutation.toml"
        config.write_text(_config(copy, module, TARGETS[module]))
        if module in ENVIRONMENT:  # the unmutated copy's test run first: it fills the caches
            command = tomllib.loads(config.read_text())["cosmic-ray"]["test-command"]
            subprocess.run(shlex.split(command), cwd=copy, check=True)
        session = out / (Path(module).stem + ("-survivors" if survivors_of is not None else "") + ".sqlite")
        if survivors_of is not None and session.resolve() == survivors_of.resolve():
            raise ValueError(f"--survivors-of: {survivors_of} would be overwritten by this run's session")
        if not (resume and session.exists()):
            session.unlink(missing_ok=True)
            subprocess.run([cosmic_ray, "init", config, session], cwd=copy, check=True)
            skip_outside(session, module, FUNCTIONS.get(module))
            skip_annotations(session, module)
            if survivors_of is not None:
                skip_all_but(session, _survivor_keys(survivors_of))
        subprocess.run([cosmic_ray, "exec", config, session], cwd=copy, check=True)
    return session


def _function_lines(source: str, names: tuple[str, ...]) -> set[int]:
    """The lines of the functions (or methods) named ``names`` in ``source``."""
    lines: set[int] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name in names:
            lines |= set(range(node.lineno, (node.end_lineno or node.lineno) + 1))
    return lines


def skip_outside(session: Path, module: str, functions: tuple[str, ...] | None) -> int:
    """Mark the mutants of ``module`` outside ``functions`` as skipped (None: keep every mutant)."""
    if functions is None:
        return 0
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    keep = _function_lines((ROOT / module).read_text(), functions)
    skipped = 0
    with use_db(str(session)) as db:
        for item in list(db.pending_work_items):
            if all(m.start_pos[0] not in keep for m in item.mutations):
                db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.SKIPPED))
                skipped += 1
    return skipped


def _survivor_keys(session: Path) -> set[tuple[str, str]]:
    """(operator, occurrence) of the surviving mutants of a finished session: cosmic-ray's own address of
    a mutant (the n-th place in the module where the operator applies), which a line added elsewhere (an
    ``__all__``, a docstring) leaves as it is, where the line and column would shift."""
    rows = sqlite3.connect(session).execute(
        "SELECT s.operator_name, s.occurrence FROM mutation_specs s "
        "JOIN work_results r ON r.job_id = s.job_id WHERE upper(r.test_outcome) = 'SURVIVED'"
    )
    return {(op, str(occ)) for op, occ in rows}


def skip_all_but(session: Path, keys: set[tuple[str, str]]) -> None:
    """Mark every pending mutant whose (operator, occurrence) is not in ``keys`` skipped."""
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(session)) as db:
        for item in list(db.pending_work_items):
            mine = {(m.operator_name, str(m.occurrence)) for m in item.mutations}
            if not mine & keys:
                db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.SKIPPED))


def skip_annotations(session: Path, module: str) -> int:
    """Mark the pending mutants of ``module`` that lie inside a type annotation as skipped: they are
    equivalent by construction (``from __future__ import annotations``: no annotation is evaluated), so
    running their tests would only cost time. :func:`summarise` counts them apart."""
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    spans = _annotation_spans((ROOT / module).read_text())
    skipped = 0
    with use_db(str(session)) as db:
        for item in list(db.pending_work_items):
            if all(_in_annotation(spans, *m.start_pos) for m in item.mutations):
                db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.SKIPPED))
                skipped += 1
    return skipped


def _annotation_spans(source: str) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """((line, column), (end line, end column)) of every type annotation in ``source``."""
    spans = []
    for node in ast.walk(ast.parse(source)):
        annotations = []
        if isinstance(node, ast.arg | ast.AnnAssign) and node.annotation is not None:
            annotations.append(node.annotation)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.returns is not None:
            annotations.append(node.returns)
        spans += [
            ((a.lineno, a.col_offset), (a.end_lineno or a.lineno, a.end_col_offset or 0)) for a in annotations
        ]
    return spans


def _in_annotation(spans: list[tuple[tuple[int, int], tuple[int, int]]], line: int, column: int) -> bool:
    return any(start <= (line, column) < end for start, end in spans)


def summarise(session: Path) -> dict[str, object]:
    """Counts, score and survivors of a cosmic-ray session (survivors in annotations listed apart)."""
    db = sqlite3.connect(session)
    rows = db.execute(
        "SELECT s.module_path, s.operator_name, s.start_pos_row, s.start_pos_col, r.test_outcome, r.diff "
        "FROM mutation_specs s JOIN work_results r ON r.job_id = s.job_id "
        "WHERE upper(r.worker_outcome) != 'SKIPPED'"
    ).fetchall()
    total = db.execute("SELECT count(*) FROM mutation_specs").fetchone()[0]
    skipped = db.execute(
        "SELECT count(*) FROM work_results WHERE upper(worker_outcome) = 'SKIPPED'"
    ).fetchone()[0]
    annotations: dict[str, list[tuple[tuple[int, int], tuple[int, int]]]] = {}
    not_run = db.execute(
        "SELECT s.module_path, s.start_pos_row, s.start_pos_col FROM mutation_specs s "
        "JOIN work_results r ON r.job_id = s.job_id WHERE upper(r.worker_outcome) = 'SKIPPED'"
    ).fetchall()
    for module in {m for m, _, _ in not_run}:
        annotations[module] = _annotation_spans((ROOT / module).read_text())
    skipped_annotations = sum(_in_annotation(annotations[m], line, col) for m, line, col in not_run)
    counts = {"killed": 0, "survived": 0, "incompetent": 0, "equivalent (annotation)": 0}
    survivors = []
    for module, operator, line, column, outcome, diff in rows:
        if module not in annotations:
            annotations[module] = _annotation_spans((ROOT / module).read_text())
        outcome = outcome.lower()
        if outcome == "survived" and _in_annotation(annotations[module], line, column):
            counts["equivalent (annotation)"] += 1
        elif outcome == "survived":
            counts["survived"] += 1
            changed = [
                d[1:].strip() for d in diff.splitlines() if d.startswith("+") and not d.startswith("+++")
            ]
            survivors.append({"line": line, "operator": operator.split("/")[-1], "mutant": changed[:1]})
        elif outcome == "killed":
            counts["killed"] += 1
        else:
            counts["incompetent"] += 1
    decided = counts["killed"] + counts["survived"]
    return {
        "module": rows[0][0] if rows else str(session),
        "mutants": total,
        "skipped": skipped,  # outside the target functions, in an annotation, or (--survivors-of) no survivor
        "skipped in annotations": skipped_annotations,  # equivalent by construction, not run
        "run": len(rows),
        **counts,
        "score": counts["killed"] / decided if decided else float("nan"),
        "survivors": sorted(survivors, key=lambda s: s["line"]),
    }


def changed_targets(ref: str) -> list[str]:
    names = subprocess.run(
        ["git", "diff", "--name-only", ref], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    return [m for m in TARGETS if m in names]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("modules", nargs="*", help=f"target modules (default: all of {', '.join(TARGETS)})")
    parser.add_argument("--changed", metavar="REF", help="only the target modules changed since REF")
    parser.add_argument("--report", type=Path, metavar="SESSION", help="summarise a finished session")
    parser.add_argument(
        "--survivors-of", type=Path, metavar="SESSION", help="run only the survivors of this earlier session"
    )
    parser.add_argument("--resume", action="store_true", help="finish the interrupted sessions in --out")
    parser.add_argument("--out", type=Path, default=Path("mutation-sessions"), help="where sessions go")
    args = parser.parse_args(argv)
    if args.report is not None:
        print(json.dumps(summarise(args.report), indent=2))
        return 0
    modules = changed_targets(args.changed) if args.changed else (args.modules or list(TARGETS))
    unknown = [m for m in modules if m not in TARGETS]
    if unknown:
        parser.error(f"modules: not a target: {', '.join(unknown)} (targets: {', '.join(TARGETS)})")
    args.out.mkdir(parents=True, exist_ok=True)
    for module in modules:
        print(
            json.dumps(summarise(run(module, args.out.resolve(), args.survivors_of, args.resume)), indent=2)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
