"""Derived figures of the spillpoint benchmarks, computed from medians measured in the same run.

``derived.record(name, benchmark, items=1)`` stores a benchmark's median time per item; at the end of the
run the figures below are printed and each benchmark's ``extra_info`` carries its own numbers.
"""

from __future__ import annotations

import pytest

_MEDIANS: dict[str, float] = {}
_NOTES: dict[str, float] = {}

#: (label, numerator, denominator, target): speed-ups are median(numerator) / median(denominator).
SPEEDUPS = (
    ("inject (new surface): lean one-shot vs the previous path", "inject_before", "inject", None),
    ("capacity (new surface): lean one-shot vs the previous path", "capacity_before", "capacity", None),
    ("FillCurve.observe: two packed arrays vs 19 arrays", "observe_before", "observe", None),
    ("inject (new surface) vs the paper's method", "baseline_inject", "inject", 500.0),
    ("capacity (new surface) vs the paper's method", "baseline_inject", "capacity", None),
    ("inject_batch per surface vs the paper's method", "baseline_inject", "inject_batch", None),
)


class Derived:
    def record(self, name: str, benchmark, items: int = 1) -> None:
        stats = benchmark.stats.stats
        per_item = stats.median / items
        _MEDIANS[name] = per_item
        benchmark.extra_info["median_seconds_per_item"] = per_item
        if items > 1:
            benchmark.extra_info["items_per_second"] = 1.0 / per_item

    def note(self, benchmark, figures: dict[str, float]) -> None:
        """Non-timing figures measured alongside a benchmark (printed at the end, kept in extra_info)."""
        benchmark.extra_info.update(figures)
        _NOTES.update(figures)


@pytest.fixture(scope="session")
def derived() -> Derived:
    return Derived()


def pytest_terminal_summary(terminalreporter) -> None:
    if not _MEDIANS and not _NOTES:
        return
    write = terminalreporter.write_line
    terminalreporter.section("spillpoint: derived figures (medians of this run)")
    for name, seconds in _MEDIANS.items():
        write(f"{name:>16}: {seconds * 1e6:12.3f} µs per surface/query")
    for name in ("inject", "capacity"):
        if name in _MEDIANS:
            verdict = "ok" if _MEDIANS[name] <= 15e-6 else "MISSED"
            write(f"{name} (new surface): {_MEDIANS[name] * 1e6:.1f} µs (target <= 15 µs) {verdict}")
    if "gen_observe" in _MEDIANS:
        verdict = "ok" if _MEDIANS["gen_observe"] <= 10e-6 else "MISSED"
        write(
            f"CCS gen Observe (7 sensors): {_MEDIANS['gen_observe'] * 1e6:.1f} µs (target <= 10 µs) {verdict}"
        )
    if "inject_batch" in _MEDIANS:
        rate = 1.0 / _MEDIANS["inject_batch"]
        write(f"inject_batch: {rate:,.0f} surfaces/s (target >= 100,000) {'ok' if rate >= 1e5 else 'MISSED'}")
    for label, slow, fast, target in SPEEDUPS:
        if slow in _MEDIANS and fast in _MEDIANS:
            ratio = _MEDIANS[slow] / _MEDIANS[fast]
            verdict = (
                ""
                if target is None
                else f" (target >= {target:.0f}x) {'ok' if ratio >= target else 'MISSED'}"
            )
            write(f"{label}: {ratio:,.1f}x{verdict}")
    for name, value in _NOTES.items():
        write(f"{name}: {value:.6g}")
