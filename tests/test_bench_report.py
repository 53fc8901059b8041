"""The controller bench's report lines from given figures (no emulator needed)."""

from __future__ import annotations

from safeyaw.bench.controller import ControllerRow, target_verdict


def _row(n: int, method: str, cycles: tuple[int, ...]) -> ControllerRow:
    return ControllerRow(
        n, method, len(cycles), 0, 1, sum(cycles) / len(cycles), max(cycles), 0.0, cycles
    )


def test_spread_counts_the_states_above_the_target():
    row = _row(2, "safety-aware", (10, 20, 30, 40, 50, 60, 70, 80, 90, 100))
    # numpy's linear percentile: 90th of 10..100 is 91
    assert row.spread(45) == "median 55, p90 91, 6 of 10 states above 45"
    assert _row(2, "x", (5,)).spread(5) == "median 5, p90 5, 0 of 1 states above 5"


def test_verdict_reports_worst_and_spread_per_target():
    rows = [
        _row(2, "safety-aware", (29_000, 31_000)),
        _row(2, "safety-aware-explore", (28_000, 29_500)),
        _row(20, "safety-aware-explore", (150_000, 170_000)),
    ]
    text = target_verdict(rows)
    assert "NOT MET, worst 31,000" in text and "1 of 2 states above 30,000" in text
    assert "N=2, safety-aware-explore, worst state <= 30,000): MET, worst 29,500" in text
    assert "N=20, safety-aware-explore, worst state <= 160,000): NOT MET" in text
    assert "1 of 2 states above 160,000" in text
