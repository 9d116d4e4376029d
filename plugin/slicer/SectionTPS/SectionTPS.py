"""SectionTPS: serial-section registration and reconstruction in 3D Slicer.

The four classes of Slicer's scripted-module template. The Widget only binds
the GUI (Resources/UI/SectionTPS.ui) to the typed parameter node; the Logic
reads MRML nodes into VTK data and point arrays, calls
:mod:`SectionTPSLib.logic` (which runs the sectiontps VTK filters and needs
no Slicer) and writes the results into output nodes. The Test runs the Logic
on the bundled data inside Slicer.

Sections are axial: each contour lies in a plane S = const (RAS). Landmarks
come either from a ``LandmarkId`` point array of a model, or from two point
lists paired by control-point label.
"""

import logging
from typing import Annotated, Union

import slicer
import vtk
from SectionTPSLib import logic as lib
from slicer import (
    vtkMRMLLinearTransformNode,
    vtkMRMLMarkupsClosedCurveNode,
    vtkMRMLMarkupsFiducialNode,
    vtkMRMLModelNode,
    vtkMRMLScalarVolumeNode,
    vtkMRMLSegmentationNode,
    vtkMRMLTableNode,
)
from slicer.parameterNodeWrapper import Choice, Minimum, WithinRange, parameterNodeWrapper
from slicer.ScriptedLoadableModule import (
    ScriptedLoadableModule,
    ScriptedLoadableModuleLogic,
    ScriptedLoadableModuleTest,
    ScriptedLoadableModuleWidget,
)
from slicer.util import VTKObservationMixin

# typing.Union: the documented way to give parameterNodeWrapper several node classes.
SectionNode = Union[vtkMRMLModelNode, vtkMRMLMarkupsClosedCurveNode]  # noqa: UP007

#
# SectionTPS
#


class SectionTPS(ScriptedLoadableModule):
    """Module description (Slicer's ScriptedLoadableModule)."""

    def __init__(self, parent):
        ScriptedLoadableModule.__init__(self, parent)
        self.parent.title = "Section TPS"
        self.parent.categories = ["Registration"]
        self.parent.dependencies = []
        self.parent.contributors = ["sectiontps contributors"]
        self.parent.helpText = """
Registers serial sections with the similarity-constrained thin-plate spline of Castanho and
Tozzi (1997): the rigid acquisition misalignment is separated from the section's natural
deformation. <b>Pair</b>: a moving section (model or closed curve) onto a fixed one, landmarks
from a LandmarkId point array or two point lists paired by label; out come the aligned section,
the deformation arrows, the parameter table and the rigid transform (apply it to the moving
section's image). <b>Stack</b>: every section of a model holding a whole stack of axial
contours, aligned to the middle section and lofted into a closed surface per structure.
<b>Section images</b>: a volume holding the section images unaligned (one axial slice per
section) resampled with the stack's alignment into an aligned scalar volume, or for labels a
label map and a segmentation; optionally with the pairwise splines (deformation), so that a
section's bending is undone too.
"""
        self.parent.acknowledgementText = """
Built on the sectiontps Python package (numpy, scipy and VTK filters). Module layout from
Slicer's scripted module template.
"""


#
# SectionTPSParameterNode
#


@parameterNodeWrapper
class SectionTPSParameterNode:
    """Everything the module's GUI shows, saved with the scene.

    Pair registration: ``fixedSection`` / ``movingSection`` (models with a
    LandmarkId point array, or closed curves), optional ``fixedLandmarks`` /
    ``movingLandmarks`` point lists paired by label, the options of
    ``SectionRegistration`` and the four outputs. Stack: ``stackModel``
    (all axial contours of a stack in one model), optional
    ``referencesModel`` (the sections' block-face outlines, one model), the
    drift and lofting options and the outputs. Section images:
    ``sectionVolume`` (one axial slice per section, unaligned), whether it
    holds intensities or labels, the transform, interpolation and background
    of ``ResampleSections``, and the aligned volume (and segmentation).
    """

    fixedSection: SectionNode
    movingSection: SectionNode
    fixedLandmarks: vtkMRMLMarkupsFiducialNode
    movingLandmarks: vtkMRMLMarkupsFiducialNode
    method: Annotated[str, Choice(list(lib.METHODS))] = lib.DEFAULT_METHOD
    linear: Annotated[str, Choice(list(lib.LINEAR_CHOICES))] = lib.FROM_METHOD
    anchor: Annotated[str, Choice(list(lib.ANCHOR_CHOICES))] = lib.FROM_METHOD
    rigid: Annotated[str, Choice(list(lib.RIGID_CHOICES))] = lib.FROM_METHOD
    dropSuspects: Annotated[str, Choice(list(lib.DROP_SUSPECTS_CHOICES))] = lib.FROM_METHOD
    smoothingMode: Annotated[str, Choice(list(lib.SMOOTHING_MODES))] = lib.FROM_METHOD
    smoothing: Annotated[float, Minimum(0.0)] = 0.0
    glyphSampling: Annotated[str, Choice(list(lib.SAMPLINGS))] = lib.DEFAULT_SAMPLING
    arrowScale: Annotated[float, WithinRange(0.01, 100.0)] = 1.0
    alignedSection: vtkMRMLModelNode
    deformationArrows: vtkMRMLModelNode
    rigidTransform: vtkMRMLLinearTransformNode
    parameterTable: vtkMRMLTableNode

    stackModel: vtkMRMLModelNode
    referencesModel: vtkMRMLModelNode
    drift: Annotated[str, Choice(list(lib.DRIFT_MODES))] = lib.DEFAULT_DRIFT
    stackMethod: Annotated[str, Choice(list(lib.STACK_METHODS))] = lib.DEFAULT_STACK_METHOD
    maxRotation: Annotated[float, WithinRange(0.0, 180.0)] = lib.DEFAULT_MAX_ROTATION
    loftMethod: Annotated[str, Choice(list(lib.LOFT_METHODS))] = lib.DEFAULT_LOFT_METHOD
    alignedStack: vtkMRMLModelNode
    surface: vtkMRMLModelNode
    sectionTable: vtkMRMLTableNode
    structureTable: vtkMRMLTableNode

    sectionVolume: vtkMRMLScalarVolumeNode
    imageKind: Annotated[str, Choice(list(lib.IMAGE_KINDS))] = lib.DEFAULT_IMAGE_KIND
    imageTransform: Annotated[str, Choice(list(lib.IMAGE_TRANSFORMS))] = lib.DEFAULT_IMAGE_TRANSFORM
    interpolation: Annotated[str, Choice(list(lib.INTERPOLATIONS))] = lib.DEFAULT_INTERPOLATION
    imageBackground: float = 0.0
    alignedVolume: vtkMRMLScalarVolumeNode
    alignedSegmentation: vtkMRMLSegmentationNode


#
# SectionTPSWidget
#


class SectionTPSWidget(ScriptedLoadableModuleWidget, VTKObservationMixin):
    """The GUI: bound to the parameter node, buttons call the Logic."""

    def __init__(self, parent=None) -> None:
        ScriptedLoadableModuleWidget.__init__(self, parent)
        VTKObservationMixin.__init__(self)  # needed for parameter node observation
        self.logic = None
        self._parameterNode = None
        self._parameterNodeGuiTag = None

    def setup(self) -> None:
        ScriptedLoadableModuleWidget.setup(self)
        uiWidget = slicer.util.loadUI(self.resourcePath("UI/SectionTPS.ui"))
        self.layout.addWidget(uiWidget)
        self.ui = slicer.util.childWidgetVariables(uiWidget)
        uiWidget.setMRMLScene(slicer.mrmlScene)
        self.logic = SectionTPSLogic()

        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.StartCloseEvent, self.onSceneStartClose)
        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.EndCloseEvent, self.onSceneEndClose)

        self.ui.applyPairButton.connect("clicked(bool)", self.onApplyPair)
        self.ui.applyStackButton.connect("clicked(bool)", self.onApplyStack)
        self.ui.applyImagesButton.connect("clicked(bool)", self.onApplyImages)
        self.ui.loadSamplePairButton.connect("clicked(bool)", self.onLoadSamplePair)
        self.ui.loadDemoStackButton.connect("clicked(bool)", self.onLoadDemoStack)
        self.initializeParameterNode()

    def cleanup(self) -> None:
        self.removeObservers()

    def enter(self) -> None:
        self.initializeParameterNode()

    def exit(self) -> None:
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self._parameterNodeGuiTag = None
            self.removeObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent,
                                self._checkCanApply)

    def onSceneStartClose(self, caller, event) -> None:
        self.setParameterNode(None)

    def onSceneEndClose(self, caller, event) -> None:
        if self.parent.isEntered:
            self.initializeParameterNode()

    def initializeParameterNode(self) -> None:
        self.setParameterNode(self.logic.getParameterNode())

    def setParameterNode(self, inputParameterNode: SectionTPSParameterNode | None) -> None:
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self.removeObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent,
                                self._checkCanApply)
        self._parameterNode = inputParameterNode
        if self._parameterNode:
            # Every widget with a SlicerParameterName property is bound both ways here.
            self._parameterNodeGuiTag = self._parameterNode.connectGui(self.ui)
            self.addObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent,
                             self._checkCanApply)
            self._checkCanApply()

    def _checkCanApply(self, caller=None, event=None) -> None:
        p = self._parameterNode
        self.ui.applyPairButton.enabled = bool(p and p.fixedSection and p.movingSection)
        self.ui.applyStackButton.enabled = bool(p and p.stackModel)
        self.ui.applyImagesButton.enabled = bool(p and p.stackModel and p.sectionVolume)

    def onApplyPair(self) -> None:
        with slicer.util.tryWithErrorDisplay("Section registration failed.", waitCursor=True):
            result = self.logic.registerPair(self._parameterNode)
            self.ui.pairSummaryLabel.text = self.logic.pairSummary(result)

    def onApplyStack(self) -> None:
        with slicer.util.tryWithErrorDisplay("Stack reconstruction failed.", waitCursor=True):
            result = self.logic.reconstructStack(self._parameterNode)
            self.ui.stackSummaryLabel.text = self.logic.stackSummary(result)

    def onApplyImages(self) -> None:
        with slicer.util.tryWithErrorDisplay("Resampling the section images failed.", waitCursor=True):
            result = self.logic.resampleImages(self._parameterNode)
            self.ui.imagesSummaryLabel.text = self.logic.imagesSummary(result)

    def onLoadSamplePair(self) -> None:
        with slicer.util.tryWithErrorDisplay("Could not load the sample pair.", waitCursor=True):
            self.logic.loadSamplePair(self._parameterNode)

    def onLoadDemoStack(self) -> None:
        with slicer.util.tryWithErrorDisplay("Could not load the demo stack.", waitCursor=True):
            self.logic.loadDemoStack(self._parameterNode)


#
# SectionTPSLogic
#


class SectionTPSLogic(ScriptedLoadableModuleLogic):
    """MRML nodes in, MRML nodes out; the work is done by SectionTPSLib.logic."""

    def __init__(self) -> None:
        ScriptedLoadableModuleLogic.__init__(self)
        self._stack = None  # (stack model, its reconstruction): what resampleImages aligns with

    def getParameterNode(self):
        return SectionTPSParameterNode(super().getParameterNode())

    # ---- reading nodes ---------------------------------------------------------------

    @staticmethod
    def worldPolyData(modelNode) -> vtk.vtkPolyData:
        """A model's polydata in world (RAS) coordinates, through its parent transforms."""
        matrix = vtk.vtkMatrix4x4()
        slicer.vtkMRMLTransformNode.GetMatrixTransformBetweenNodes(
            modelNode.GetParentTransformNode(), None, matrix)
        values = [[matrix.GetElement(i, j) for j in range(4)] for i in range(4)]
        return lib.transform_polydata(modelNode.GetPolyData(), values)

    @staticmethod
    def pointList(markupsNode):
        """Labels and world positions of the placed control points of a point list."""
        labels, points = [], []
        for i in range(markupsNode.GetNumberOfControlPoints()):
            if (markupsNode.GetNthControlPointPositionStatus(i)
                    != markupsNode.PositionDefined):
                continue
            position = [0.0, 0.0, 0.0]
            markupsNode.GetNthControlPointPositionWorld(i, position)
            labels.append(markupsNode.GetNthControlPointLabel(i))
            points.append(position)
        return labels, points

    def sectionPolyData(self, sectionNode, landmarks, what: str) -> vtk.vtkPolyData:
        """The filters' input for one section: its contour and (optionally) landmarks."""
        if sectionNode.IsA("vtkMRMLMarkupsCurveNode"):
            points = sectionNode.GetCurvePointsWorld()
            contour = [points.GetPoint(i) for i in range(points.GetNumberOfPoints())]
            return lib.landmark_section(contour, landmarks, closed=True, what=what)
        polydata = self.worldPolyData(sectionNode)
        return polydata if landmarks is None else lib.with_landmarks(polydata, landmarks,
                                                                     what=what)

    def pairedLandmarks(self, p):
        """Landmark positions of the two point lists, paired by label (or None, None)."""
        if not (p.fixedLandmarks or p.movingLandmarks):
            return None, None
        if not (p.fixedLandmarks and p.movingLandmarks):
            msg = "choose both landmark point lists (fixed and moving), or neither"
            raise ValueError(msg)
        _, fixed, moving = lib.pair_point_lists(*self.pointList(p.fixedLandmarks),
                                                *self.pointList(p.movingLandmarks))
        return fixed, moving

    # ---- pair ------------------------------------------------------------------------

    def registerPair(self, p):
        """Run the pair registration of parameter node `p` and fill its output nodes."""
        if not (p.fixedSection and p.movingSection):
            msg = "choose a fixed and a moving section"
            raise ValueError(msg)
        fixedMarks, movingMarks = self.pairedLandmarks(p)
        fixed = self.sectionPolyData(p.fixedSection, fixedMarks, "fixed section")
        moving = self.sectionPolyData(p.movingSection, movingMarks, "moving section")
        options = lib.registration_options(
            method=p.method, linear=p.linear, anchor=p.anchor, rigid=p.rigid, drop_suspects=p.dropSuspects,
            smoothing_mode=p.smoothingMode, smoothing=p.smoothing,
            glyph_sampling=p.glyphSampling, scale_factor=p.arrowScale)
        result = lib.register_pair(fixed, moving, **options)
        name = p.movingSection.GetName()
        p.alignedSection = self._model(p.alignedSection, f"{name} aligned", result.aligned,
                                       (0.0, 0.45, 0.70))
        p.deformationArrows = self._model(p.deformationArrows, f"{name} deformation",
                                          result.deformation, (0.80, 0.0, 0.40))
        p.parameterTable = self._table(p.parameterTable, f"{name} registration", result.table)
        if not p.rigidTransform:
            p.rigidTransform = slicer.mrmlScene.AddNewNodeByClass(
                "vtkMRMLLinearTransformNode", f"{name} rigid alignment")
        p.rigidTransform.SetMatrixTransformToParent(lib.matrix_to_vtk(result.moving_to_fixed))
        for message in result.parameters["Messages"]:
            logging.warning(message.strip())
        return result

    @staticmethod
    def pairSummary(result) -> str:
        row = result.parameters
        return (f"rotation {row['RotationDeg']:.2f} deg, scale {row['Scale']:.4f}, "
                f"translation ({row['Translation'][0]:.2f}, {row['Translation'][1]:.2f}) mm; "
                f"bending energy {row['BendingEnergy']:.3g}; RMS {row['RMSBefore']:.2f} -> "
                f"{row['RMSAfter']:.2f} mm")

    # ---- stack -----------------------------------------------------------------------

    def reconstructStack(self, p):
        """Align the stack model of `p`, loft it and fill its output nodes."""
        if not p.stackModel:
            msg = "choose the model holding the stack's contours"
            raise ValueError(msg)
        references = self.worldPolyData(p.referencesModel) if p.referencesModel else None
        result = lib.reconstruct(self.worldPolyData(p.stackModel), references=references,
                                 stack_options={"Drift": p.drift, "Method": p.stackMethod,
                                                "MaxRotation": p.maxRotation},
                                 loft_options={"Method": p.loftMethod})
        name = p.stackModel.GetName()
        p.alignedStack = self._model(p.alignedStack, f"{name} aligned", result.aligned,
                                     (0.0, 0.45, 0.70))
        p.surface = self._model(p.surface, f"{name} surface", result.surface,
                                (0.90, 0.62, 0.0))
        p.sectionTable = self._table(p.sectionTable, f"{name} sections", result.sections)
        p.structureTable = self._table(p.structureTable, f"{name} structures",
                                       result.structures)
        for message in result.messages:
            logging.warning(message.strip())
        self._stack = (p.stackModel, result)
        return result

    @staticmethod
    def stackSummary(result) -> str:
        rows = result.structures.GetNumberOfRows()
        names = result.structures.GetColumnByName("StructureName")
        volumes = result.structures.GetColumnByName("Volume")
        parts = [f"{names.GetValue(i)} {volumes.GetValue(i):.4g} mm3" for i in range(rows)]
        return (f"{result.sections.GetNumberOfRows()} sections aligned; "
                f"surfaces: {', '.join(parts)}")

    # ---- section images ----------------------------------------------------------------

    @staticmethod
    def worldIJKToRAS(volumeNode):
        """A volume's IJK -> RAS matrix in world coordinates, through its parent transforms."""
        ijk, parent = vtk.vtkMatrix4x4(), vtk.vtkMatrix4x4()
        volumeNode.GetIJKToRASMatrix(ijk)
        slicer.vtkMRMLTransformNode.GetMatrixTransformBetweenNodes(
            volumeNode.GetParentTransformNode(), None, parent)
        world = vtk.vtkMatrix4x4()
        vtk.vtkMatrix4x4.Multiply4x4(parent, ijk, world)
        return [[world.GetElement(i, j) for j in range(4)] for i in range(4)]

    def resampleImages(self, p):
        """Resample the section volume of `p` with its stack's alignment into the output nodes."""
        if not (p.stackModel and p.sectionVolume):
            msg = "choose the stack model and the section volume"
            raise ValueError(msg)
        if self._stack is None or self._stack[0] is not p.stackModel:
            self.reconstructStack(p)
        labels = p.imageKind == "labels"
        result = lib.resample_stack(
            self._stack[1].aligned_blocks, slicer.util.arrayFromVolume(p.sectionVolume),
            self.worldIJKToRAS(p.sectionVolume), labels=labels, transform=p.imageTransform,
            interpolation=p.interpolation, background=p.imageBackground)
        kind = "vtkMRMLLabelMapVolumeNode" if labels else "vtkMRMLScalarVolumeNode"
        name = f"{p.sectionVolume.GetName()} aligned"
        node = p.alignedVolume
        if not node or node.GetClassName() != kind:
            node = slicer.mrmlScene.AddNewNodeByClass(kind, name)
        node.SetAndObserveImageData(result.image)
        node.SetIJKToRASMatrix(result.ijk_to_ras)
        node.CreateDefaultDisplayNodes()
        p.alignedVolume = node
        if labels:
            segmentation = p.alignedSegmentation
            if not segmentation:
                segmentation = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLSegmentationNode",
                                                                  f"{name} segmentation")
            segmentation.GetSegmentation().RemoveAllSegments()
            slicer.modules.segmentations.logic().ImportLabelmapToSegmentationNode(node, segmentation)
            p.alignedSegmentation = segmentation
        for message in result.messages:
            logging.warning(message.strip())
        return result

    @staticmethod
    def imagesSummary(result) -> str:
        nx, ny, nz = result.image.GetDimensions()
        spacing = [result.ijk_to_ras.GetElement(i, i) for i in range(3)]
        kind = "label map" if result.labels else "scalar volume"
        return (f"{kind} of {nx} x {ny} x {nz} voxels, {spacing[0]:g} x {spacing[1]:g} x "
                f"{spacing[2]:g} mm")

    # ---- output nodes and bundled data --------------------------------------------------

    @staticmethod
    def _model(node, name, polydata, color):
        if not node:
            node = slicer.modules.models.logic().AddModel(polydata)
            node.SetName(name)
            node.GetDisplayNode().SetColor(*color)
        else:
            node.SetAndObservePolyData(polydata)
        return node

    @staticmethod
    def _table(node, name, table):
        if not node:
            node = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLTableNode", name)
        node.SetAndObserveTable(table)
        return node

    @staticmethod
    def _read(path):
        reader = vtk.vtkXMLPolyDataReader() if path.endswith(".vtp") \
            else vtk.vtkXMLMultiBlockDataReader()
        reader.SetFileName(path)
        reader.Update()
        return reader.GetOutputDataObject(0)

    def loadSamplePair(self, p) -> None:
        """Add the bundled sample pair as two models (their coordinates taken as RAS)."""
        from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING

        # Read with VTK, not slicer.util.loadModel: a file without SPACE=RAS
        # would be taken as LPS and mirrored in x and y.
        p.fixedSection = self._model(None, "sample fixed", self._read(str(SAMPLE_FIXED)),
                                     (0.0, 0.62, 0.45))
        p.movingSection = self._model(None, "sample moving", self._read(str(SAMPLE_MOVING)),
                                      (0.90, 0.62, 0.0))

    def loadDemoStack(self, p) -> None:
        """Add the bundled demo stack as one model holding all its contours."""
        from sectiontps.data import DEMO_STACK

        p.stackModel = self._model(None, "demo stack",
                                   lib.merge_sections(self._read(str(DEMO_STACK))),
                                   (0.3, 0.3, 0.3))


#
# SectionTPSTest
#


class SectionTPSTest(ScriptedLoadableModuleTest):
    """Runs in Slicer (Reload and Test): the Logic on the bundled data."""

    def setUp(self):
        slicer.mrmlScene.Clear()

    def runTest(self):
        self.setUp()
        self.test_pair_from_models()
        self.setUp()
        self.test_pair_from_point_lists()
        self.setUp()
        self.test_stack()
        self.setUp()
        self.test_section_images()

    def test_pair_from_models(self):
        self.delayDisplay("Sample pair: models with LandmarkId")
        logic = SectionTPSLogic()
        p = logic.getParameterNode()
        logic.loadSamplePair(p)
        result = logic.registerPair(p)
        # The sample moving section was rotated by 60 degrees.
        assert abs(result.parameters["RotationDeg"] - 60.0) < 1.0
        aligned = p.alignedSection.GetPolyData().GetNumberOfPoints()
        assert aligned == p.movingSection.GetPolyData().GetNumberOfPoints()
        assert p.parameterTable.GetTable().GetNumberOfRows() == 1
        self.delayDisplay("passed")

    def test_pair_from_point_lists(self):
        self.delayDisplay("Sample pair: landmarks from two point lists")
        logic = SectionTPSLogic()
        p = logic.getParameterNode()
        logic.loadSamplePair(p)
        for side in ("fixed", "moving"):
            section = getattr(p, f"{side}Section").GetPolyData()
            ids = section.GetPointData().GetArray("LandmarkId")
            points = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode", side)
            # the moving list in reverse order: pairing is by label, not order
            order = range(section.GetNumberOfPoints())
            for i in (order if side == "fixed" else reversed(order)):
                if ids.GetValue(i) >= 0:
                    points.AddControlPoint(section.GetPoint(i), f"L{ids.GetValue(i)}")
            setattr(p, f"{side}Landmarks", points)
        result = logic.registerPair(p)
        assert abs(result.parameters["RotationDeg"] - 60.0) < 1.0
        self.delayDisplay("passed")

    def test_stack(self):
        self.delayDisplay("Demo stack: align and loft")
        logic = SectionTPSLogic()
        p = logic.getParameterNode()
        logic.loadDemoStack(p)
        p.loftMethod = "implicit"
        result = logic.reconstructStack(p)
        assert result.sections.GetNumberOfRows() == 49
        assert p.surface.GetPolyData().GetNumberOfCells() > 1000
        self.delayDisplay("passed")

    def test_section_images(self):
        self.delayDisplay("Demo stack: a label volume of its sections, resampled with the alignment")
        import numpy as np

        logic = SectionTPSLogic()
        p = logic.getParameterNode()
        logic.loadDemoStack(p)
        blocks = lib.split_sections(p.stackModel.GetPolyData())
        z = [blocks.GetBlock(k).GetPoint(0)[2] for k in range(blocks.GetNumberOfBlocks())]
        # one slice per section, every section's bounding square marked with label 1
        volume = slicer.mrmlScene.AddNewNodeByClass("vtkMRMLScalarVolumeNode", "sections")
        array = np.zeros((len(z), 64, 64), np.uint8)
        array[:, 16:48, 16:48] = 1
        slicer.util.updateVolumeFromArray(volume, array)
        bounds = p.stackModel.GetPolyData().GetBounds()
        volume.SetOrigin(bounds[0], bounds[2], z[0])
        volume.SetSpacing((bounds[1] - bounds[0]) / 63, (bounds[3] - bounds[2]) / 63,
                          (z[-1] - z[0]) / (len(z) - 1))
        p.sectionVolume = volume
        p.imageKind = "labels"
        result = logic.resampleImages(p)
        assert p.alignedVolume.IsA("vtkMRMLLabelMapVolumeNode")
        assert result.array.shape[0] == len(z)
        assert set(np.unique(slicer.util.arrayFromVolume(p.alignedVolume))) <= {0, 1}
        assert p.alignedSegmentation.GetSegmentation().GetNumberOfSegments() == 1
        self.delayDisplay("passed")
