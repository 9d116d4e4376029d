"""Print the table of docs/fuzz.md: every case of the corpus and what it gets now.

Run from the repository root: ``python -m tests.fuzz.report [ID ...]``.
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
        why = violation(outcome, case.names, expect=case.expect, error=case.error)
        yield case, outcome, why


def main(argv):
    print("| case | input | called | what it gets now | invariant | marked |")
    print("|---|---|---|---|---|---|")
    for case, outcome, why in rows(set(argv)):
        got = outcome.summary().replace("|", "\\|").replace("\n", " ")
        verdict = "kept" if not why else "**broken**: " + why.split(":")[0]
        mark = "xfail" if case.id in BROKEN else ""
        what = case.what.replace("|", "/")
        print(f"| `{case.id}` | {what} | `{case.function}` | {got} | {verdict} | {mark} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
