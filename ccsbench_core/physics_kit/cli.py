"""``ccsbench check-physics``: the physics kit on the built-in physics, as a table; exit 1 on a failure."""

from __future__ import annotations

import argparse
import sys

__all__ = ["FAMILY_NAMES", "add_arguments", "main"]

#: The built-in family names (``strategies.FAMILIES``), listed here so ``--help`` needs no hypothesis.
FAMILY_NAMES = ("paper", "random", "dyadic")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``ccsbench check-physics``."""
    parser.add_argument(
        "--examples",
        type=int,
        default=100,
        metavar="N",
        help="hypothesis examples per property and family (default 100)",
    )
    parser.add_argument(
        "--family",
        nargs="+",
        action="extend",
        metavar="NAME",
        help=f"surface families to draw from (default: all of {', '.join(FAMILY_NAMES)})",
    )
    parser.add_argument(
        "--property", nargs="+", action="extend", metavar="NAME", help="run only these properties"
    )
    parser.add_argument("--seed", type=int, default=None, help="hypothesis seed, for a reproducible run")


def main(args: argparse.Namespace) -> int:
    """Run the kit; 0 when every property passed, 1 on a failure (or without hypothesis), 2 on bad input."""
    if args.examples < 1:
        raise ValueError(f"--examples: expected an integer >= 1, got {args.examples}")
    try:
        from ccsbench_core.physics_kit.runner import builtin_families, run_physics_checks
    except ImportError as exc:
        print(f"ccsbench check-physics: {exc}", file=sys.stderr)
        return 1
    families = builtin_families(args.family)
    report = run_physics_checks(
        families=families, examples=args.examples, properties=args.property, random_seed=args.seed
    )
    print(report.table())
    for result in report.failures:
        print(f"\nFAILED {result.property} [{result.family}] ({result.kind}):\n{result.message}")
    passed = sum(r.status == "passed" for r in report.results)
    seconds = sum(r.seconds for r in report.results)
    print(
        f"\n{report.implementation}: {passed} of {len(report.results)} passed, "
        f"{len(report.failures)} failed ({seconds:.1f} s)"
    )
    return 0 if report.ok else 1
