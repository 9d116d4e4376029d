"""The fuzz harness catches what it claims to: hangs, crashes, memory blow-ups, NaN, leaked process state."""

from __future__ import annotations

import os
import signal
import time
import warnings

import numpy as np
import pytest

from .harness import run_case, violation


def _leak_blas_limit():
    from threadpoolctl import threadpool_info, threadpool_limits

    if not threadpool_info():
        pytest.skip("no BLAS thread pool to change")
    threadpool_limits(1)  # entered, never left: the process keeps one thread


def test_a_call_that_hangs_is_killed_and_reported():
    start = time.monotonic()
    outcome = run_case(lambda: time.sleep(30), timeout=1.0)
    assert outcome.status == "hang"
    assert time.monotonic() - start < 10


def test_a_call_that_crashes_the_process_is_reported():
    outcome = run_case(lambda: os.kill(os.getpid(), signal.SIGSEGV))
    assert outcome.status == "crash"
    assert "signal 11" in outcome.detail


def test_an_allocation_over_the_memory_budget_is_a_memory_error():
    outcome = run_case(lambda: np.ones(1 << 28), memory=1 << 28)  # 2 GiB asked, 256 MiB allowed
    assert (outcome.status, outcome.error) == ("raised", "MemoryError")
    assert violation(outcome).startswith("not a ValueError")


def test_a_nan_deep_in_a_result_is_found():
    outcome = run_case(lambda: {"fit": [1.0, (2.0, np.array([[0.0, np.nan]]))]})
    assert outcome.nan_at == "result.fit[1][1] [0, 1]"


@pytest.mark.parametrize(("change", "what"), [
    (lambda: np.seterr(all="ignore"), "np.geterr"),
    (lambda: warnings.filterwarnings("error"), "warnings.filters"),
    (_leak_blas_limit, "threadpools"),
])
def test_process_wide_state_left_changed_is_reported(change, what):
    outcome = run_case(change)
    assert any(what in note for note in outcome.state), outcome.state
    assert violation(outcome).startswith("changed process-wide state")


def test_a_value_error_must_name_the_file_or_argument():
    def refuse():
        msg = "bad value in /tmp/x/series.ser"
        raise ValueError(msg)

    outcome = run_case(refuse)
    assert violation(outcome, ("series.ser",)) == ""
    assert "names none of" in violation(outcome, ("other.ser",))
    assert violation(outcome, ("series.ser",), expect="result").startswith("refused a valid input")
