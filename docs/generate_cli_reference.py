"""Write docs/cli.md, the CLI reference, from the ``ccsbench`` parser itself.

    python docs/generate_cli_reference.py          # rewrite docs/cli.md
    python docs/generate_cli_reference.py --check  # exit 1 if docs/cli.md differs from the CLI

Every subcommand of ``leaderboard.cli`` is configured exactly as ``ccsbench <command> --help`` does it
and its help text is copied verbatim (at a fixed width of 100 columns). ``tests/ecosystem/test_docs.py``
runs the check, so the committed reference cannot drift from the command line.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parent / "cli.md"
WIDTH = 100


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    for action in parser._actions:  # argparse keeps subparsers as an action; there is no public accessor
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[name]
    raise ValueError(f"name: no subcommand {name!r}")


def _help(parser: argparse.ArgumentParser) -> str:
    previous = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(WIDTH + 2)  # argparse wraps at COLUMNS - 2
    try:
        return parser.format_help().rstrip() + "\n"
    finally:
        if previous is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = previous


def python_version() -> str:
    """major.minor of this interpreter: argparse's layout differs slightly between versions."""
    return f"{sys.version_info.major}.{sys.version_info.minor}"


def reference() -> str:
    """The Markdown text of docs/cli.md."""
    from leaderboard.cli import build_parser, subcommands

    parts = [
        "# CLI reference\n",
        "Generated from the `ccsbench` command line itself by `python docs/generate_cli_reference.py` "
        f"(argparse of Python {python_version()}); `tests/ecosystem/test_docs.py` fails when this file and "
        "the CLI disagree. Each section is the output of `ccsbench <command> --help`.\n",
        "Commands:\n",
        "".join(
            f"* [`ccsbench {name}`](#ccsbench-{name}): {sub.help}\n" for name, sub in subcommands().items()
        ),
        "## ccsbench\n",
        f"```text\n{_help(build_parser())}```\n",
    ]
    for name in subcommands():
        parser = _subparser(build_parser(selected=name), name)
        parts += [f"## ccsbench {name}\n", f"```text\n{_help(parser)}```\n"]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Write or check docs/cli.md.")
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/cli.md is out of date")
    args = parser.parse_args(argv)
    text = reference()
    if args.check:
        current = DOC.read_text(encoding="utf-8") if DOC.exists() else ""
        if current != text:
            print(f"{DOC} is out of date: run python docs/generate_cli_reference.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(text, encoding="utf-8")
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
