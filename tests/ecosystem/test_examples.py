"""The examples run and report what they claim."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("gymnasium", reason="the gym extra (gymnasium) is not installed")

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_random_agent_prints_the_table1_metrics(capsys):
    from ccsbench_core.ccs.metrics import TABLE1_METRICS

    example = _load("random_agent")
    summary = example.main(["--scenarios", "3", "--seed", "1"])
    out = capsys.readouterr().out
    assert set(TABLE1_METRICS) <= set(summary)
    assert "leak fraction" in out and "random agent on paper-v1 (3 episodes)" in out
    assert len([line for line in out.splitlines() if line.strip()[:1].isdigit()]) == 3
    assert example.main(["--scenarios", "3", "--seed", "1"]) == summary  # same seed, same numbers
