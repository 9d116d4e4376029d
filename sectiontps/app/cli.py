"""The command line: ``sectiontps register``, ``sectiontps reconstruct`` and ``sectiontps resample``.

The top of the stack: it reads files, runs the VTK filters of
:mod:`sectiontps.filters` and writes aligned sections, surfaces, tables and
pictures. VTK and pyvista are imported only when a command runs, so
``import sectiontps`` stays free of them.

Exit codes: 0 success, 1 the work failed (bad file content, a registration
that cannot be done), 2 usage (bad arguments, missing or wrong input paths,
an output folder that cannot be written, is not empty or is in use), 130
interrupted (Ctrl-C), 143 terminated (SIGTERM); docs/errors.md lists every
bad input tried. Outputs are all-or-nothing (:class:`_Output`).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import math
import multiprocessing
import os
import re
import shutil
import signal
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from ..options import OPTIONS, PAIR_METHODS, RENAMED, check_option, cli_flag, vtk_name
from ..registration import check_pair_options

USAGE, FAILED, INTERRUPTED = 2, 1, 130
LANDMARK_SUFFIXES = (".mrk.json", ".fcsv")
DEFAULT_LANDMARKS = "LandmarkId"


class UsageError(Exception):
    """A mistake on the command line (exit code 2)."""


def main(argv=None) -> int:
    """Run the command line; return the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return USAGE
    try:
        return args.run(args)
    except KeyboardInterrupt:
        print(f"\nsectiontps {args.command}: interrupted", file=sys.stderr)
        return INTERRUPTED
    except UsageError as exc:
        print(f"sectiontps {args.command}: error: {exc}", file=sys.stderr)
        return USAGE
    except (ValueError, TypeError, OSError) as exc:
        print(f"sectiontps {args.command}: failed: {exc}", file=sys.stderr)
        return FAILED


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sectiontps",
        description="Register serial sections with a similarity-constrained thin-plate spline "
        "(Castanho & Tozzi 1997) and reconstruct them in 3D.",
    )
    sub = parser.add_subparsers(dest="command")
    _add_register(sub)
    _add_reconstruct(sub)
    _add_resample(sub)
    return parser


def _add_register(sub) -> None:
    """``sectiontps register``: its flags and help."""
    reg = sub.add_parser(
        "register",
        help="register one moving section onto a fixed one",
        description="Register MOVING onto FIXED. Each is a contour polydata (.vtp/.vtk) with an "
        "integer landmark-id point array, or a Slicer landmark list (.mrk.json/.fcsv, matched by "
        "label). Writes aligned.vtp, glyphs.vtp, parameters.json, registration.png, rigid.tfm "
        "and displacement.mha into OUT.",
    )
    reg.add_argument("fixed", type=Path, help="the fixed (reference) section")
    reg.add_argument("moving", type=Path, help="the moving section")
    _registration_options(reg, PAIR_METHODS)
    reg.add_argument("--landmarks", metavar="ARRAY",
                     help="landmark-id point array name (default: LandmarkId; when neither "
                     "section has it, landmark pairs are found by matching the contours)")
    reg.add_argument("--pair-by-order", action="store_true",
                     help="pair point i of FIXED with point i of MOVING, ignoring landmark arrays")
    reg.add_argument("--max-rotation", metavar="DEG",
                     help="without landmark ids: the largest turn of MOVING against FIXED, in "
                     "(0, 180] degrees, that matching the contours considers (default: any)")
    reg.add_argument("--glyphs", choices=("landmarks", "contour", "grid"), default="grid",
                     help="where to sample the deformation field (default: grid)")
    reg.add_argument("--field-spacing", type=float, default=0.0,
                     help="grid step of displacement.mha (default: 1/100 of the section's size)")
    reg.set_defaults(run=_run_register)


def _add_reconstruct(sub) -> None:
    """``sectiontps reconstruct``: its flags and help."""
    rec = sub.add_parser(
        "reconstruct",
        help="align a stack of sections and loft it into a 3D surface",
        description="Align STACK (default: the bundled frog demo) and loft it into a closed "
        "surface. STACK is a .vtm, a folder of .vtp sections, a RECONSTRUCT series (.ser) or a "
        "PyReconstruct .jser.",
    )
    rec.add_argument("stack", nargs="?", type=Path, help="the stack (default: bundled demo)")
    _registration_options(rec, OPTIONS["method"].choices)
    rec.add_argument("--reference", default="middle",
                     help="reference section: 'middle' or a section index (default: middle)")
    rec.add_argument("--drift", default="none", metavar=_choices("drift"),
                     help="'trend' keeps the stack's large-scale shape and removes only "
                     "section-to-section jitter (default: none)")
    rec.add_argument("--drift-sigma", metavar="Z",
                     help="width of the drift filter of --drift trend, in z units (default: five "
                     "section spacings)")
    rec.add_argument("--samples", metavar="N",
                     help="matching: samples on the longest structure of a section, in [8, 4096] "
                     "(default: 128)")
    rec.add_argument("--spacing", metavar="Z",
                     help="the sections' z-spacing, section k at z = k x Z (default: z from the "
                     "points)")
    rec.add_argument("--landmarks", metavar="ARRAY",
                     help="point array of hand landmark ids (default: LandmarkId, where present)")
    rec.add_argument("--loft", choices=("implicit", "ruled"), default="implicit",
                     help="surface method (default: implicit)")
    rec.add_argument("--jobs", type=int, default=None,
                     help="processes for the pairwise registrations (default: one per core "
                     "this process may use, at most one per pair of neighbours)")
    rec.add_argument("--max-rotation", metavar="DEG",
                     help="the largest turn of a section against its neighbour that the "
                     "mounting allows, in (0, 180] degrees: answers turning further are not "
                     "considered. Sections each laid within +-M degrees of upright may turn "
                     "by up to 2M against their neighbour (default: any turn; 10 with "
                     "--alignment refine, a correction of the stored alignment)")
    rec.add_argument("--compression", type=float, metavar="FACTOR",
                     help="measured microtome compression, section height / block face height "
                     "in (0, 1] (1: no correction), undone along --cutting-direction in the "
                     "aligned stack (default on the bundled demo: its nominal values)")
    rec.add_argument("--cutting-direction", type=float, metavar="DEG",
                     help="cutting direction in the reference section's frame (the aligned "
                     "output; with --references, theirs), degrees from the x axis")
    rec.add_argument("--alignment", metavar=_choices("alignment") + "|NAME",
                     help="where the alignment comes from: 'stored' (the default for a series: "
                     "as its authors aligned it, nothing registered; a NAME is short for "
                     "'stored --stored-alignment NAME'), 'auto' (registered from the "
                     "traces; the default for .vtm and .vtp stacks) or 'refine' (the stored "
                     "alignment corrected where the traces determine it); with auto and "
                     "refine a series is also written back: a copy in OUT with the result "
                     "as a new alignment, 'sectiontps' (or 'sectiontps-2', ... when the series "
                     "has that name already)")
    rec.add_argument("--stored-alignment", metavar="NAME",
                     help="which named alignment of a PyReconstruct .jser is the stored one that "
                     "--alignment stored places the sections by and refine corrects (default: "
                     "the series' current alignment)")
    rec.add_argument("--references", type=Path, metavar="STACK",
                     help="the sections' outlines in a frame that did not move (block-face "
                     "photographs), in any form STACK takes: a section with one at its z is "
                     "registered onto it instead of onto its neighbour, the others onto their "
                     "neighbours towards the nearest such section (needs --drift none)")
    _image_options(rec, "with the alignment found, beside the surfaces (default: a series' own "
                   "images when they exist; the bundled demo's stain images on the demo)")
    rec.set_defaults(run=_run_reconstruct)


def _add_resample(sub) -> None:
    """``sectiontps resample``: its flags and help."""
    res = sub.add_parser(
        "resample",
        help="resample section images with an alignment already computed into a volume",
        description="Resample the section images into one aligned volume with the alignment "
        "TRANSFORMS holds: the output folder of 'sectiontps reconstruct' (or its aligned.vtm or "
        "sections.csv), or a RECONSTRUCT/PyReconstruct series (its stored alignment). Writes "
        "volume.nrrd, volume.png and summary.json into OUT.",
    )
    res.add_argument("transforms", type=Path, metavar="STACK_OR_TABLE",
                     help="what 'sectiontps reconstruct' wrote (OUT, OUT/aligned.vtm, "
                     "OUT/sections.csv) or a series (.ser, .jser)")
    res.add_argument("-o", "--output", type=Path, required=True,
                     help="output folder (new or empty; written all at once, on success only)")
    res.add_argument("--overwrite", action="store_true",
                     help="replace an existing output folder as a whole")
    _image_options(res, "(default: a series' own images)")
    res.add_argument("--max-memory", metavar="SIZE",
                     help="memory the volume may take, e.g. 500M, 8G: a larger volume is refused "
                     "before any work (default: half of this machine's memory)")
    res.add_argument("--no-png", action="store_true", help="skip the picture")
    res.add_argument("--quiet", action="store_true",
                     help="no summary (warnings are still printed, on stderr)")
    res.set_defaults(run=_run_resample)


def _image_options(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument("--images", type=Path, metavar="DIR",
                   help="a folder of section images (PNG, TIFF, JPEG; named as the sections, or one "
                   "per section in stack order; pixel size and origin from its images.json or the "
                   "files) resampled into OUT/volume.nrrd and pictured in OUT/volume.png " + default)
    p.add_argument("--labels", action=argparse.BooleanOptionalAction, default=None,
                   help="the images are label maps: resampled nearest, never blended (default: "
                   "as images.json says, else integer images of at most 64 values)")
    p.add_argument("--image-transform", choices=("rigid", "deformation"), default=None,
                   help="what the images are pulled through: each section's alignment (rigid, with its "
                   "compression undone; a series' stored alignment as stored), or also the pairwise "
                   "splines of the registration composed towards the reference, which unbends a "
                   "deformed section (needs the aligned.vtm of reconstruct; default: rigid)")
    p.add_argument("--pixel-size", type=float, metavar="SIZE",
                   help="the images' pixel size, in the stack's units (default: images.json's, "
                   "else the files' own; needed when they differ)")


def _choices(name: str, choices=None) -> str:
    """An option's choices as argparse shows them: ``{none,trend}`` (the model checks them)."""
    return "{" + ",".join(choices or OPTIONS[name].choices) + "}"


class _Renamed(argparse.Action):
    """An old flag (:data:`sectiontps.options.RENAMED`): a usage error naming the new one."""

    def __call__(self, parser, namespace, values, option_string=None):
        old = self.dest
        new, meaning = RENAMED[old]
        parser.error(f"{cli_flag(old)} was renamed {cli_flag(new)}: {meaning}")


def _registration_options(p: argparse.ArgumentParser, methods) -> None:
    """The options of every pair's fit; their values are checked by the options model after parsing."""
    p.add_argument("-o", "--output", type=Path, required=True,
                   help="output folder (new or empty; written all at once, on success only)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing output folder as a whole")
    p.add_argument("--method", default="default", metavar=_choices("method", methods),
                   help="option preset; 'paper' is Castanho & Tozzi as published"
                   + ("; 'procrustes' least-squares rigid fits (no spline)" if "procrustes" in methods
                      else ""))
    p.set_defaults(methods=tuple(methods))
    p.add_argument("--linear", metavar=_choices("linear"), help="linear part (default: from --method)")
    p.add_argument("--smoothing", help="lambda >= 0 or 'auto' (default: from --method)")
    p.add_argument("--anchor", metavar=_choices("anchor"),
                   help="translation anchor (default: from --method; 'spline' needs --rigid spline)")
    p.add_argument("--rigid", metavar=_choices("rigid"),
                   help="rigid part from the spline's linear part (the paper) or a robust "
                   "(Tukey-biweight) fit (default: from --method)")
    p.add_argument("--drop-suspects", action=argparse.BooleanOptionalAction, default=None,
                   help="drop landmarks flagged by the leave-one-out energy test (default: from "
                   "--method)")
    p.add_argument("--robust", "--no-robust", dest="robust", action=_Renamed, nargs=0,
                   help=argparse.SUPPRESS)
    p.add_argument("--max-memory", metavar="SIZE",
                   help="memory the run may plan to use, e.g. 500M, 8G: a grid or a number of "
                   "processes that would need more is refused before any work (default: half "
                   "of this machine's memory)")
    p.add_argument("--no-png", action="store_true", help="skip the pictures")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar or summary (warnings are still printed, on stderr)")


def _flag_value(args, name: str, **kwargs):
    """Flag ``--name``'s value checked by the options model (its words), None when left out.

    A number's text is read as a number first (an integer for an integer
    option); text that is none stays as written, for the model to refuse.
    """
    value = getattr(args, name)
    if value is None:
        return None
    option = OPTIONS[name]
    if isinstance(value, str) and option.kind in ("number", "integer", "number_or_auto", "reference"):
        value = _parsed_number(value, integer=option.kind in ("integer", "reference"))
    try:
        return check_option(name, value, cli_flag(name), **kwargs)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _parsed_number(text: str, *, integer: bool):
    """``text`` as an int (or float), else the text itself."""
    try:
        return int(text)
    except ValueError:
        if integer:
            return text
    try:
        return float(text)
    except ValueError:
        return text


def _register_options(args) -> dict:
    """The options of every pair's fit from the flags, checked by the options model."""
    options = {"method": _flag_value(args, "method", choices=args.methods)}
    for name in ("linear", "smoothing", "anchor", "drop_suspects", "rigid"):
        options[name] = _flag_value(args, name)
    chosen = {name: value for name, value in options.items() if name != "method" and value is not None}
    try:  # what does not go together, refused in the core's words (linear with procrustes...)
        check_pair_options(options["method"], chosen, args.methods)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return options


# --------------------------------------------------------------------------
# Sizes the user controls: checked against a memory budget before any work

#: Bytes per point of displacement.mha while it is computed and written
#: (grid, warped points, displacement, file buffer; measured: 93 at 10^6 points).
FIELD_BYTES = 128
#: Bytes of one worker process of the pairwise registrations (measured: 245 MB resident).
WORKER_BYTES = 256 * 2**20
_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def _memory_budget(args) -> int:
    """``--max-memory`` in bytes; by default half of the machine's physical memory."""
    if args.max_memory is None:
        try:
            return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
        except (ValueError, OSError, AttributeError):  # not on every platform
            return 4 * 2**30
    import re

    found = re.fullmatch(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*([KMGT]?)(?:i?B)?\s*", args.max_memory,
                         re.IGNORECASE)
    value = float(found.group(1)) * _UNITS[found.group(2).upper()] if found else 0.0
    if value < 2**20:
        msg = (f"--max-memory must be a size of at least 1M, with a unit K, M, G or T "
               f"(e.g. 500M, 8G), got {args.max_memory!r}")
        raise UsageError(msg)
    return int(value)


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"  # pragma: no cover


def _check_memory(budget: int, count: float, each: int, what: str, lower: str) -> None:
    """Refuse, before any work, `count` items of `each` bytes that exceed `budget`.

    `what` names them, with ``{count}`` where their number goes.
    """
    need = float(count) * each
    if need <= budget:
        return
    if not math.isfinite(need):
        amount, memory = "more than 1e300", "more memory than any machine has"
    else:
        amount = f"{count:,.0f}" if count < 1e15 else f"{count:.3g}"
        memory = f"about {_size(need)} of memory"
    msg = (f"{what.format(count=amount)} would need {memory}, more than the budget of "
           f"{_size(budget)}; use {lower}, or raise --max-memory")
    raise UsageError(msg)


# --------------------------------------------------------------------------
# Output folders: checked before any work, filled all at once


class _Output:
    """An output folder filled all at once, or not at all.

    Files are written into a hidden staging folder beside OUT, which is
    renamed to OUT when the work succeeded (replacing an empty OUT, or, with
    ``overwrite``, the old OUT as a whole) and removed otherwise. A lock file
    beside OUT keeps a second run off it meanwhile; staging folders that a
    killed run left behind are removed, and said so, by the next run.
    """

    def __init__(self, folder: Path, *, overwrite: bool = False, inputs=()):
        self.folder = folder
        self.target = folder.resolve()
        self._lock = None
        self._created: list[Path] = []
        self.staging = None
        try:
            self._check(overwrite, inputs)
            parent = self.target.parent
            missing = [p for p in (parent, *parent.parents) if not p.exists()]
            parent.mkdir(parents=True, exist_ok=True)
            self._created = missing  # deepest first, to be removed again if nothing is written
            self._take_lock()
            if self._remove_leftovers():
                self._check(overwrite, inputs)  # a restored earlier output is not replaced unasked
            self.staging = Path(tempfile.mkdtemp(prefix=self._hidden("staging-"), dir=parent))
            mask = os.umask(0)
            os.umask(mask)
            self.staging.chmod(0o777 & ~mask)  # mkdtemp's 0o700 would become OUT's mode
        except OSError as exc:
            self.discard()
            msg = f"output folder {folder} cannot be written ({exc.strerror or exc})"
            raise UsageError(msg) from exc
        except BaseException:
            self.discard()
            raise

    def _hidden(self, kind: str) -> str:
        return f".{self.target.name}.sectiontps-{kind}"

    def _check(self, overwrite: bool, inputs) -> None:
        target, folder = self.target, self.folder
        if target.exists() and not target.is_dir():
            msg = f"output folder {folder} is a file, not a folder"
            raise UsageError(msg)
        blocking = [p for p in target.parents if p.exists() and not p.is_dir()]
        if blocking:
            msg = f"output folder {folder} cannot be written: {blocking[0]} is a file, not a folder"
            raise UsageError(msg)
        entries = sorted(p.name for p in target.iterdir()) if target.is_dir() else []
        if entries and not overwrite:
            listed = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
            msg = (f"output folder {folder} is not empty ({len(entries)} entries: {listed}); "
                   "choose a new folder, or pass --overwrite to replace it as a whole")
            raise UsageError(msg)
        if not entries:
            return
        guarded = [Path.home(), Path.cwd(), *(Path(p).resolve() for p in inputs if p is not None)]
        for path in guarded:
            path = path.resolve()
            if path == target or target in path.parents:
                msg = (f"--overwrite would delete {path}, which is inside the output folder "
                       f"{folder}; choose another output folder")
                raise UsageError(msg)

    def _take_lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # Windows: no POSIX locks; runs are not kept apart there
            return
        path = self.target.parent / self._hidden("lock")
        while True:
            handle = path.open("a+")
            try:
                # a POSIX lock, not flock: forked workers do not inherit it, so it ends
                # with this process even if they outlive it
                fcntl.lockf(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno not in (errno.EACCES, errno.EAGAIN):
                    raise
                handle.seek(0)
                owner = handle.read().strip() or "unknown"
                handle.close()
                msg = (f"output folder {self.folder} is in use by another sectiontps run "
                       f"(process {owner}); wait for it to end or choose another folder")
                raise UsageError(msg) from None
            # a run that just ended may have removed the file we opened: lock the one on disk
            if path.exists() and os.stat(path).st_ino == os.fstat(handle.fileno()).st_ino:
                break
            handle.close()
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        self._lock = (path, handle)

    def _remove_leftovers(self) -> bool:
        """Remove what killed runs left beside OUT; True if an earlier OUT was put back."""
        # only a run holding the lock writes staging folders: these are of runs that were killed
        parent, restored = self.target.parent, False
        for kind in ("old-", "staging-"):
            for left in sorted(parent.glob(self._hidden(kind) + "*")):
                if kind == "old-" and not self.target.exists():
                    # killed between its two renames: the earlier output goes back in place
                    left.rename(self.target)
                    print(f"sectiontps: restored {self.folder} from {left}, left by an earlier run "
                          "that was killed while replacing it", file=sys.stderr)
                    restored = True
                    continue
                shutil.rmtree(left, ignore_errors=True)
                print(f"sectiontps: removed {left}, left by an earlier run on {self.folder} that "
                      "was killed", file=sys.stderr)
        return restored

    def path(self, name: str) -> Path:
        return self.staging / name

    def commit(self) -> None:
        target = self.target
        if target.is_dir() and any(target.iterdir()):
            old = Path(tempfile.mkdtemp(prefix=self._hidden("old-"), dir=target.parent))
            old.rmdir()
            target.rename(old)  # then the new folder takes its place at once
            self.staging.rename(target)
            shutil.rmtree(old, ignore_errors=True)
        elif target.is_dir() and (target == Path.cwd() or target in Path.cwd().parents):
            for item in sorted(self.staging.iterdir()):  # keep the folder a shell is in
                item.rename(target / item.name)
            self.staging.rmdir()
        else:
            self.staging.rename(target)  # replaces an empty folder
        self.staging = None
        self._created = []
        self._release()

    def discard(self) -> None:
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
        self._release()
        for path in self._created:
            with contextlib.suppress(OSError):  # not empty: not only ours
                path.rmdir()
        self._created = []

    def _release(self) -> None:
        if self._lock is not None:
            path, handle = self._lock
            with contextlib.suppress(OSError):
                path.unlink()
            handle.close()
            self._lock = None


_STOPPING = {signal.SIGINT: ("interrupted", 130), signal.SIGTERM: ("terminated", 143)}


_FORK_HOOK: list[int] = []  # the process that registered it: os.register_at_fork cannot unregister


def _workers_die_with_this_process() -> None:
    """Make worker processes forked from here die when this process dies (Linux).

    Killed outright (SIGKILL, the out-of-memory killer), this process leaves
    its process-pool workers orphaned, computing on; they get SIGKILL instead.
    """
    if not sys.platform.startswith("linux") or os.getpid() in _FORK_HOOK:
        return
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl
    parent = os.getpid()
    pr_set_pdeathsig = 1

    def in_child() -> None:
        prctl(pr_set_pdeathsig, signal.SIGKILL)
        if os.getppid() != parent:  # died before the call
            os._exit(1)

    os.register_at_fork(after_in_child=in_child)
    _FORK_HOOK.append(parent)


def _with_output(args, work, inputs=()) -> int:
    """Run ``work(out)`` on an :class:`_Output` for ``args.output``; all-or-nothing.

    Ctrl-C (SIGINT) and SIGTERM while it runs remove the staging folder and
    end the process at once with 130 or 143: the work may be deep in a VTK
    pipeline or waiting for worker processes, where an exception would be
    turned into a filter error or wait for them.
    """
    names = ("fixed", "moving", "stack", "references", "images")
    inputs = [*(getattr(args, name, None) for name in names), *inputs]
    out = _Output(args.output, overwrite=args.overwrite, inputs=inputs)
    _workers_die_with_this_process()
    owner = os.getpid()

    def stop(signum, frame):
        if os.getpid() != owner:  # a forked worker: the main process cleans up and ends it
            os._exit(128 + signum)
        word, code = _STOPPING[signum]
        out.discard()
        for child in multiprocessing.active_children():
            child.kill()
        print(f"\nsectiontps {args.command}: {word}; nothing written to {args.output}",
              file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)

    previous = {signum: signal.signal(signum, stop) for signum in _STOPPING}
    blocked = None
    try:
        code = work(out)
        if hasattr(signal, "pthread_sigmask"):  # not on Windows
            blocked = signal.pthread_sigmask(signal.SIG_BLOCK, set(_STOPPING))  # the renames finish
        out.commit()
    except BaseException:
        out.discard()
        raise
    finally:
        # a signal held back during the commit arrives after the old handlers are back
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if blocked is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    return code


# --------------------------------------------------------------------------
# register


def _run_register(args) -> int:
    for path in (args.fixed, args.moving):
        _check_input_file(path)
    options = _register_options(args)
    if args.field_spacing < 0 or not np.isfinite(args.field_spacing):
        msg = f"--field-spacing must be >= 0, got {args.field_spacing}"
        raise UsageError(msg)
    budget = _memory_budget(args)
    pair = _read_pair(args.fixed, args.moving, args.landmarks)
    fixed, moving, _, landmarks = pair
    if not args.pair_by_order:
        _check_landmarks(fixed, moving, landmarks, args.landmarks is not None)
    bounds, spacing = _field_grid(fixed, args.field_spacing)
    nx, ny = (float(np.floor(extent / spacing)) + 1 for extent in bounds[1::2] - bounds[0::2])
    points = nx * ny  # Python floats: inf rather than an overflow for a spacing of 1e-300
    _check_memory(budget, points, FIELD_BYTES,
                  f"the displacement field displacement.mha ({{count}} points at spacing {spacing:g})",
                  "a larger --field-spacing")
    return _with_output(args, lambda out: _register(args, options, pair, out))


def _check_input_file(path: Path) -> None:
    if path.is_dir():
        msg = f"input {path} is a folder, not a section file"
        raise UsageError(msg)
    if not path.exists():
        msg = f"input file {path} does not exist"
        raise UsageError(msg)
    try:
        with path.open("rb"):
            pass
    except OSError as exc:
        msg = f"input file {path} cannot be read ({exc.strerror or exc})"
        raise UsageError(msg) from exc


def _field_grid(fixed, field_spacing: float):
    """Bounds (xmin, xmax, ymin, ymax) and step of displacement.mha: the fixed section and 10 %."""
    import pyvista as pv

    bounds = np.asarray(pv.wrap(fixed).bounds[:4], dtype=float)
    size = max(bounds[1] - bounds[0], bounds[3] - bounds[2])
    pad = 0.1 * size
    bounds += [-pad, pad, -pad, pad]
    return bounds, field_spacing or size / 100


def _register(args, options, pair, out: _Output) -> int:
    import pyvista as pv
    from vtkmodules.vtkCommonDataModel import vtkDataObject

    from ..filters import SectionRegistration, render_registration
    from ..filters.registration import table_to_dict
    from ..io import write_registration

    fixed, moving, from_ras, landmarks = pair
    algorithm = SectionRegistration()
    points = vtkDataObject.FIELD_ASSOCIATION_POINTS
    algorithm.SetInputArrayToProcess(0, 0, 0, points, landmarks)
    algorithm.SetInputArrayToProcess(1, 1, 0, points, landmarks)
    for name, value in options.items():
        if value is not None:
            getattr(algorithm, f"Set{vtk_name(name)}")(value)
    algorithm.SetGlyphSampling(args.glyphs)
    algorithm.SetPairByOrder(args.pair_by_order)
    algorithm.SetMaxRotation(_max_rotation(args) or 0.0)
    algorithm.SetInputDataObject(0, fixed)
    algorithm.SetInputDataObject(1, moving)
    _silence(algorithm)
    algorithm.update_or_raise()
    registration = algorithm.registration
    aligned = pv.wrap(algorithm.GetOutputDataObject(0))
    glyphs = pv.wrap(algorithm.GetOutputDataObject(1))
    params = table_to_dict(algorithm.GetOutputDataObject(2))
    aligned.save(out.path("aligned.vtp"))
    glyphs.save(out.path("glyphs.vtp"))
    out.path("parameters.json").write_text(json.dumps(_jsonable(params), indent=2) + "\n")
    bounds, spacing = _field_grid(fixed, args.field_spacing)
    write_registration(out.staging, registration, bounds, spacing, from_ras=from_ras)
    if not args.no_png:
        render_registration(pv.wrap(fixed), pv.wrap(moving), aligned, glyphs, params,
                            out.path("registration.png"), landmarks=landmarks)
    _print_warnings(note for note in str(params.get("Warnings", "")).split("\n") if note)
    if not args.quiet:
        _print_registration(params, out.folder)
    return 0


def _read_pair(fixed_path: Path, moving_path: Path, landmarks: str):
    """Read two sections, or two Slicer landmark lists turned into point sets."""
    kinds = [p.name.lower().endswith(LANDMARK_SUFFIXES) for p in (fixed_path, moving_path)]
    if kinds[0] != kinds[1]:
        msg = "FIXED and MOVING must both be contours (.vtp/.vtk) or both landmark lists (.mrk.json/.fcsv)"
        raise UsageError(msg)
    if kinds[0]:
        return (*_landmark_sections(fixed_path, moving_path), "LandmarkId")
    from ..filters.readers import read_polydata_file

    sections = [read_polydata_file(path) for path in (fixed_path, moving_path)]
    return sections[0], sections[1], False, landmarks or DEFAULT_LANDMARKS


def _check_landmarks(fixed, moving, name: str, named: bool) -> None:
    """A landmark array named on the command line, or on one section only, must be on both."""
    present = [name in section.point_data for section in (fixed, moving)]
    if all(present) or not (named or any(present)):
        return  # on both, or on neither: the filter matches the contours
    which, section = ("FIXED", fixed) if not present[0] else ("MOVING", moving)
    arrays = ", ".join(repr(a) for a in section.point_data) or "none"
    msg = (f"{which} has no landmark point array {name!r} (its point arrays: {arrays}); "
           "name one with --landmarks, or pass --pair-by-order to pair points by their order")
    raise UsageError(msg)


def _landmark_sections(fixed_path: Path, moving_path: Path):
    import pyvista as pv

    from ..filters.convert import string_array
    from ..io import pair_landmarks, read_landmarks

    labels, fixed, moving = pair_landmarks(*read_landmarks(fixed_path), *read_landmarks(moving_path))
    sections = []
    for pts in (fixed, moving):
        poly = pv.PolyData(np.asarray(pts, dtype=float))
        poly.point_data["LandmarkId"] = np.arange(len(pts), dtype=np.int32)
        poly.GetPointData().AddArray(string_array("Label", labels))  # any text (pyvista: ASCII only)
        sections.append(poly)
    return sections[0], sections[1], True


def _silence(algorithm) -> None:
    """Errors are raised by update_or_raise; keep VTK's copies off the terminal."""
    def ignore(obj, event):
        return None

    algorithm.AddObserver("ErrorEvent", ignore)
    algorithm.AddObserver("WarningEvent", ignore)
    algorithm.GetExecutive().AddObserver("ErrorEvent", ignore)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _print_registration(params: dict, folder: Path) -> None:
    t = np.asarray(params.get("Translation", [np.nan, np.nan]), dtype=float)
    print(f"rotation {params['RotationDeg']:.3f} deg, translation ({t[0]:.2f}, {t[1]:.2f}), "
          f"scale {params['Scale']:.4f}")
    print(f"bending energy {params['BendingEnergy']:.4g}, anisotropy {params['Anisotropy']:.3f}")
    pairs = {"contours": "found by matching the contours", "point order": "paired by point order"}
    pairing = params.get("Pairing", "")
    print(f"landmarks: {params['NumberOfLandmarks']} pairs, "
          + pairs.get(pairing, f"paired by equal ids in {pairing}"))
    print(f"written to {folder}")


# --------------------------------------------------------------------------
# reconstruct


def _run_reconstruct(args) -> int:
    from ..data import DEMO_STACK

    stack = args.stack if args.stack is not None else Path(DEMO_STACK)
    _check_stack_path(stack, f"stack {stack} does not exist")
    if args.references is not None:
        _check_stack_path(args.references, f"references {args.references} do not exist")
        if args.drift != "none":
            msg = f"--references needs --drift none (they fix the shape), got --drift {args.drift}"
            raise UsageError(msg)
    if args.jobs is not None and args.jobs < 1:
        msg = f"--jobs must be >= 1, got {args.jobs}"
        raise UsageError(msg)
    _check_memory(_memory_budget(args), args.jobs or 1, WORKER_BYTES,
                  "--jobs {count} (processes of about 256 MiB each)", "fewer --jobs")
    reference = _flag_value(args, "reference")
    if reference != "middle":
        _check_reference(stack, reference)
    options = _register_options(args)
    _flag_value(args, "drift")
    for name in ("max_rotation", "drift_sigma", "samples", "spacing", "landmarks"):
        if getattr(args, name) is not None:
            options[name] = _flag_value(args, name)
    demo = args.stack is None
    options["compression"] = _compression(args, demo, reference)
    options["references"] = args.references
    options["alignment"], options["alignment_name"] = _alignment(args, stack)
    images, notes = _stack_images(args, stack, demo)
    if options["alignment"] == "stored":
        unused = _registration_flags_given(args)
        if unused:
            notes = [*notes, (f"with the stored alignment nothing is registered: {', '.join(unused)} "
                              "had no effect (--alignment auto or refine registers the sections)")]
    return _with_output(args, lambda out: _reconstruct(args, stack, reference, options, demo, out,
                                                       images, notes))


def _registration_flags_given(args) -> list[str]:
    """The registration flags on the command line that differ from their defaults."""
    given = [f"--max-rotation {args.max_rotation}"] if args.max_rotation is not None else []
    if args.method != "default":
        given.append(f"--method {args.method}")
    for flag in ("linear", "smoothing", "anchor", "rigid", "samples", "drift_sigma"):
        if getattr(args, flag) is not None:
            given.append(f"{cli_flag(flag)} {getattr(args, flag)}")
    if args.drop_suspects is not None:
        given.append("--drop-suspects" if args.drop_suspects else "--no-drop-suspects")
    return given


def _max_rotation(args) -> float | None:
    """``--max-rotation`` checked by the options model: None (any turn) or degrees in (0, 180]."""
    return _flag_value(args, "max_rotation")


def _alignment(args, stack: Path) -> tuple[str, str | None]:
    """``(alignment, PyReconstruct alignment name or None)`` for the stack from the command line."""
    from ..filters.stack_files import is_series
    from ..stack import ALIGNMENTS

    series = args.stack is not None and is_series(stack)
    if series:
        home = (stack if stack.is_dir() else stack.parent).resolve()
        target = args.output.resolve()
        if target == home or home in target.parents:
            msg = (
                f"the output folder {args.output} is inside the series' folder {home}: "
                "choose one outside it (the series' own files are never written)"
            )
            raise UsageError(msg)
    chosen = args.alignment if args.alignment is not None else ("stored" if series else "auto")
    name = args.stored_alignment
    jser = series and stack.suffix.lower() == ".jser"
    if chosen not in ALIGNMENTS:
        if not jser:
            msg = (
                f"--alignment must be one of {', '.join(ALIGNMENTS)} (a named alignment only for a "
                f"PyReconstruct .jser series), got {chosen!r}; {_no_names(args, stack)}"
            )
            raise UsageError(msg)
        if name is not None and name != chosen:
            msg = (f"--alignment {chosen} names the stored alignment, and so does --stored-alignment "
                   f"{name}: give one (--alignment refine --stored-alignment NAME corrects a named one)")
            raise UsageError(msg)
        chosen, name = "stored", chosen
    elif name is not None:
        if not jser:
            msg = (f"--stored-alignment {name} names an alignment of a PyReconstruct .jser; "
                   f"{_no_names(args, stack)}")
            raise UsageError(msg)
        if chosen == "auto":
            msg = (f"--alignment auto registers from the traces alone: it takes no --stored-alignment "
                   f"(which names the alignment that stored and refine start from), got {name!r}")
            raise UsageError(msg)
    if name is not None:
        from ..filters.stack_files import read_series

        try:
            known = read_series(stack).alignment_names()
        except ValueError:
            known = None  # an unreadable series is the run's failure, reported there
        if known is not None and name not in known and name != "no-alignment":
            msg = f"{stack} has no alignment {name!r}; it has {', '.join(map(repr, known)) or 'none'}"
            raise UsageError(msg)
    if chosen != "auto" and not series:
        msg = (
            f"--alignment {chosen} needs a series with stored alignments (a RECONSTRUCT .ser or a "
            f"PyReconstruct .jser); {stack} has none: use --alignment auto"
        )
        raise UsageError(msg)
    if chosen != "auto":
        given = [flag for flag, value in (("--references", args.references),
                                          ("--compression", args.compression)) if value is not None]
        if args.drift != "none":
            given.append(f"--drift {args.drift}")
        if given:
            msg = f"--alignment {chosen} keeps the series' own alignment: it takes no {', '.join(given)}"
            raise UsageError(msg)
    return chosen, name


def _no_names(args, stack: Path) -> str:
    """What ``stack`` is, in words, for a named alignment it cannot have."""
    from ..filters.stack_files import is_series

    if args.stack is None:
        return "the bundled demo (a .vtm stack) stores no alignment"
    if is_series(stack):
        return f"{stack} is a RECONSTRUCT series, which stores one alignment and no names"
    kind = "a folder of .vtp sections" if stack.is_dir() else f"a {stack.suffix} stack"
    return f"{stack} is {kind}, which stores no alignment"


def _check_stack_path(path: Path, missing: str) -> None:
    """A stack path that exists and is of a kind read_stack reads, else a usage error."""
    from ..filters.stack_files import STACK_SUFFIXES

    if not path.exists():
        raise UsageError(missing)
    if path.is_dir():
        if any(path.glob("*.vtp")) or len(list(path.glob("*.ser"))) == 1:
            return
        msg = f"folder {path} holds no .vtp sections and no single .ser series"
        raise UsageError(msg)
    if path.suffix.lower() not in STACK_SUFFIXES:
        kinds = ", ".join(STACK_SUFFIXES)
        hint = " (two sections are registered with 'sectiontps register')" if (
            path.suffix.lower() in (".vtp", ".vtk")) else ""
        msg = (f"{path} is not a stack: expected a folder of .vtp sections or a {kinds} file, "
               f"got a {path.suffix or 'suffixless'} file{hint}")
        raise UsageError(msg)


def _check_reference(stack: Path, reference: int) -> None:
    """``--reference N``: a section of the stack (counted from 0, in file order) with contours."""
    from ..filters.stack_files import read_stack

    if reference < 0:
        msg = f"--reference must be 'middle' or a section index >= 0, got {reference}"
        raise UsageError(msg)
    sections = read_stack(stack)
    if reference >= sections.n_blocks:
        msg = (f"--reference {reference} is not a section of {stack}: it has "
               f"{sections.n_blocks} sections, 0 to {sections.n_blocks - 1}")
        raise UsageError(msg)
    block = sections[reference]
    if block is None or block.n_cells == 0:
        name = sections.get_block_name(reference)
        msg = (f"--reference {reference}: section {reference} ({name}) of {stack} has no "
               "contour; choose a section with contours, or 'middle'")
        raise UsageError(msg)


def _compression(args, demo: bool, reference) -> tuple[float, float] | None:
    """(factor, direction) from the command line; on the demo its nominal values fill the gaps."""
    factor, direction = args.compression, args.cutting_direction
    if demo and (factor is None or direction is None):
        from .reconstruction import demo_compression

        try:  # the references are in the block's frame, the aligned output in the reference section's
            nominal = demo_compression(reference, block_frame=args.references is not None)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        filled = []
        if factor is None:
            factor = nominal["factor"]
            filled.append(nominal["factor_source"])
        if direction is None:
            direction = nominal["direction"]
            filled.append(nominal["direction_source"])
        if not args.quiet and factor != 1.0:
            print(f"the demo: using its nominal {' and '.join(filled)}, as a user enters their "
                  "measured compression (--compression 1 turns the correction off)")
    if factor is None and direction is None:
        return None
    if factor is None or direction is None:
        given, missing = ("--compression", "--cutting-direction") if direction is None else (
            "--cutting-direction", "--compression")
        msg = f"{given} needs {missing}"
        raise UsageError(msg)
    if not np.isfinite(direction):
        msg = f"--cutting-direction must be a finite angle in degrees, got {direction!r}"
        raise UsageError(msg)
    if not (np.isfinite(factor) and 0.0 < factor <= 1.0):  # the options model's words
        raise UsageError(OPTIONS["compression"].message(factor, "--compression"))
    return check_option("compression", (factor, direction))


def _reconstruct(args, stack: Path, reference, options, demo: bool, out: _Output, images=None,
                 notes=()) -> int:
    from .reconstruction import run_reconstruction

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = run_reconstruction(
            stack, out.staging, reference=reference, drift=args.drift, loft=args.loft,
            jobs=args.jobs, pictures=not args.no_png, progress_bar=not args.quiet,
            demo_truth=demo, **options,
        )
        for note in notes:
            warnings.warn(note, UserWarning, stacklevel=1)
        if images is not None:
            summary += "\n" + _aligned_volume(args, images, out.staging)
    messages = [str(w.message) for w in caught]
    (out.staging / "log.txt").write_text("".join(f"warning: {m}\n" for m in messages) + summary + "\n")
    _print_warnings(grouped_warnings(messages))
    if not args.quiet:
        print(summary)
        print(f"written to {out.folder} (every warning in full: {out.folder / 'log.txt'})")
    return 0


# --------------------------------------------------------------------------
# section images: volume.nrrd and volume.png


def _section_names(stack: Path):
    """The block names and z of a stack, as read_stack reads it (the images are matched to them)."""
    from ..filters.stack_files import read_stack

    sections = read_stack(stack)
    names, z = [], []
    for k in range(sections.n_blocks):
        block = sections[k]
        names.append(sections.get_block_name(k) or f"section {k}")
        fields = block.field_data if block is not None else {}
        if "SectionZ" in fields:
            z.append(float(np.ravel(fields["SectionZ"])[0]))
        else:
            z.append(float(np.asarray(block.points)[:, 2].mean()) if block is not None and block.n_points
                     else float(k))
    return names, z


def _stack_images(args, stack: Path, demo: bool):
    """The section images of ``reconstruct`` (None: no volume) and notes; checked before any work."""
    from ..filters import volume
    from ..filters.stack_files import is_series

    series = not demo and is_series(stack)
    if args.images is None and not series and not demo:
        for flag, value in (("--labels", args.labels), ("--pixel-size", args.pixel_size),
                            ("--image-transform", args.image_transform)):
            if value is not None:
                msg = f"{flag} applies to section images: give them with --images DIR"
                raise UsageError(msg)
        return None, ()
    if args.images is None and series:
        from ..io.images import read_series_images

        # what reading the images has to say is said with the run's other warnings, once
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                if all(image is None for image in read_series_images(stack, pixel_size=args.pixel_size)):
                    return None, ()  # a series without images: no volume, nothing to say
                found = volume.series_images(stack, pixel_size=args.pixel_size)
            except ValueError as exc:  # the series' images are optional here: say why there is no volume
                return None, (f"no volume.nrrd: {exc}; give the images with --images DIR",)
        said = tuple(dict.fromkeys(str(w.message) for w in caught))
        names, z = _section_names(stack)
        _check_volume(args, found, [np.eye(3)] * len(names), z, "as acquired")
        return found, said
    names, z = _section_names(stack)
    found = _folder_images(args, names, demo)
    _check_volume(args, found, [np.eye(3)] * len(names), z, "as acquired")
    return found, ()


def _folder_images(args, names, demo: bool):
    from ..filters import volume

    if args.images is None:
        return volume.demo_images(names)
    if not args.images.is_dir():
        msg = f"images folder {args.images} does not exist" if not args.images.exists() else (
            f"--images {args.images} is a file; give the folder of the section images")
        raise UsageError(msg)
    if args.pixel_size is not None and not (np.isfinite(args.pixel_size) and args.pixel_size > 0):
        msg = f"--pixel-size must be a number > 0, got {args.pixel_size!r}"
        raise UsageError(msg)
    try:
        return volume.folder_images(args.images, names, pixel_size=args.pixel_size)
    except ValueError as exc:
        msg = str(exc).replace("(pixel_size=)", "(--pixel-size)")
        raise UsageError(msg) from None


def _check_volume(args, found, transforms, z, how: str) -> None:
    """Images of one kind, a volume within --max-memory; a usage error before any work otherwise."""
    from ..filters import volume

    try:
        volume.check_images(found)
        volume.volume_grid(found.images, transforms, z, pixel_size=args.pixel_size,
                           max_bytes=_memory_budget(args))
    except ValueError as exc:
        msg = str(exc).replace("state the output pixel_size", "give --pixel-size")
        if "memory budget" in msg:
            msg = msg.replace("the volume would", f"the volume ({how}) would")
        raise UsageError(msg) from None


def _aligned_volume(args, found, folder: Path) -> str:
    """Resample the images with the alignment just written to ``folder``; add it to summary.json."""
    import pyvista as pv

    from ..filters import volume
    from ..filters.stack_files import stack_units

    aligned = pv.read(folder / "aligned.vtm")
    transform = _image_transform(args)
    transforms, z, _ = volume.aligned_transforms(aligned, volume.read_rows(folder / "sections.csv"),
                                                 transform)
    contours = volume.aligned_contours(aligned)
    units = stack_units(aligned)
    try:
        made = volume.write_volume_files(found, transforms, z, folder, labels=args.labels,
                                         pixel_size=args.pixel_size, contours=contours,
                                         max_bytes=_memory_budget(args), picture=not args.no_png,
                                         units=units, transform=transform)
    except ValueError as exc:
        if "memory budget" in str(exc):
            raise UsageError(str(exc)) from None
        raise
    path = folder / "summary.json"
    summary = json.loads(path.read_text())
    summary["volume"] = made
    path.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return _volume_line(made)


def _image_transform(args) -> str:
    """``--image-transform``, rigid when not given."""
    return args.image_transform or "rigid"


def _volume_line(made: dict) -> str:
    nz, ny, nx = made["shape"]
    kind = "labels, nearest" if made["labels"] else f"{made['interpolation']}"
    kind += f", {made['transform']}" if made.get("transform", "rigid") != "rigid" else ""
    return (f"volume: {made['file']} {nx} x {ny} x {nz} voxels of {made['dtype']} x {made['channels']} "
            f"({kind}; spacing {' x '.join(f'{s:g}' for s in made['spacing'])}) from {made['source']}"
            + (f", picture {made['picture']}" if made.get("picture") else ""))


# --------------------------------------------------------------------------
# resample


def _run_resample(args) -> int:
    from ..filters import volume
    from ..filters.stack_files import is_series

    source = args.transforms
    if not source.exists():
        msg = f"{source} does not exist"
        raise UsageError(msg)
    try:
        transforms, z, names, contours, series = volume.read_transforms(source, _image_transform(args))
    except ValueError as exc:
        if "deformation needs" not in str(exc):
            raise
        raise UsageError(f"--image-transform deformation: {exc}") from None
    if args.images is None and series is None:
        msg = (f"{source} holds no images: give the folder of the section images with --images DIR "
               "(a series' own images are used when it references them)")
        raise UsageError(msg)
    if args.images is None:
        try:
            found = volume.series_images(series, pixel_size=args.pixel_size)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    else:
        found = _folder_images(args, names, demo=False)
    _check_volume(args, found, transforms, z, "aligned")
    inputs = [source, args.images, *([series] if series is not None and is_series(series) else [])]
    return _with_output(args, lambda out: _resample(args, found, transforms, z, contours, out),
                        inputs=inputs)


def _resample(args, found, transforms, z, contours, out: _Output) -> int:
    from ..filters import volume

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        made = volume.write_volume_files(found, transforms, z, out.staging, labels=args.labels,
                                         pixel_size=args.pixel_size, contours=contours,
                                         max_bytes=_memory_budget(args), picture=not args.no_png,
                                         transform=_image_transform(args))
    messages = [str(w.message) for w in caught]
    made["transforms"] = str(args.transforms)
    out.path("summary.json").write_text(json.dumps({"volume": made}, indent=2, default=float) + "\n")
    _print_warnings(grouped_warnings(messages))
    if not args.quiet:
        print(_volume_line(made))
        print(f"written to {out.folder}")
    return 0


def _print_warnings(lines) -> None:
    """Print warnings on stderr, with or without ``--quiet`` (which leaves out the rest)."""
    for line in lines:
        print(f"warning: {line}", file=sys.stderr)


#: A message about one section starts with its label: ``section 5 (name): ...``.
_SECTION_LABEL = re.compile(r"^((?:section|reference) [^:(]*(?:\([^)]*\))?):\s*")


def grouped_warnings(messages, *, width: int = 160) -> list[str]:
    """One line per kind of warning: how many, which sections, the first one's text cut to ``width``.

    A kind is a message less its leading section label, with numbers and
    parenthesised details taken out, so that "section 3: registration onto
    section 4 failed (...)" and the same about section 9 count as one.

    Examples
    --------
    >>> grouped_warnings(["section 3 (a): fit failed (x 0.1)", "section 9 (b): fit failed (x 0.7)",
    ...                   "sections were sorted"])
    ['2 sections (section 3 (a), section 9 (b)): fit failed (x 0.1)', 'sections were sorted']
    """
    kinds: dict[str, list[tuple[str | None, str]]] = {}
    for message in messages:
        match = _SECTION_LABEL.match(message)
        label, text = (match.group(1), message[match.end():]) if match else (None, message)
        key = re.sub(r"\([^)]*\)|[-+]?\d[\d.e+-]*", "#", text)[:80]
        kinds.setdefault(key, []).append((label, text))
    lines = []
    for found in kinds.values():
        labels = [label for label, _ in found if label is not None]
        text = found[0][1] if len(text := found[0][1]) <= width else text[: width - 3] + "..."
        if len(found) == 1 or not labels:
            lines.append(f"{labels[0]}: {text}" if labels else text)
            continue
        shown = ", ".join(labels[:4]) + (f" and {len(labels) - 4} more" if len(labels) > 4 else "")
        lines.append(f"{len(found)} sections ({shown}): {text}")
    return lines


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
