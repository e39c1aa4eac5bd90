"""Infrastructure faults are retried once; one that repeats on the same episode says so in its row."""

from __future__ import annotations

import dataclasses

import pytest

from leaderboard import runner

from .test_scenarios_store import _row


@pytest.mark.parametrize("second", ["environment-error", None])
def test_a_repeated_infrastructure_fault_says_so(monkeypatch, second):
    rows = iter(
        [
            dataclasses.replace(_row(fault="environment-error"), fault_detail="first failure"),
            dataclasses.replace(_row(fault=second), fault_detail="second failure" if second else ""),
        ]
    )
    closed = []
    monkeypatch.setattr(runner, "_play", lambda task: next(rows))
    monkeypatch.setattr(runner, "close_agent_server", lambda: closed.append(1))
    row = runner.run_episode(None)  # type: ignore[arg-type]
    assert closed == [1]  # the retry ran on a new agent server
    if second is None:
        assert row.ok and row.fault_detail == ""  # a passing fault leaves no mark on the played episode
        return
    assert row.fault == "environment-error" and row.machine["attempts"] == 2
    assert "environment-error on both attempts at this episode" in row.fault_detail
    assert "second failure" in row.fault_detail and "first failure" in row.fault_detail
