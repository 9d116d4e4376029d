"""Print the table of docs/fuzz.md: every case of the corpus and what it gets now.

Run from the repository root: ``python -m tests.fuzz.report [ID ...]``;
``--summary`` lists the open breaks by the function that should check them.
"""

from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

from .harness import run_case, violation
from .test_regressions import BROKEN, CASES


def rows(only=()):
    for case in CASES:
        if only and case.id not in only:
            continue
        with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            outcome = run_case(case.setup(Path(tmp)), memory=case.memory)
            outcome.message = outcome.message.replace(tmp + "/", "")  # the file's name, not our folder
        why = violation(outcome, case.names, expect=case.expect, error=case.error)
        yield case, outcome, why


def main(argv):
    print("| case | input | called | what it gets now | by the invariant | should be checked in |")
    print("|---|---|---|---|---|---|")
    for case, outcome, why in rows(set(argv)):
        got = outcome.summary().replace("|", "\\|").replace("\n", " ")
        if why:
            verdict = "**broken** (xfail)" if case.id in BROKEN else "**broken, not marked**"
        else:
            verdict = "right" if case.id not in BROKEN else "right (**xfail to remove**)"
        where = BROKEN.get(case.id, ("", ""))[1] if why else ""
        what = case.what.replace("|", "/")
        print(f"| `{case.id}` | {what} | `{case.function}` | {got} | {verdict} | {where} |", flush=True)


def summary():
    """The open breaks grouped by the function that should check them (a list for docs/fuzz.md)."""
    groups: dict[str, list[str]] = {}
    for case in CASES:
        if case.id in BROKEN:
            groups.setdefault(BROKEN[case.id][1], []).append(f"`{case.id}` ({BROKEN[case.id][0]})")
    for where, items in sorted(groups.items()):
        print(f"- `{where}`: " + "; ".join(items))


if __name__ == "__main__":
    if sys.argv[1:] == ["--summary"]:
        summary()
    else:
        main(sys.argv[1:])
