"""Rigid transforms and the least-squares baselines, against VTK's landmark transform."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sectiontps import RigidTransform, register_procrustes

from .shapes import bump, pepper, rotate

angles = st.floats(-360, 360)
vectors = st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))


@settings(max_examples=50, deadline=None)
@given(angles, vectors, vectors, angles, vectors, vectors)
def test_compose_invert_apply(a1, t1, c1, a2, t2, c2):
    s, t = RigidTransform(a1, t1, c1), RigidTransform(a2, t2, c2)
    x = np.array([[1.0, 2.0], [-300.0, 40.0], [5.0, -7.0]])
    np.testing.assert_allclose((s @ t)(x), s(t(x)), atol=1e-8)
    np.testing.assert_allclose(s.inverse()(s(x)), x, atol=1e-8)
    np.testing.assert_allclose(s.matrix @ s.inverse().matrix, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(s(s.center[None])[0] - s.center, s.translation, atol=1e-9)
    back = RigidTransform.from_matrix(s.matrix, center=s.center)
    np.testing.assert_allclose(back.translation, s.translation, atol=1e-9)


def test_z_is_kept():
    t = RigidTransform(90, (1, 0))
    np.testing.assert_allclose(t([[1.0, 0.0, 7.0]]), [[1.0, 1.0, 7.0]], atol=1e-12)


def test_from_matrix_refuses_a_reflection():
    with pytest.raises(ValueError, match="not a proper rigid transform"):
        RigidTransform.from_matrix(np.diag([1.0, -1.0, 1.0]))


def _vtk_landmark_matrix(fixed, moving, mode):
    vtk = pytest.importorskip("vtkmodules.vtkCommonTransforms")
    from vtkmodules.vtkCommonCore import vtkPoints

    src, dst = vtkPoints(), vtkPoints()
    src.SetDataTypeToDouble()  # float32 points otherwise (docs/method.md#numerical-traps)
    dst.SetDataTypeToDouble()
    for p, q in zip(fixed, moving, strict=True):
        src.InsertNextPoint(p[0], p[1], 0.0)
        dst.InsertNextPoint(q[0], q[1], 0.0)
    lt = vtk.vtkLandmarkTransform()
    lt.SetSourceLandmarks(src)
    lt.SetTargetLandmarks(dst)
    getattr(lt, f"SetModeTo{mode}")()
    lt.Update()
    m = lt.GetMatrix()
    return np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)])


@pytest.mark.parametrize(("scaling", "mode"), [(False, "RigidBody"), (True, "Similarity")])
def test_procrustes_matches_vtk_landmark_transform(scaling, mode):
    rng = np.random.default_rng(1)
    fixed = pepper(31) + rng.normal(0, 2, (31, 2))
    moving = rotate(bump(fixed, 70, 10) * 1.07, 37, (200, 50)) + rng.normal(0, 1, (31, 2))
    reg = register_procrustes(fixed, moving, scaling=scaling)
    vtk_m = _vtk_landmark_matrix(fixed, moving, mode)
    np.testing.assert_allclose(vtk_m[2, [0, 1, 3]], 0, atol=1e-12)  # a plane map (z scaled too)
    ours = reg.similarity.matrix
    vtk_scale = np.sqrt(np.linalg.det(vtk_m[:2, :2]))
    # Same rotation. VTK's similarity scale is the ratio of RMS spreads about
    # the centroids, not the least-squares one (Umeyama): ours must fit at
    # least as well, and equal VTK's exactly when there is no scaling.
    np.testing.assert_allclose(ours[:2, :2] / reg.scale, vtk_m[:2, :2] / vtk_scale, atol=1e-9)
    if not scaling:
        np.testing.assert_allclose(ours[:2, 2], vtk_m[:2, 3], atol=1e-7)
    ssr_ours = ((reg.similarity(fixed) - moving) ** 2).sum()
    ssr_vtk = ((fixed @ vtk_m[:2, :2].T + vtk_m[:2, 3] - moving) ** 2).sum()
    assert ssr_ours <= ssr_vtk * (1 + 1e-12)
    spread = lambda p: np.sqrt(((p - p.mean(0)) ** 2).sum())  # noqa: E731
    if scaling:
        assert vtk_scale == pytest.approx(spread(moving) / spread(fixed), rel=1e-9)


def test_robust_least_squares_ignores_a_gross_outlier():
    fixed = pepper(31)
    moving = rotate(fixed, 25, (10, -4))
    moving[5] += [60, 40]
    ls = register_procrustes(fixed, moving)
    robust = register_procrustes(fixed, moving, robust=True)
    assert abs(ls.rotation_deg - 25) > 0.3
    assert robust.rotation_deg == pytest.approx(25, abs=1e-6)
    assert any("5" in w for w in robust.warnings)
