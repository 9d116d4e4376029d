"""The options model (sectiontps/options.py) against the core: one definition, one check, one message.

Table-driven: every option of :data:`sectiontps.options.OPTIONS` that the core
has is a keyword of its entry point (:func:`sectiontps.register` for one
pair, :func:`sectiontps.stack.register_stack` for a stack) with the model's
default, the choice tuples the core still declares are the model's, and a bad
value is refused by the entry point with exactly the model's message. Then
the inconsistencies of issue 14 that this fixes: ``robust`` renamed, the
known-bad ``anchor="spline"`` with ``rigid="robust"`` refused, the options a
stack hands every pair checked at entry, and ``linear="auto"`` decided once.
"""

import inspect

import numpy as np
import pytest

import sectiontps
from sectiontps import correspondence, registration, stack, tps
from sectiontps.options import OPTIONS, PAIR_METHODS, RENAMED, check_option, cli_flag, vtk_name
from sectiontps.registration import anisotropy, register, robust_linear_fit
from sectiontps.rigid import nearest_rotation_deg
from sectiontps.stack import register_stack

#: A value each option refuses, the same text in every layer (repr equal everywhere).
BAD = {
    "method": "icp",
    "linear": "projective",
    "smoothing": -1,
    "anchor": "centroid",
    "rigid": "median",
    "drop_suspects": "yes",
    "robust": "yes",
    "samples": 4,
    "max_rotation": 200,
    "drift": "smooth",
    "drift_sigma": -1,
    "alignment": "guess",
    "reference": -2,
    "spacing": -1,
    "compression": (1.5, 0.0),
    "landmarks": "",
}

#: The core entry point of each scope.
ENTRY = {"pair": register, "stack": register_stack}


def _core_options(scope):
    return [o for o in OPTIONS.values()
            if scope in o.scopes and "core" in o.layers and f"{scope}/core" not in o.absent]


def _blob(turn=0.0):
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    a = np.radians(turn)
    p = np.column_stack([40 * np.cos(t) + 6 * np.cos(2 * t), 25 * np.sin(t)])
    return p @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])


STACK = [(0.0, {"body": _blob(0.0)}), (1.0, {"body": _blob(3.0)}), (2.0, {"body": _blob(-2.0)})]
FIXED = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [0, 1.5], [0, -1.5]]) * 10.0
MOVING = FIXED @ np.array([[0.5, -0.866], [0.866, 0.5]]).T + 20


def test_every_option_is_defined_whole():
    for name, option in OPTIONS.items():
        assert option.name == name
        assert option.meaning, name
        assert "\n" not in option.meaning, name
        assert option.kind in ("choice", "flag", "number", "integer", "number_or_auto",
                               "reference", "compression", "name"), name
        assert set(option.scopes) <= {"pair", "stack", "procrustes"}, name
        assert set(option.layers) <= {"core", "python", "vtk", "cli", "paraview"}, name
        assert option.check(option.default) == option.default, name  # its default is allowed
        if option.default is None:
            assert option.automatic, f"{name}: what None means is not said"
        assert name in BAD, f"{name} has no bad value in this table"


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_a_bad_value_is_refused_with_the_one_message(name):
    option = OPTIONS[name]
    with pytest.raises(ValueError, match=" must be ") as raised:
        option.check(BAD[name])
    text = str(raised.value)
    if option.kind == "compression":
        assert text == option.message(BAD[name][0], "compression factor")
    else:
        assert text == f"{name} must be {option.rule}, got {BAD[name]!r}"
    # the same words under another layer's spelling
    with pytest.raises(ValueError, match=vtk_name(name)) as spelled:
        option.check(BAD[name], vtk_name(name))
    assert str(spelled.value).replace(vtk_name(name), name, 1) == text


@pytest.mark.parametrize(("scope", "name"), [(s, o.name) for s in ENTRY for o in _core_options(s)])
def test_the_core_entry_point_has_the_option_with_the_models_default(scope, name):
    parameters = inspect.signature(ENTRY[scope]).parameters
    if scope == "stack" and name in registration.PRESET_OPTIONS:
        # handed to every pair's register() (**register_options): its keyword, its default
        parameters = inspect.signature(register).parameters
    assert name in parameters, f"{ENTRY[scope].__name__} has no {name}"
    default = parameters[name].default
    if name == "samples" and scope == "stack":  # None: match_sections' count, the model's default
        assert default is None
        assert inspect.signature(correspondence.match_sections).parameters["count"].default == 128
        assert OPTIONS[name].default == 128
    elif name == "method":
        assert default == "default" == OPTIONS[name].default
    else:
        assert default == OPTIONS[name].default, name


@pytest.mark.parametrize(("scope", "name"), [(s, o.name) for s in ENTRY for o in _core_options(s)
                                             if o.name != "robust"])
def test_the_core_entry_point_refuses_a_bad_value_with_the_models_message(scope, name):
    if scope == "pair":
        call = lambda: register(FIXED, MOVING, **{name: BAD[name]})  # noqa: E731
    else:
        call = lambda: register_stack(STACK, **{name: BAD[name]})  # noqa: E731
    with pytest.raises(ValueError, match=" must be ") as raised:
        call()
    assert str(raised.value) == model_message(name, BAD[name], scope=scope)


def model_message(name, value, spelled=None, scope="stack"):
    """The options model's refusal of ``value`` (one pair takes fewer methods)."""
    narrower = {"choices": PAIR_METHODS} if (scope, name) == ("pair", "method") else {}
    with pytest.raises(ValueError, match=" must be ") as raised:
        OPTIONS[name].check(value, spelled, **narrower)
    return str(raised.value)


def test_the_choices_the_core_declares_are_the_models():
    assert tuple(sectiontps.METHODS) == PAIR_METHODS
    assert OPTIONS["method"].choices == stack.STACK_METHODS
    assert OPTIONS["drift"].choices == stack.DRIFT_MODES
    assert OPTIONS["alignment"].choices == stack.ALIGNMENTS
    assert OPTIONS["anchor"].choices == registration.ANCHORS
    assert OPTIONS["rigid"].choices == registration.RIGID_SOURCES
    assert (*tps.LINEAR_PARTS, "auto") == OPTIONS["linear"].choices
    assert OPTIONS["samples"].high == correspondence.MAX_COUNT
    for preset in sectiontps.METHODS.values():  # every preset a valid value of each option
        assert set(preset) == set(registration.PRESET_OPTIONS)
        for name, value in preset.items():
            assert OPTIONS[name].check(value) == value


def test_the_spellings_of_each_layer():
    assert [vtk_name(n) for n in ("smoothing", "drift_sigma", "max_rotation", "drop_suspects")] == [
        "Smoothing", "DriftSigma", "MaxRotation", "DropSuspects"]
    assert [cli_flag(n) for n in ("smoothing", "drift_sigma", "drop_suspects")] == [
        "--smoothing", "--drift-sigma", "--drop-suspects"]
    assert check_option("max_rotation", 45) == 45.0
    assert check_option("samples", 64.0) == 64
    assert check_option("reference", np.int64(2)) == 2
    assert check_option("compression", (1.0, 30)) is None  # factor 1: no correction


# ---- one meaning per word ---------------------------------------------------------------


def test_robust_is_only_the_tukey_fit_and_the_old_spelling_names_the_new_one():
    new, _ = RENAMED["robust"]
    assert new == "drop_suspects"
    with pytest.raises(TypeError, match="robust was renamed drop_suspects: drop the landmarks"):
        register(FIXED, MOVING, robust=True)
    with pytest.raises(TypeError, match="robust was renamed drop_suspects"):
        register_stack(STACK, robust=True)
    with pytest.raises(TypeError, match="unexpected keyword argument 'smothing'"):
        register(FIXED, MOVING, smothing=1.0)
    dropped = register(FIXED, MOVING, drop_suspects=True)
    assert dropped.options["drop_suspects"] is True
    # robust keeps its one meaning: the Tukey-biweight fit of Procrustes (and rigid="robust")
    tukey = register_stack(STACK, method="procrustes", robust=True)
    assert [round(t.angle_deg, 6) for t in tukey.transforms] == [3.0, 0.0, 5.0]  # turns of 0, 3, -2


def test_anchor_spline_with_the_robust_rigid_part_is_refused():
    with pytest.raises(ValueError, match="anchor='spline' with rigid='robust' is refused"):
        register(FIXED, MOVING, anchor="spline")  # the default method's rigid part is robust
    with pytest.raises(ValueError, match="anchor='spline' with rigid='robust' is refused"):
        register_stack(STACK, anchor="spline")
    assert register(FIXED, MOVING, anchor="spline", rigid="spline").options["anchor"] == "spline"


@pytest.mark.parametrize(
    ("options", "error", "words"),
    [
        ({"method": "procrustes", "linear": "affine"}, ValueError,
         "linear does not apply to method='procrustes'"),
        ({"method": "procrustes", "smoothing": 0.5}, ValueError,
         "smoothing does not apply to method='procrustes'"),
        ({"method": "paper", "scaling": True}, ValueError,
         "scaling applies only to method='procrustes'"),
        ({"center": (0.0, 0.0)}, ValueError, "center cannot be given to a stack"),
        ({"method": "procrustes", "center": (0.0, 0.0)}, ValueError, "center cannot be given"),
        ({"labels": ["a"]}, TypeError, "unknown registration option 'labels'"),
        ({"samples": 32, "match_options": {"count": 64}}, ValueError,
         r"samples and match_options\['count'\] say the same thing"),
    ],
)
def test_what_a_stack_hands_every_pair_is_checked_at_entry(options, error, words):
    with pytest.raises(error, match=words):
        register_stack(STACK, **options)


def test_samples_and_max_rotation_are_the_matchings_count_and_max_rotation():
    named = register_stack(STACK, samples=64, max_rotation=30)
    mapped = register_stack(STACK, match_options={"count": 64, "max_rotation": 30})
    for a, b in zip(named.transforms, mapped.transforms, strict=True):
        np.testing.assert_array_equal(a.matrix, b.matrix)


def test_linear_auto_reports_each_decision_under_its_own_name():
    """On noisy ellipses ``linear_used`` is the linear part of the spline returned, ``rigid_linear_used``
    the model of the rigid part's robust fit (issue 14: one name, one meaning)."""
    rng = np.random.default_rng(14)
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    kinds, rigid_kinds = set(), set()
    for _ in range(200):
        a, b = rng.uniform(20, 60, 2)
        fixed = np.column_stack([a * np.cos(t), b * np.sin(t)])
        stretch = np.diag([1.0, rng.uniform(0.8, 1.0)])
        moving = fixed @ stretch + rng.normal(0, 0.6, fixed.shape)
        reg = register(fixed, moving)
        used, rigid_used = reg.options["linear_used"], reg.options["rigid_linear_used"]
        kinds.add(used)
        rigid_kinds.add(rigid_used)
        splines_kind = "similarity" if anisotropy(reg.tps.linear) < 1e-9 else "affine"
        assert used == splines_kind
        assert reg.options["linear"] == "auto"
        robust = robust_linear_fit(fixed, moving, "auto")
        assert rigid_used == robust.model
        np.testing.assert_allclose(reg.similarity.angle_deg, nearest_rotation_deg(robust.linear), atol=1e-9)
    assert kinds == rigid_kinds == {"similarity", "affine"}  # both answers of both decisions on this set
    assert kinds == {"similarity", "affine"}  # both decisions taken on this set


def test_drift_sigma_without_the_trend_is_said_to_do_nothing():
    """``drift_sigma`` is the width of ``drift="trend"``'s filter: given with another drift, a warning says
    it has no effect (the tester's ``--drift-sigma 5`` without ``--drift trend`` was silently ignored)."""
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    outline = np.column_stack([10 * np.cos(t) + np.cos(3 * t), 7 * np.sin(t)])
    sections = [(float(z), outline + z) for z in range(3)]
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        register_stack(sections, drift_sigma=3.0, method="procrustes")
        register_stack(sections, drift_sigma=3.0, drift="trend", method="procrustes")
    said = [str(w.message) for w in caught if "drift_sigma" in str(w.message)]
    assert said == ["drift_sigma=3 has no effect with drift='none' (it is the width of the filter of "
                    "drift='trend')"]
