"""Fixtures of the filter tests: the bundled sample pair, freshly read each time."""

from __future__ import annotations

import pytest
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING


def _read(path) -> vtkPolyData:
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    polydata = vtkPolyData()
    polydata.DeepCopy(reader.GetOutput())
    return polydata


@pytest.fixture
def fixed() -> vtkPolyData:
    """The bundled fixed section (31 landmarks in 248 outline points, z = 0)."""
    return _read(SAMPLE_FIXED)


@pytest.fixture
def moving() -> vtkPolyData:
    """The bundled moving section: bulged, scaled 1.08, rotated 60, shifted (200, 50), z = 10."""
    return _read(SAMPLE_MOVING)
