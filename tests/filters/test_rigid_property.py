"""The Rigid property reaches the core and the parameter table."""

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

import sectiontps  # noqa: E402
from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING  # noqa: E402
from sectiontps.filters import SectionRegistration, register_sections  # noqa: E402


def _landmarks(section):
    ids = np.asarray(section.point_data["LandmarkId"])
    rows = np.flatnonzero(ids >= 0)
    order = np.argsort(ids[rows])
    return ids[rows][order], np.asarray(section.points)[rows][order, :2]


@pytest.mark.parametrize("rigid", ["spline", "robust"])
def test_rigid_source_matches_the_core(rigid):
    fixed, moving = pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING)
    _, _, params = register_sections(fixed, moving, rigid=rigid, center=(0.0, 0.0))
    ids_f, pf = _landmarks(fixed)
    ids_m, pm = _landmarks(moving)
    assert (ids_f == ids_m).all()
    core = sectiontps.register(pf, pm, rigid=rigid, center=(0.0, 0.0))
    assert params["Rigid"] == rigid
    assert params["RotationDeg"] == pytest.approx(core.rotation_deg, abs=1e-10)
    np.testing.assert_allclose(params["Translation"], core.translation, atol=1e-9)


def test_rigid_setter_validates_and_only_modifies_on_change():
    alg = SectionRegistration()
    alg.SetRigid("robust")
    stamp = alg.GetMTime()
    alg.SetRigid("robust")
    assert alg.GetMTime() == stamp
    assert alg.GetRigid() == "robust"
    with pytest.raises(ValueError, match="Rigid"):
        alg.SetRigid("median")
