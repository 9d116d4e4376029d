"""Running a property in the bounded and the long run, and telling known breaks from new ones.

A property test draws damaged inputs, runs each in :func:`harness.run_case`
and judges it with :func:`harness.violation`. A violation that matches one
of :data:`KNOWN` (each one pinned by a strict-xfail test in
``test_regressions.py``) is counted as a hypothesis event and let pass, so
the bounded run stays green while the bug is open and fails on anything new;
once a known break is fixed its regression test XPASSes (strict) and both
entries are removed.

``SECTIONTPS_FUZZ_EXAMPLES`` and ``SECTIONTPS_FUZZ_LONG_EXAMPLES`` change the
two budgets (5 and 400 examples per property).

Exploring: ``SECTIONTPS_FUZZ_EXAMPLES=200 SECTIONTPS_FUZZ_REPORT=breaks.jsonl
pytest tests/fuzz`` runs 200 examples per property and writes every new break
to that file (one JSON object a line) instead of failing at the first.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, event, given, settings

from .harness import Outcome, run_case, violation


@dataclass(frozen=True)
class Budget:
    """How many examples a property gets, and whether they are the same every run."""

    examples: int
    derandomize: bool

    def __repr__(self):
        return f"{self.examples} examples{' (fixed)' if self.derandomize else ''}"


#: The bounded run (every CI run: derandomized, no database) and the long run (``fuzz_long``).
BUDGETS = [
    pytest.param(Budget(int(os.environ.get("SECTIONTPS_FUZZ_EXAMPLES", "5")), True), id="bounded"),
    pytest.param(Budget(int(os.environ.get("SECTIONTPS_FUZZ_LONG_EXAMPLES", "400")), False), id="long",
                 marks=pytest.mark.fuzz_long),
]


def fuzz(strategy, check: Callable, budget: Budget) -> None:
    """Run ``check(example)`` over ``budget.examples`` draws of ``strategy``.

    The bounded run is derandomized and keeps no database, so every run
    tries the same examples; the long run draws freshly and prints the blob
    that replays a failure.
    """

    @settings(max_examples=budget.examples, deadline=None, database=None, derandomize=budget.derandomize,
              print_blob=True, suppress_health_check=list(HealthCheck))
    @given(strategy)
    def run(example):
        check(example)

    run()


@dataclass(frozen=True)
class Known:
    """An open break of the invariant: the outcomes it covers and the regression test that pins it."""

    key: str
    error: str  # exception class name ("" for any), or "ok" for a silent acceptance
    pattern: str  # regular expression searched in the message ("" for any)
    where: str = ""  # restricts it to cases whose description contains this
    cases: tuple[str, ...] = ()  # the corpus cases (test_regressions.py) that pin it

    def matches(self, outcome: Outcome, description: str) -> bool:
        if self.where and self.where not in description:
            return False
        if self.error == "ok":
            return outcome.status == "ok"
        if self.error in ("hang", "crash"):
            return outcome.status == self.error
        if outcome.status != "raised" or (self.error and outcome.error != self.error):
            return False
        return re.search(self.pattern, outcome.message) is not None


#: Open breaks the fuzz suite finds, each with the corpus cases (strict xfails) that pin it.
KNOWN: list[Known] = [
]


def judge(outcome: Outcome, description: str, names: tuple[str, ...] = (), *, expect: str = "either",
          error: str = "ValueError") -> None:
    """Fail on a violation of the invariant that no :data:`KNOWN` break explains."""
    why = violation(outcome, names, expect=expect, error=error)
    if not why:
        event(f"kept: {outcome.summary()[:60]}")
        return
    for known in KNOWN:
        if known.matches(outcome, description):
            event(f"known break: {known.key}")
            return
    report = os.environ.get("SECTIONTPS_FUZZ_REPORT")
    if report:  # exploring: collect every new break instead of stopping at the first
        with open(report, "a") as fh:
            fh.write(json.dumps({"case": description, "why": why, "got": outcome.summary()}) + "\n")
        return
    pytest.fail(f"{description}\n  -> {why}", pytrace=False)


def run_and_judge(fn: Callable[[], object], description: str, names: tuple[str, ...] = (), **how) -> Outcome:
    """:func:`run_case` then :func:`judge`; the outcome for further checks."""
    outcome = run_case(fn)
    judge(outcome, description, names, **how)
    return outcome
