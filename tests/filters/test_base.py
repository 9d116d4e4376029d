"""SectionAlgorithm: errors become VTK error events, outputs empty, Update() False."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData
from vtkmodules.vtkFiltersSources import vtkRegularPolygonSource

from sectiontps.filters.base import (
    FilterAborted,
    FilterError,
    InputPort,
    SectionAlgorithm,
    check_bool,
    check_choice,
    check_number,
    check_point,
)
from sectiontps.filters.convert import (
    array_from_numpy,
    array_to_numpy,
    points_from_numpy,
    points_to_numpy,
    table_from_dict,
)


class ShiftContour(SectionAlgorithm):
    """Moves the fixed contour by Dx; needs a LandmarkId array; reports progress."""

    def __init__(self):
        super().__init__(inputs=[InputPort("fixed section"), InputPort("moving section")],
                         outputs=["vtkPolyData", "vtkTable"])
        self.SetInputArrayToProcess(0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_POINTS, "LandmarkId")
        self._dx = 0.0
        self.executions = 0

    def SetDx(self, value):
        self.set_property("_dx", check_number("Dx", value))

    def GetDx(self):
        return self._dx

    def RequestData(self, request, inInfo, outInfo):
        self.executions += 1
        fixed = self.input_data(inInfo, 0)
        self.input_array(0, fixed, integer=True)
        points = points_to_numpy(fixed, "the fixed section")
        report = self.progress()
        for step in range(5):
            report(step / 4)
        result = vtkPolyData()
        result.ShallowCopy(fixed)
        result.SetPoints(points_from_numpy(points + np.array([self._dx, 0.0, 0.0])))
        self.output_data(outInfo, 0).ShallowCopy(result)
        self.output_data(outInfo, 1).ShallowCopy(table_from_dict({"Dx": self._dx}))
        return 1


def hexagon(ids=True, dtype=np.int32):
    source = vtkRegularPolygonSource()
    source.SetNumberOfSides(6)
    source.Update()
    polydata = vtkPolyData()
    polydata.DeepCopy(source.GetOutput())
    if ids:
        polydata.GetPointData().AddArray(array_from_numpy(np.arange(6).astype(dtype), "LandmarkId"))
    return polydata


def connected(fixed=None, moving=None):
    algorithm = ShiftContour()
    algorithm.SetInputDataObject(0, fixed if fixed is not None else hexagon())
    algorithm.SetInputDataObject(1, moving if moving is not None else hexagon())
    return algorithm


def test_a_good_run_fills_both_outputs_and_reports_progress():
    algorithm = connected()
    algorithm.SetDx(2.5)
    seen = []
    algorithm.AddObserver("ProgressEvent", lambda obj, event: seen.append(obj.GetProgress()))
    assert algorithm.Update()
    assert algorithm.last_error is None
    out = points_to_numpy(algorithm.GetOutputDataObject(0))
    np.testing.assert_allclose(out[:, 0] - 2.5, points_to_numpy(hexagon())[:, 0], atol=1e-12)
    assert algorithm.GetOutputDataObject(1).GetNumberOfRows() == 1
    assert seen[-1] == 1.0
    assert seen == sorted(seen)


def test_missing_array_is_an_error_event_naming_array_and_port(expect_vtk_error):
    algorithm = connected(fixed=hexagon(ids=False))
    with expect_vtk_error("ShiftContour", "no point array 'LandmarkId'", "input port 0"):
        assert not algorithm.Update()
    assert "SetInputArrayToProcess(0, 0, 0" in algorithm.last_error
    assert algorithm.GetOutputDataObject(0).GetNumberOfPoints() == 0
    assert algorithm.GetOutputDataObject(1).GetNumberOfRows() == 0
    with pytest.raises(FilterError, match="no point array 'LandmarkId'"):
        algorithm.update_or_raise()


def test_recovers_after_the_input_is_fixed(expect_vtk_error):
    fixed = hexagon(ids=False)
    algorithm = connected(fixed=fixed)
    with expect_vtk_error("no point array"):
        assert not algorithm.Update()
    fixed.GetPointData().AddArray(array_from_numpy(np.arange(6).astype(np.int32), "LandmarkId"))
    fixed.Modified()
    assert algorithm.Update()
    assert algorithm.last_error is None
    assert algorithm.GetOutputDataObject(0).GetNumberOfPoints() == 6


def test_a_float_id_array_is_refused(expect_vtk_error):
    algorithm = connected(fixed=hexagon(dtype=np.float64))
    with expect_vtk_error("holds double values", "integer array"):
        assert not algorithm.Update()


def test_unconnected_required_port_is_named(expect_vtk_error):
    algorithm = ShiftContour()
    algorithm.SetInputDataObject(0, hexagon())
    with expect_vtk_error("input port 1 (moving section) is not connected"):
        assert not algorithm.Update()


def test_nan_point_names_the_point_id(expect_vtk_error):
    fixed = hexagon()
    fixed.GetPoints().SetPoint(4, (np.nan, 0.0, 0.0))
    algorithm = connected(fixed=fixed)
    with expect_vtk_error("non-finite", "point ids 4"):
        assert not algorithm.Update()


def test_internal_bug_reports_type_and_traceback(expect_vtk_error):
    class Broken(ShiftContour):
        def RequestData(self, request, inInfo, outInfo):
            return {}["missing"]

    algorithm = Broken()
    algorithm.SetInputDataObject(0, hexagon())
    algorithm.SetInputDataObject(1, hexagon())
    with expect_vtk_error("internal error KeyError", "Traceback"):
        assert not algorithm.Update()


def test_error_goes_to_observers_of_the_algorithm(expect_vtk_error):
    algorithm = connected(fixed=hexagon(ids=False))
    received = []
    from vtkmodules.vtkCommonCore import VTK_STRING

    def on_error(obj, event, text):
        received.append(text)

    on_error.CallDataType = VTK_STRING
    algorithm.AddObserver("ErrorEvent", on_error)
    # Only the executive's generic "returned failure" reaches the window now.
    with expect_vtk_error("returned failure"):
        assert not algorithm.Update()
    assert len(received) == 1
    assert received[0].startswith("ERROR: In ")
    assert "ShiftContour (0x" in received[0]


def test_abort_empties_outputs_without_error_event():
    algorithm = connected()

    def abort(obj, event):
        if obj.GetProgress() >= 0.5:
            obj.SetAbortExecute(1)

    algorithm.AddObserver("ProgressEvent", abort)
    algorithm.Update()
    assert "aborted" in algorithm.last_error
    assert algorithm.GetOutputDataObject(0).GetNumberOfPoints() == 0
    with pytest.raises(FilterAborted):
        algorithm.update_or_raise()


def test_setter_modifies_only_on_change():
    algorithm = ShiftContour()
    before = algorithm.GetMTime()
    algorithm.SetDx(0.0)
    assert algorithm.GetMTime() == before
    algorithm.SetDx(1.0)
    assert algorithm.GetMTime() > before
    with pytest.raises(ValueError, match="Dx must be a number"):
        algorithm.SetDx("far")
    assert algorithm.GetDx() == 1.0


def test_unmodified_filter_does_not_run_again():
    algorithm = connected()
    assert algorithm.Update()
    assert algorithm.Update()
    assert algorithm.executions == 1


def test_validators_name_the_property():
    assert check_choice("Linear", "Affine", ("similarity", "affine")) == "affine"
    with pytest.raises(ValueError, match="Linear must be one of"):
        check_choice("Linear", "projective", ("similarity", "affine"))
    with pytest.raises(ValueError, match="ScaleFactor must be > 0"):
        check_number("ScaleFactor", 0, minimum=0, strict=True)
    with pytest.raises(ValueError, match="finite"):
        check_number("Smoothing", float("nan"))
    with pytest.raises(ValueError, match="Robust must be"):
        check_bool("Robust", 2)
    with pytest.raises(ValueError, match="Center must have 2"):
        check_point("Center", (1.0,))
    assert check_point("Center", np.array([1, 2])) == (1.0, 2.0)


@given(st.lists(st.tuples(*[st.floats(-1e6, 1e6)] * 3), min_size=1, max_size=30))
def test_points_round_trip_exactly(rows):
    points = np.array(rows, dtype=np.float64)
    polydata = vtkPolyData()
    polydata.SetPoints(points_from_numpy(points))
    back = points_to_numpy(polydata)
    np.testing.assert_array_equal(back, points)
    back[0, 0] += 1.0  # a copy: the polydata is untouched
    assert polydata.GetPoint(0)[0] == points[0, 0]


@given(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=1, max_size=30))
def test_integer_arrays_round_trip(values):
    array = array_from_numpy(np.array(values, dtype=np.int32), "LandmarkId")
    assert array.GetName() == "LandmarkId"
    np.testing.assert_array_equal(array_to_numpy(array), values)


def test_nan_is_never_written():
    with pytest.raises(ValueError, match="'Deformation' would contain NaN"):
        array_from_numpy([[np.nan, 0.0, 0.0]], "Deformation")


def test_a_string_array_is_read_as_str_unless_ids_are_wanted(expect_vtk_error):
    from vtkmodules.vtkCommonCore import vtkStringArray

    class Names(SectionAlgorithm):
        def __init__(self, integer):
            super().__init__(inputs=[InputPort("stack")], outputs=["vtkPolyData"])
            self.SetInputArrayToProcess(0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_CELLS,
                                        "StructureName")
            self.integer = integer
            self.names = None

        def RequestData(self, request, inInfo, outInfo):
            _, self.names = self.input_array(0, self.input_data(inInfo, 0), integer=self.integer)
            return 1

    polydata = hexagon()
    names = vtkStringArray()
    names.SetName("StructureName")
    names.InsertNextValue("liver")
    polydata.GetCellData().AddArray(names)
    reader = Names(integer=False)
    reader.SetInputDataObject(0, polydata)
    assert reader.Update()
    assert reader.names.tolist() == ["liver"]
    strict = Names(integer=True)
    strict.SetInputDataObject(0, polydata)
    with expect_vtk_error("cell array 'StructureName' is a vtkStringArray",
                          "must be an integer array"):
        assert not strict.Update()


def test_captured_vtk_messages_keep_a_readers_errors_off_the_output_window(tmp_path,
                                                                          expect_vtk_error):
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    from sectiontps.filters.base import captured_vtk_messages

    truncated = tmp_path / "truncated.vtp"
    truncated.write_text('<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1">\n<Poly')
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(truncated))
    # the suite's output window fails the test on any message that reaches it
    with captured_vtk_messages() as caught:
        reader.Update()
    assert caught.errors[0].startswith("Error parsing XML in stream at line 3")
    # afterwards the previous window is back and receives messages again
    broken = ShiftContour()
    broken.SetInputDataObject(0, vtkPolyData())
    broken.SetInputDataObject(1, vtkPolyData())
    with expect_vtk_error("ShiftContour"):
        broken.Update()


def test_read_polydata_file_names_the_file_and_what_is_wrong(tmp_path):
    from sectiontps.filters.readers import read_polydata_file

    cases = {
        "garbage.vtp": (b"\x00\x01 not a VTK file", "not a VTK XML PolyData file"),
        "empty.vtp": (b"", "the file is empty"),
        "grid.vtp": (b'<?xml version="1.0"?><VTKFile type="UnstructuredGrid">',
                     "a VTK XML UnstructuredGrid file, not PolyData"),
        "cut.vtp": (b'<?xml version="1.0"?><VTKFile type="PolyData"><PolyData><Piece',
                    "not a valid VTK XML PolyData file, it may be truncated"),
        "cut.vtk": (b"# vtk DataFile Version 3.0\n", "not a valid legacy VTK file"),
    }
    for name, (content, words) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(ValueError, match="cannot read .*" + name) as raised:
            read_polydata_file(tmp_path / name)
        assert words in str(raised.value)


def test_ctrl_c_inside_a_pipeline_comes_back_as_keyboard_interrupt():
    class Interrupted(SectionAlgorithm):
        def __init__(self):
            super().__init__(inputs=[InputPort("contour")], outputs=["vtkPolyData"])

        def RequestData(self, request, inInfo, outInfo):
            self.output_data(outInfo, 0).ShallowCopy(hexagon())
            raise KeyboardInterrupt

    class Outer(SectionAlgorithm):
        """Runs another filter inside its own RequestData, as the stack filter runs the loft."""

        def __init__(self):
            super().__init__(inputs=[InputPort("contour")], outputs=["vtkPolyData"])

        def RequestData(self, request, inInfo, outInfo):
            inner = Interrupted()
            inner.SetInputDataObject(0, self.input_data(inInfo, 0))
            inner.update_or_raise()
            return 1

    for algorithm in (Interrupted(), Outer()):
        algorithm.SetInputDataObject(0, hexagon())
        with pytest.raises(KeyboardInterrupt):  # not a SystemError, not a FilterError
            algorithm.update_or_raise()
        assert algorithm.GetOutputDataObject(0).GetNumberOfPoints() == 0
        assert "was interrupted" in algorithm.last_error
