"""The pairwise registrations on other processes: a process pool and a real dask.distributed cluster."""

from __future__ import annotations

import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from sectiontps.stack import register_stack


def _stack(n: int = 8):
    """Sections of a bent elliptic body with an organ, each mounted turned and shifted its own way."""
    t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    rng = np.random.default_rng(1)
    out = []
    for k in range(n):
        r = 40 + 8 * np.cos(2 * t + 0.05 * k) + 3 * np.sin(3 * t)
        body = np.column_stack([r * np.cos(t), 0.7 * r * np.sin(t)])
        organ = 0.25 * body + [12.0, 4.0]
        a = np.radians(rng.uniform(-30, 30))
        turn = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        shift = rng.uniform(-20, 20, 2)
        out.append((float(k), {"body": body @ turn + shift, "organ": organ @ turn + shift}))
    return out


def _tables_equal(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.fixture(scope="module")
def serial():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return register_stack(_stack()).table()


def test_a_process_pool_gives_the_serial_answer_bit_for_bit(serial):
    with ProcessPoolExecutor(2) as pool, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _tables_equal(register_stack(_stack(), executor=pool).table(), serial)


@pytest.mark.slow
def test_a_dask_distributed_cluster_gives_the_serial_answer_bit_for_bit(serial):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed")
    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                 dashboard_address=None) as cluster,
        distributed.Client(cluster) as client,
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore")
        result = register_stack(_stack(), executor=client.get_executor())
        assert len(client.scheduler_info()["workers"]) == 2
    _tables_equal(result.table(), serial)
