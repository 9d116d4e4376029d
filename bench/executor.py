"""The stack's pairwise registrations on a dask.distributed cluster: same answer, and how it scales.

Run (from the repository root)::

    python bench/executor.py [--sections 49]

Registers the bundled demo stack (or its first ``--sections`` sections) in
this process, then on a ``dask.distributed.LocalCluster`` of 1 and of 2
worker processes (one thread each) through ``client.get_executor()``, and
prints the wall time of each, the speed-up from 1 to 2 workers and whether
the tables are bit-identical to the serial run. What is sent to the workers
is the sections' contours and the options (``register_pair`` and plain
arrays), never VTK objects.

On a real cluster the same runs with the scheduler's address::

    from distributed import Client
    with Client("tcp://SCHEDULER:8786") as client:
        result = register_stack(sections, executor=client.get_executor())

Nothing here is asserted; ``tests/stack/test_executor.py`` holds the
bit-for-bit equality.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np
import pyvista as pv
from distributed import Client, LocalCluster

from sectiontps.data import DEMO_STACK
from sectiontps.stack import register_stack


def demo_sections(count: int):
    blocks = pv.read(DEMO_STACK)
    out = []
    for k in range(min(count, blocks.n_blocks)):
        block = blocks[k]
        names = block.cell_data["StructureName"]
        structures = []
        for c in range(block.n_cells):
            ids = block.get_cell(c).point_ids
            ids = ids[:-1] if ids[0] == ids[-1] else ids
            structures.append((str(names[c]), np.asarray(block.points)[ids, :2]))
        out.append((float(block.points[0, 2]), structures))
    return out


def _warm_up() -> None:
    """Import what a pair's registration needs (a worker's first task would pay for it)."""
    import sectiontps.pairwise  # noqa: F401


def timed(sections, executor=None):
    start = time.perf_counter()
    table = register_stack(sections, executor=executor).table()
    return time.perf_counter() - start, table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sections", type=int, default=49)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    sections = demo_sections(args.sections)
    serial, reference = timed(sections)
    print(f"| run | wall time | identical to serial |\n|---|---|---|\n| this process | {serial:.2f} s | - |")
    times = {}
    for workers in (1, 2):
        with (
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                         dashboard_address=None) as cluster,
            Client(cluster) as client,
        ):
            client.run(_warm_up)  # every worker up, with the package imported, before the clock starts
            times[workers], table = timed(sections, client.get_executor())
        same = all(np.array_equal(table[k], reference[k]) for k in reference)
        print(f"| dask, {workers} worker(s) | {times[workers]:.2f} s | {same} |")
    print(f"\nspeed-up from 1 to 2 workers: {times[1] / times[2]:.2f}x ({len(sections)} sections;"
          f" load average at the end {os.getloadavg()[0]:.2f})")


if __name__ == "__main__":
    main()
