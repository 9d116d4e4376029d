"""Suite-wide fixtures: any unexpected VTK error or warning fails the test.

As in pyvista's own suite, VTK's output window is replaced during every test
by a string window whose ``ErrorEvent`` / ``WarningEvent`` are recorded; a
test fails if anything was recorded outside an ``expect_vtk_error`` /
``expect_vtk_warning`` block. A test that provokes an error on purpose says
so::

    def test_missing_array(expect_vtk_error):
        with expect_vtk_error("no point array 'LandmarkId'"):
            assert not algorithm.Update()

VTK is only touched when it is already imported (by the test module), so
the core's tests run, and prove the core imports no VTK, without it.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from dataclasses import dataclass

import pytest

try:
    from hypothesis import settings
except ImportError:  # the hosts' Pythons may lack hypothesis; their tests skip
    settings = None
else:
    # Every run, local or CI, tries the same examples (a seed from each test's
    # own code, no example database), so a failure seen anywhere is seen
    # everywhere and replays; "ci" is the same profile under the name CI asks for.
    _FIXED = {"derandomize": True, "deadline": None, "print_blob": True}
    settings.register_profile("sectiontps", **_FIXED)
    settings.register_profile("ci", **_FIXED)
    # The nightly-style search: fresh random examples each run, NIGHTLY_FACTOR
    # times each test's own budget (see pytest_collection_modifyitems);
    # chosen by SECTIONTPS_HYPOTHESIS_PROFILE=nightly or --hypothesis-profile=nightly.
    settings.register_profile("nightly", max_examples=1000, deadline=None, print_blob=True)
    _PROFILE = os.environ.get("SECTIONTPS_HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "sectiontps")
    settings.load_profile(_PROFILE)

#: Under the "nightly" profile each property test runs this many times its own
#: ``max_examples`` (at least the profile's 1000).
NIGHTLY_FACTOR = 20


def pytest_collection_modifyitems(config, items):
    """Under the "nightly" profile, scale every property test's own example budget.

    A test's ``@settings(max_examples=...)`` takes precedence over any profile,
    so without this the nightly profile would change only the tests that set
    no budget of their own.
    """
    # (--hypothesis-profile overrides the variable; old hypothesis has no
    # settings.get_current_profile_name, so the name is read here.)
    if settings is None or (config.getoption("hypothesis_profile", None) or _PROFILE) != "nightly":
        return
    nightly = settings.get_profile("nightly")
    scaled = set()
    for item in items:
        test = getattr(item, "obj", None)
        own = getattr(test, "_hypothesis_internal_use_settings", None)
        if own is None or id(test) in scaled:
            continue
        scaled.add(id(test))
        budget = max(own.max_examples * NIGHTLY_FACTOR, nightly.max_examples)
        test._hypothesis_internal_use_settings = settings(own, max_examples=budget, derandomize=False)


# Scripts that pvbatch / ParaView's GUI run (their main() runs on import):
# not test modules, and not importable as doctest modules.
collect_ignore = ["hosts/pv_script.py", "hosts/pv_gui_script.py"]

# Without a display VTK tries X first and warns "bad X server connection"
# before falling back to EGL; ask for EGL at once (only before any window).
if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                             or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


class _VtkMessages:
    """Records VTK errors and warnings sent to the output window."""

    def __init__(self):
        from vtkmodules.vtkCommonCore import (
            VTK_STRING,
            vtkCommand,
            vtkOutputWindow,
            vtkStringOutputWindow,
        )

        self.unexpected: list[str] = []
        self._expecting: list[list[str]] | None = None

        def on_message(window, event, text):
            if self._expecting is not None:
                self._expecting.append([event, text.strip()])
            else:
                self.unexpected.append(f"{event}: {text.strip()}")

        on_message.CallDataType = VTK_STRING
        self._window = vtkStringOutputWindow()
        self._window.AddObserver(vtkCommand.ErrorEvent, on_message)
        self._window.AddObserver(vtkCommand.WarningEvent, on_message)
        self._previous = vtkOutputWindow.GetInstance()
        self._output_window = vtkOutputWindow
        vtkOutputWindow.SetInstance(self._window)

    def close(self):
        self._output_window.SetInstance(self._previous)

    @contextlib.contextmanager
    def expect(self, event: str, patterns: tuple[str, ...]):
        outer, self._expecting = self._expecting, []
        try:
            yield self._expecting
        finally:
            caught, self._expecting = self._expecting, outer
        wanted = [text for kind, text in caught if kind == event]
        others = [f"{kind}: {text}" for kind, text in caught if kind != event]
        self.unexpected.extend(others)
        if not wanted:
            pytest.fail(f"expected a VTK {event} containing {patterns!r}, none was emitted")
        for pattern in patterns:
            if not any(pattern in text for text in wanted):
                pytest.fail(f"no VTK {event} contains {pattern!r}; got:\n" + "\n".join(wanted))


@pytest.fixture(autouse=True)
def _fail_on_vtk_messages(request):
    """Fail the test on any VTK error or warning it did not declare."""
    if "vtkmodules.vtkCommonCore" not in sys.modules:
        request.node.stash[_MESSAGES] = None
        yield
        return
    messages = _VtkMessages()
    request.node.stash[_MESSAGES] = messages
    try:
        yield
    finally:
        messages.close()
    unexpected = messages.unexpected
    if request.node.get_closest_marker("vtk_warnings_expected"):  # a script shows them to its user
        unexpected = [m for m in unexpected if not m.startswith("WarningEvent")]
    if unexpected:
        pytest.fail("unexpected VTK output:\n" + "\n".join(unexpected))


_MESSAGES = pytest.StashKey()


def _expecting(request, event):
    messages = request.node.stash[_MESSAGES]
    if messages is None:
        pytest.fail("VTK was not imported when the test started; import it in the test module")

    def expect(*patterns: str):
        """Context manager: the block must emit a VTK `event` containing each pattern."""
        return messages.expect(event, patterns)

    return expect


@pytest.fixture
def expect_vtk_error(request, _fail_on_vtk_messages):
    """``with expect_vtk_error("pattern", ...):`` the block must emit such VTK errors."""
    return _expecting(request, "ErrorEvent")


@pytest.fixture
def expect_vtk_warning(request, _fail_on_vtk_messages):
    """``with expect_vtk_warning("pattern", ...):`` the block must emit such VTK warnings."""
    return _expecting(request, "WarningEvent")


# ---- the command line in this process ----------------------------------------------------


@dataclass(frozen=True)
class CliRun:
    """One run of the command line: its arguments, exit code and what it printed.

    The fields ``subprocess.CompletedProcess`` has, so a test reads either alike.
    """

    args: list[str]
    returncode: int
    stdout: str
    stderr: str


@contextlib.contextmanager
def _working_directory(folder):
    previous = os.getcwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(previous)


def run_cli_in_process(*args, cwd=None) -> CliRun:
    """Run ``sectiontps ARGS`` as the console script does, in this process.

    The console script is ``sys.exit(sectiontps.app.cli.main())``: the exit
    code is what ``main`` returns (or what argparse exits with), stdout and
    stderr are what it prints. Unlike a new process it does not import VTK
    again (seconds each run); an exception ``main`` does not turn into an exit
    code fails the test with its traceback, and a VTK error or warning fails it
    through ``_fail_on_vtk_messages``. What only a real process shows (the
    installed script, signals, another run holding the folder) is tested
    with ``subprocess``.
    """
    from sectiontps.app.cli import main

    argv = [str(a) for a in args]
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(_working_directory(cwd))
        stack.enter_context(contextlib.redirect_stdout(stdout))
        stack.enter_context(contextlib.redirect_stderr(stderr))
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: --help, usage errors
            code = 0 if exc.code is None else exc.code
    return CliRun(argv, code, stdout.getvalue(), stderr.getvalue())


@pytest.fixture(scope="session")
def sectiontps_cli():
    """``sectiontps_cli("register", fixed, moving, "-o", out)``: the command line run in this process.

    Returns a :class:`CliRun` (``returncode``, ``stdout``, ``stderr``); see
    :func:`run_cli_in_process`. Session-scoped so that module-scoped fixtures
    can share one run between the tests that read its outputs.
    """
    return run_cli_in_process


@pytest.fixture(scope="session")
def demo_reconstruction(tmp_path_factory, sectiontps_cli):
    """``sectiontps reconstruct -o OUT`` on the bundled demo (pictures too), run once: ``(CliRun, OUT)``.

    The README's first command, shared by the tests that read its outputs.
    Any VTK error or warning during the run fails them, as in a test.
    """
    pytest.importorskip("pyvista", reason="the command line runs the VTK layer")
    out = tmp_path_factory.mktemp("demo") / "out"
    messages = _VtkMessages()
    try:
        done = sectiontps_cli("reconstruct", "-o", out)
    finally:
        messages.close()
    if messages.unexpected:
        pytest.fail("unexpected VTK output:\n" + "\n".join(messages.unexpected))
    return done, out
