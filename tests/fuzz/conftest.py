"""The fuzz suite: a bounded run by default, the long run with ``SECTIONTPS_FUZZ_LONG=1``.

Tests marked ``fuzz_long`` run many more examples (minutes); they are
skipped unless the environment variable ``SECTIONTPS_FUZZ_LONG`` is ``1``::

    SECTIONTPS_FUZZ_LONG=1 pytest tests/fuzz -m fuzz_long
"""

from __future__ import annotations

import os

import pytest

from .mutations import DATASETS


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "fuzz_long: the long fuzz run (set SECTIONTPS_FUZZ_LONG=1 to run it)"
    )


@pytest.fixture(autouse=True)
def _long_runs_only_when_asked(request):
    if request.node.get_closest_marker("fuzz_long") and os.environ.get("SECTIONTPS_FUZZ_LONG") != "1":
        pytest.skip("the long fuzz run: set SECTIONTPS_FUZZ_LONG=1")


@pytest.fixture(scope="session")
def datasets():
    if not DATASETS.is_dir():
        pytest.skip(f"public serial-section datasets not found at {DATASETS} "
                    "(set SECTIONTPS_DATASETS to their folder)")
    return DATASETS
