"""The frog's labels for the resampling tests."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def frog_labels():
    """Every 8th z-slice of pyvista's frog_tissues labels, (nz, ny, nx) uint8."""
    examples = pytest.importorskip("pyvista.examples", reason="pyvista provides the frog_tissues volume")
    try:
        frog = examples.load_frog_tissues()
    except Exception as exc:  # no network and no cached copy
        pytest.skip(f"frog_tissues is not available: {exc}")
    nx, ny, nz = frog.dimensions
    return np.asarray(frog.active_scalars).reshape(nz, ny, nx)[::8].copy()
