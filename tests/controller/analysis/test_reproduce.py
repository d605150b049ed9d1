"""The thesis' table row by row (chapters 2, 3, 5): every claim of every case.

A claim documented as not reproducing (`reproduces=False`, with the numbers in its
`why_not`) is a strict xfail: it must keep failing until the model or controller changes,
and then this test says so.
"""

from __future__ import annotations

import pytest

from controller.analysis.reproduce import CASES, Outcome, run_all

PARAMS = [
    pytest.param(case.key, i, id=f"{case.key}-{i}",
                 marks=() if claim.reproduces else pytest.mark.xfail(
                     strict=True, reason=claim.why_not))
    for case in CASES for i, claim in enumerate(case.claims)
]


@pytest.fixture(scope="module")
def outcomes() -> dict[str, Outcome]:
    return {o.case.key: o for o in run_all(CASES)}


@pytest.mark.parametrize(("key", "index"), PARAMS)
def test_thesis_claim(key: str, index: int, outcomes: dict[str, Outcome]) -> None:
    o = outcomes[key]
    claim = o.case.claims[index]
    value = o.measured[claim.metric]
    assert claim.holds(o.measured), f"{key}: \"{claim.text}\": {claim.bound_text()}, got {value}"


def test_every_spec_row_has_a_case() -> None:
    """The thesis' table: tasks 1, 2, 2b, 3 with PID, without and with p.e.; chapter 5.2
    two-tone; chapter 5.3 robustness; long runs."""
    keys = {c.key for c in CASES}
    for row in ("t1_pid", "t2_pid", "t3_pid", "t1_adaptive_nope", "t2_adaptive_nope",
                "t2b_adaptive_nope", "t3_adaptive_nope", "t1_adaptive_pe", "t2_adaptive_pe",
                "t3_adaptive_pe", "t1_two_tone", "t2_two_tone", "t3_two_tone", "t3_robust",
                "t1_observer", "t2_observer", "t3_observer", "t2_long_pe"):
        assert row in keys
    assert all(c.scenario.duration >= 500 for c in CASES if c.key.endswith("_long_pe"))
