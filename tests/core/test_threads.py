"""Several threads registering at once get what a fresh single-threaded process gets.

OpenBLAS keeps one thread count for the whole process: a per-call limit from
several threads at once once left it at one thread for good, and large
factorisations then differed (by 9e-15) from a fresh process. These tests run
8 threads at once over landmark counts from 31 to 3000 (each side of the
single-thread limit and of the size below which no limit is taken), compare
every output bit for bit with the same calls run serially in a new Python
process, and check the BLAS thread counts before and after.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

threadpoolctl = pytest.importorskip("threadpoolctl")

from sectiontps import fit_tps, register  # noqa: E402
from sectiontps.tps import BLAS_SERIAL_BELOW, SINGLE_THREAD_BELOW, _BlasThreads  # noqa: E402

THREADS = 8
LARGE_IN_THREADS = 3
# Below BLAS_SERIAL_BELOW (no limit), between it and SINGLE_THREAD_BELOW (one
# BLAS thread), above it (the process's threads, LU).
FIT_SIZES = (31, 120, 260, 1600, 3000)
REGISTER_SIZES = {"paper": (31, 260, 1600), "default": (31, 120, 260)}


def pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A deformed, rotated and shifted copy of n landmarks in a 400-unit square."""
    rng = np.random.default_rng(1000 + n)
    fixed = 400 * rng.random((n, 2))
    warp = 6 * np.column_stack([np.sin(fixed[:, 1] / 60), np.cos(fixed[:, 0] / 80)])
    angle = np.radians(20.0)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return fixed, (fixed + warp) @ rot.T + [35.0, -12.0]


def jobs() -> list[tuple[str, int]]:
    return [("fit", n) for n in FIT_SIZES] + [
        (method, n) for method, sizes in REGISTER_SIZES.items() for n in sizes
    ]


def run(job: tuple[str, int]) -> dict[str, np.ndarray]:
    """Every number a job produces, as arrays."""
    what, n = job
    fixed, moving = pairs(n)
    if what == "fit":
        spline = fit_tps(fixed, moving)
        return {
            "weights": spline.weights,
            "linear": spline.linear,
            "offset": spline.offset,
            "energy": np.array(spline.bending_energy),
            "at": spline(fixed[:50] + 0.5),
        }
    reg = register(fixed, moving, method=what)
    return {
        "rotation": np.array(reg.rotation_deg),
        "translation": reg.translation,
        "scale": np.array(reg.scale),
        "influence": reg.influence,
        "weights": reg.tps.weights,
        "smoothing": np.array(reg.tps.smoothing),
        "anisotropy": np.array(reg.anisotropy),
        "energy": np.array(reg.bending_energy),
    }


def blas_threads() -> list[tuple[str, int]]:
    """(library, thread count) of every loaded BLAS (numba's OpenMP runtime may load meanwhile)."""
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS, so that "before" lists it too)

    found = threadpoolctl.threadpool_info()
    return sorted((i["filepath"], i["num_threads"]) for i in found if i["user_api"] == "blas")


SERIAL = """
import pickle, sys
sys.path.insert(0, {here!r})
import test_threads as t
out = {{job: t.run(job) for job in t.jobs()}}
sys.stdout.buffer.write(pickle.dumps((out, t.blas_threads())))
"""


@pytest.fixture(scope="module")
def serial() -> tuple[dict, list]:
    """The same jobs, one after another, in a fresh Python process."""
    here = str(__import__("pathlib").Path(__file__).resolve().parent)
    done = subprocess.run(
        [sys.executable, "-c", SERIAL.format(here=here)], capture_output=True, check=True, timeout=600
    )
    return pickle.loads(done.stdout)


@pytest.mark.slow
def test_eight_threads_at_once_match_a_fresh_serial_process_bit_for_bit(serial):
    reference, _ = serial
    before = blas_threads()
    # Each thread runs every job, in its own rotated order, so that small,
    # medium and large systems overlap in every combination.
    order = jobs()
    start = threading.Barrier(THREADS)

    def worker(k: int) -> dict:
        start.wait()
        mine = order[k % len(order) :] + order[: k % len(order)]
        if k >= LARGE_IN_THREADS:  # the large fits take seconds each: three threads run them
            mine = [job for job in mine if job[1] < SINGLE_THREAD_BELOW]
        return {job: run(job) for job in mine}

    with ThreadPoolExecutor(THREADS) as pool:
        results = list(pool.map(worker, range(THREADS)))
    assert blas_threads() == before
    for k, result in enumerate(results):
        for job, values in result.items():
            for name, value in values.items():
                expected = reference[job][name]
                assert np.array_equal(value, expected), (
                    f"thread {k}, {job}, {name}: max difference {np.max(np.abs(value - expected)):.3g}"
                )


@pytest.mark.slow  # 6.4 s of CPU
def test_the_blas_thread_count_is_left_as_found_and_matches_a_fresh_process(serial):
    _, fresh = serial
    before = blas_threads()
    run(("paper", 260))
    with ThreadPoolExecutor(THREADS) as pool:
        list(pool.map(run, [("paper", 260), ("fit", 120), ("fit", 1600)] * 4))
    assert blas_threads() == before
    assert [t for _, t in before] == [t for _, t in fresh]


def test_a_users_own_limit_is_respected_and_restored():
    """Inside threadpool_limits(1) nothing is raised back; outside, nothing is left lowered."""
    before = blas_threads()
    with threadpoolctl.threadpool_limits(1, user_api="blas"):
        inside = blas_threads()
        run(("paper", 260))
        assert blas_threads() == inside
    assert blas_threads() == before


def test_one_thread_groups_and_default_groups_never_overlap():
    """While a one-thread group runs, a default-group call waits, and the reverse."""
    limits = _BlasThreads()
    log: list[str] = []
    inside_single = threading.Event()
    release_single = threading.Event()

    def single():
        with limits.single():
            log.append("single in")
            inside_single.set()
            release_single.wait(5)
            with limits.single():  # nested: enters without waiting
                log.append("nested")
            log.append("single out")

    def default():
        inside_single.wait(5)
        with limits.default():
            log.append("default in")

    threads = [threading.Thread(target=single), threading.Thread(target=default)]
    for t in threads:
        t.start()
    inside_single.wait(5)
    release_single.set()
    for t in threads:
        t.join(10)
    assert log == ["single in", "nested", "single out", "default in"]


def test_the_size_groups_are_ordered():
    assert 0 < BLAS_SERIAL_BELOW < SINGLE_THREAD_BELOW
    assert FIT_SIZES[0] < BLAS_SERIAL_BELOW < FIT_SIZES[2] < SINGLE_THREAD_BELOW < FIT_SIZES[-1]
