"""Speed of sectiontps against scipy and VTK, measured side by side in one run.

Run from the checkout (sectiontps installed, e.g. ``pip install -e .[vtk,fast]``)::

    python bench/speed.py                 # everything (~4 min + ~40 s VTK fit)
    python bench/speed.py --no-vtk-fit    # skip VTK's 1000-landmark fit (~37 s)
    python bench/speed.py --quick         # smoke run, well under a minute
    python bench/speed.py --fit-ratios    # only fit_tps against scipy, n = 31 ... 3000 (~1 min)

Every figure is the median of interleaved repeats (method A, B, C, A, B, C, ...)
so that a burst of load elsewhere hits all methods alike; ratios are taken
between methods of the same run. Nothing here is asserted: the numbers are
printed as markdown tables.

What is measured
----------------
(r) With ``--fit-ratios`` only this: ``fit_tps`` against scipy's
    ``RBFInterpolator(kernel="thin_plate_spline")`` (fit only, same
    landmarks, scipy's default BLAS threads) at n = 31, 100, 300, 1000 and
    3000, side by side in one run, with ``fit_tps / scipy`` (the target of
    issue 15: at most 1 at every n) and the load average before and after.
(0) Section-sized systems, n = 31, 100, 300: ``fit_tps`` against scipy's
    ``RBFInterpolator`` and ``register()`` (default and ``method="paper"``)
    as multiples of one ``fit_tps``, wall and CPU time, once on an idle
    machine and once with another process keeping one core busy (started and
    killed by the benchmark), and the slowdown under that load.
(a) Fit: ``fit_tps`` (the paper's similarity-constrained spline, 2n+4 unknowns)
    against scipy's ``RBFInterpolator(kernel="thin_plate_spline")`` (the plain
    TPS, an easier unconstrained problem) on the same landmark pairs, with
    scipy's default BLAS threads and with one BLAS thread (``fit_tps`` limits
    BLAS to one thread below 1500 landmarks itself), and against
    ``vtkThinPlateSplineTransform`` (R2LogR basis, z = 0).
(b) Evaluation of 10^6 points against n = 1000 landmarks: ``ThinPlateSpline``
    calls on the numba and numpy paths of :mod:`sectiontps.kernel`, VTK's
    ``TransformPoints`` and scipy's ``RBFInterpolator.__call__``. All four
    evaluate the same plain (affine) TPS of the same pairs, so their outputs
    are compared as well. Peak memory is the rise of the process's resident
    set (``VmHWM`` reset through ``/proc/self/clear_refs``) during one call.
(c) Diagnostics at n = 1000 relative to one fit: the leave-one-out influence
    of every landmark (``register(method="paper")``, and the drop computation
    alone) and ``smoothing="auto"`` (generalised cross-validation).

All landmarks lie in the unit square: VTK solves its system by a Jacobi eigen
decomposition that drops eigenvalues below 1e-16 of the largest, which in
pixel coordinates discards a genuine mode and makes VTK wrong off the
landmarks (docs/method.md#numerical-traps); on normalised coordinates it agrees with the others to
~1e-10, so it is compared there. sectiontps and scipy normalise internally.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np
from scipy.interpolate import RBFInterpolator
from threadpoolctl import ThreadpoolController

import sectiontps
from sectiontps import fit_tps, kernel, register
from sectiontps.tps import _fit, leave_one_out_drop, normalise


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    print_machine(args)
    if args.fit_ratios:
        fit_ratios(args)
        return
    small_systems(args)
    fits(args)
    evaluation(args)
    diagnostics(args)


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats")
    parser.add_argument(
        "--no-vtk-fit",
        action="store_true",
        help="skip vtkThinPlateSplineTransform at n = 1000 (~37 s); VTK's evaluation then "
        "uses its n = 200 transform",
    )
    parser.add_argument(
        "--fit-ratios", action="store_true", help="only fit_tps against scipy at n = 31 ... 3000 (~1 min)"
    )
    parser.add_argument("--seed", type=int, default=20260)
    args = parser.parse_args(argv)
    args.small_sizes = (31, 100, 300)
    if args.quick:
        args.small_repeats, args.load_repeats = {31: 40, 100: 20, 300: 6}, {31: 20, 100: 10, 300: 4}
        args.fit_sizes, args.fit_repeats, args.vtk_fit_sizes = (31, 200, 1000), 3, (200,)
        args.points, args.landmarks, args.eval_repeats = 10**5, 1000, 2
        args.diag_n, args.diag_repeats = 1000, 3
    else:
        args.small_repeats, args.load_repeats = {31: 400, 100: 200, 300: 40}, {31: 150, 100: 80, 300: 16}
        args.fit_sizes, args.fit_repeats = (31, 100, 200, 300, 1000, 3000), 7
        args.vtk_fit_sizes = (200,) if args.no_vtk_fit else (200, 1000)
        args.points, args.landmarks, args.eval_repeats = 10**6, 1000, 3
        args.diag_n, args.diag_repeats = 1000, 7
    return args


# --------------------------------------------------------------------------
# Data and timing


def landmark_pairs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` fixed landmarks in the unit square and their moved, deformed images.

    The moving set is a similarity (scale 0.95, 25 degrees, shift) of a smooth
    warp of the fixed one, what a section pair looks like.
    """
    rng = np.random.default_rng(seed + n)
    fixed = rng.random((n, 2))
    warp = 0.03 * np.column_stack(
        [np.sin(3 * fixed[:, 1] + 1), np.cos(2 * fixed[:, 0] - 0.5 * fixed[:, 1])]
    )
    angle = np.radians(25.0)
    rot = 0.95 * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    moving = (fixed + warp) @ rot.T + [0.2, -0.1]
    return fixed, moving


def interleaved(
    methods: dict[str, Callable[[], object]],
    repeats: int,
    earlier: dict[str, list[tuple[float, float]]] | None = None,
    cpu: dict[str, float] | None = None,
) -> dict[str, float]:
    """Median wall seconds per method over ``repeats`` interleaved rounds.

    ``earlier`` holds (wall, CPU) samples already taken; ``cpu``, if given,
    receives the median CPU seconds of the process (all threads) per method.
    """
    samples = {name: list((earlier or {}).get(name, [])) for name in methods}
    for _ in range(repeats):
        for name, run in methods.items():
            samples[name].append(timed(run)[1:])
    if cpu is not None:
        cpu.update({name: float(np.median([c for _, c in v])) for name, v in samples.items()})
    return {name: float(np.median([w for w, _ in v])) for name, v in samples.items()}


def timed(run: Callable[[], object]) -> tuple[object, float, float]:
    """``run()``, its wall seconds and the process's CPU seconds (all threads)."""
    cpu0, wall0 = time.process_time(), time.perf_counter()
    result = run()
    return result, time.perf_counter() - wall0, time.process_time() - cpu0


@contextlib.contextmanager
def numpy_path():
    """Force :mod:`sectiontps.kernel` onto its numpy implementation."""
    old = os.environ.get("SECTIONTPS_NO_NUMBA")
    os.environ["SECTIONTPS_NO_NUMBA"] = "1"
    try:
        yield
    finally:
        if old is None:
            del os.environ["SECTIONTPS_NO_NUMBA"]
        else:
            os.environ["SECTIONTPS_NO_NUMBA"] = old


def _status_mib(field: str) -> float | None:
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def peak_rise_mib(run: Callable[[], object]) -> tuple[float | None, tuple[float, float]]:
    """Rise of the peak resident set during one call in MiB (Linux only).

    Also returns that call's (wall, CPU) seconds, used as a timing sample.
    """
    gc.collect()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)  # hand freed heap back first
    try:
        with open("/proc/self/clear_refs", "w") as clear:
            clear.write("5")  # resets VmHWM to the current VmRSS
    except OSError:
        before = None
    else:
        before = _status_mib("VmRSS")
    result, wall, cpu = timed(run)
    peak = _status_mib("VmHWM")
    del result
    if before is None or peak is None:
        return None, (wall, cpu)
    return peak - before, (wall, cpu)


def fmt_ms(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    ms = 1e3 * seconds
    return f"{ms:.3g} ms" if ms < 1000 else f"{seconds:.3g} s"


def ratio(a: float | None, b: float | None) -> str:
    return "-" if a is None or b is None else f"{a / b:.3g}x"


# --------------------------------------------------------------------------
# (0) small systems: what a section pair costs


SMALL_METHODS = ("fit_tps", "scipy RBF", "register()", 'register(method="paper")')


def small_methods(n: int, seed: int) -> dict[str, Callable[[], object]]:
    fixed, moving = landmark_pairs(n, seed)
    return {
        "fit_tps": lambda: fit_tps(fixed, moving),
        "scipy RBF": lambda: RBFInterpolator(fixed, moving, kernel="thin_plate_spline"),
        "register()": lambda: register(fixed, moving),
        'register(method="paper")': lambda: register(fixed, moving, method="paper"),
    }


@contextlib.contextmanager
def one_core_busy():
    """Another process spinning on one core for the duration (the threaded-BLAS trap)."""
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)  # let it reach the scheduler's steady state
        yield spinner.pid
    finally:
        spinner.kill()
        spinner.wait()


def small_systems(args) -> None:
    """fit_tps against scipy and register against fit_tps at n = 31, 100, 300, idle and under load."""
    print("\n## (0) Section-sized systems: n = 31, 100, 300 landmarks\n")
    print(
        "Medians of interleaved repeats (fit_tps, scipy, register(), paper, fit_tps, ...); "
        "wall and CPU time (the process, all threads) side by side. `scipy / fit_tps` above 1 "
        "means fit_tps is faster; the register rows are multiples of one fit_tps.\n"
    )
    print(
        "| n | condition | fit_tps wall / CPU | scipy RBF wall / CPU | scipy / fit_tps (wall, CPU) "
        "| register() wall / CPU | / fit_tps (wall, CPU) | paper wall / CPU | / fit_tps (wall, CPU) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    measured = {}
    for condition in ("idle", "one core busy"):
        busy = one_core_busy() if condition != "idle" else contextlib.nullcontext()
        with busy:
            for n in args.small_sizes:
                methods = small_methods(n, args.seed)
                for run in methods.values():
                    run()  # warm-up
                repeats = (args.small_repeats if condition == "idle" else args.load_repeats)[n]
                cpu: dict[str, float] = {}
                wall = interleaved(methods, repeats, cpu=cpu)
                measured[condition, n] = wall, cpu
                print(small_row(n, condition, wall, cpu), flush=True)
    print("\nUnder load / idle (wall; no slowdown beyond 2x is the target):\n")
    print("| n | " + " | ".join(SMALL_METHODS) + " |")
    print("|---|" + "---|" * len(SMALL_METHODS))
    for n in args.small_sizes:
        idle, loaded = measured["idle", n][0], measured["one core busy", n][0]
        print(f"| {n} | " + " | ".join(ratio(loaded[m], idle[m]) for m in SMALL_METHODS) + " |")
    print(
        "\nregister() (default method) fits the plain TPS with smoothing chosen by generalised "
        "cross-validation, the similarity spline at that lambda, every landmark's leave-one-out "
        "energy drop and the robust (IRLS) linear fit its rigid part comes from; "
        'register(method="paper") the interpolating plain TPS (anisotropy) and similarity TPS '
        "from one factorisation, and the drops. scipy fits the plain TPS only."
    )


def small_row(n, condition, wall, cpu) -> str:
    def pair(name):
        return f"{fmt_ms(wall[name])} / {fmt_ms(cpu[name])}"

    def rel(name, base):
        return f"{ratio(wall[name], wall[base])}, {ratio(cpu[name], cpu[base])}"

    return (
        f"| {n} | {condition} | {pair('fit_tps')} | {pair('scipy RBF')} | {rel('scipy RBF', 'fit_tps')} "
        f"| {pair('register()')} | {rel('register()', 'fit_tps')} | {pair(SMALL_METHODS[3])} "
        f"| {rel(SMALL_METHODS[3], 'fit_tps')} |"
    )


# --------------------------------------------------------------------------
# (r) fit_tps against scipy only, n = 31 ... 3000

RATIO_SIZES = {31: 600, 100: 300, 300: 60, 1000: 9, 3000: 5}  # n: interleaved repeats


def fit_ratios(args) -> None:
    """fit_tps against scipy's RBFInterpolator at n = 31, 100, 300, 1000, 3000: one table, one run."""
    print("\n## (r) fit_tps against scipy RBFInterpolator (thin_plate_spline), fit only\n")
    print(
        "Medians of interleaved repeats (fit_tps, scipy, fit_tps, ...) on the same landmark pairs; "
        "scipy with its default BLAS threads. `fit_tps / scipy` at most 1 is the target.\n"
    )
    print("| n | repeats | fit_tps wall / CPU | scipy RBF wall / CPU | fit_tps / scipy (wall, CPU) |")
    print("|---|---|---|---|---|")
    for n, repeats in RATIO_SIZES.items():
        fixed, moving = landmark_pairs(n, args.seed)
        methods = {
            "fit_tps": lambda fixed=fixed, moving=moving: fit_tps(fixed, moving),
            "scipy": lambda fixed=fixed, moving=moving: RBFInterpolator(
                fixed, moving, kernel="thin_plate_spline"
            ),
        }
        for run in methods.values():
            run()  # warm-up: numba's cache, threadpoolctl's library scan, page faults
        repeats = max(3, repeats // 10) if args.quick else repeats
        cpu: dict[str, float] = {}
        wall = interleaved(methods, repeats, cpu=cpu)
        print(
            f"| {n} | {repeats} | {fmt_ms(wall['fit_tps'])} / {fmt_ms(cpu['fit_tps'])} "
            f"| {fmt_ms(wall['scipy'])} / {fmt_ms(cpu['scipy'])} "
            f"| {ratio(wall['fit_tps'], wall['scipy'])}, {ratio(cpu['fit_tps'], cpu['scipy'])} |",
            flush=True,
        )
    load = os.getloadavg() if hasattr(os, "getloadavg") else ()
    loads = ", ".join(f"{x:.2f}" for x in load)
    print(f"\nload average at the end {loads}; kernel backend {kernel.backend()}.")


# --------------------------------------------------------------------------
# VTK


def vtk_points(xy: np.ndarray):
    """Double-precision vtkPoints at z = 0 (VTK's TPS is 3D)."""
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonCore import vtkPoints

    points = vtkPoints()
    points.SetDataTypeToDouble()
    points.SetData(numpy_to_vtk(np.column_stack([xy, np.zeros(len(xy))]), deep=True))
    return points


def vtk_fit(fixed: np.ndarray, moving: np.ndarray):
    from vtkmodules.vtkCommonTransforms import vtkThinPlateSplineTransform

    transform = vtkThinPlateSplineTransform()
    transform.SetBasisToR2LogR()
    transform.SetSourceLandmarks(vtk_points(fixed))
    transform.SetTargetLandmarks(vtk_points(moving))
    transform.Update()  # the solve happens here
    return transform


def vtk_transform_points(transform, points_vtk):
    from vtkmodules.vtkCommonCore import vtkPoints

    out = vtkPoints()
    out.SetDataTypeToDouble()
    transform.TransformPoints(points_vtk, out)
    return out


# --------------------------------------------------------------------------
# (a) fits


VTK_TRANSFORMS: dict[int, object] = {}  # reused by the evaluation benchmark


def fits(args) -> None:
    print("\n## (a) Fit: fit_tps (similarity, 2n+4) vs scipy RBFInterpolator and VTK\n")
    print(
        "| n | fit_tps wall / CPU | scipy RBF wall / CPU | scipy / ours (wall, CPU) "
        "| scipy RBF, 1 BLAS thread | scipy(1t) / ours | vtkThinPlateSpline | VTK / ours |"
    )
    print("|---|---|---|---|---|---|---|---|")
    # One controller, so that the one-thread scipy runs pay a limit, not a library scan, per call.
    controller = ThreadpoolController()
    for n in args.fit_sizes:
        fixed, moving = landmark_pairs(n, args.seed)

        def scipy_one_thread(fixed=fixed, moving=moving):
            with controller.limit(limits=1, user_api="blas"):
                return RBFInterpolator(fixed, moving, kernel="thin_plate_spline")

        methods = {
            "ours": lambda fixed=fixed, moving=moving: fit_tps(fixed, moving),
            "scipy": lambda fixed=fixed, moving=moving: RBFInterpolator(
                fixed, moving, kernel="thin_plate_spline"
            ),
            "scipy1": scipy_one_thread,
        }
        fit_tps(fixed, moving)  # warm-up: threadpoolctl's library scan, page faults
        repeats = args.fit_repeats if n <= 1000 else max(3, args.fit_repeats - 2)
        repeats = repeats * (20 if n <= 100 else 1)  # small fits: many more repeats, same time
        cpu: dict[str, float] = {}
        t = interleaved(methods, repeats, cpu=cpu)
        vtk_t = None
        if n in args.vtk_fit_sizes:
            # VTK's fit is slow (Jacobi eigen-decomposition of a 3D system):
            # n = 200 is repeated, n = 1000 (~37 s) runs once.
            count = 3 if n <= 200 else 1
            runs = []
            for _ in range(count):
                start = time.perf_counter()
                VTK_TRANSFORMS[n] = vtk_fit(fixed, moving)
                runs.append(time.perf_counter() - start)
            vtk_t = float(np.median(runs))
        print(
            f"| {n} | {fmt_ms(t['ours'])} / {fmt_ms(cpu['ours'])} | {fmt_ms(t['scipy'])} / "
            f"{fmt_ms(cpu['scipy'])} | {ratio(t['scipy'], t['ours'])}, {ratio(cpu['scipy'], cpu['ours'])} "
            f"| {fmt_ms(t['scipy1'])} | {ratio(t['scipy1'], t['ours'])} | {fmt_ms(vtk_t)} "
            f"| {ratio(vtk_t, t['ours'])} |",
            flush=True,
        )
    print(
        "\nscipy fits the plain TPS: one (n+3) system with both coordinates as "
        "right-hand sides; fit_tps solves the paper's coupled 2n+4 system. "
        "VTK at n = 1000 ran once" + (" (skipped: --no-vtk-fit)." if args.no_vtk_fit else ".")
    )


# --------------------------------------------------------------------------
# (b) evaluation


def evaluation(args) -> None:
    m, n = args.points, args.landmarks
    fixed, moving = landmark_pairs(n, args.seed)
    rng = np.random.default_rng(args.seed)
    # Evaluation points cover the landmarks' square and a margin around it.
    points = rng.uniform(-0.1, 1.1, (m, 2))
    points_vtk = vtk_points(points)

    spline = fit_tps(fixed, moving, linear="affine")  # the same spline VTK and scipy fit
    rbf = RBFInterpolator(fixed, moving, kernel="thin_plate_spline")
    vtk_n = n if n in VTK_TRANSFORMS else 200
    if vtk_n not in VTK_TRANSFORMS:
        VTK_TRANSFORMS[vtk_n] = vtk_fit(*landmark_pairs(vtk_n, args.seed))
    transform = VTK_TRANSFORMS[vtk_n]

    start = time.perf_counter()
    spline(points[:10])
    first_call = time.perf_counter() - start  # numba: load from cache or compile

    def ours_numpy():
        with numpy_path():
            return spline(points)

    methods = {
        "ours, numba": lambda: spline(points),
        "ours, numpy": ours_numpy,
        "VTK TransformPoints": lambda: vtk_transform_points(transform, points_vtk),
        "scipy RBF __call__": lambda: rbf(points),
    }
    pairs = {name: m * (vtk_n if name.startswith("VTK") else n) for name in methods}
    if kernel.backend() != "numba":
        del methods["ours, numba"]
    # The memory pass (one call each) is also the first timing sample.
    measured = {name: peak_rise_mib(run) for name, run in methods.items()}
    memory = {name: mib for name, (mib, _) in measured.items()}
    first = {name: [sample] for name, (_, sample) in measured.items()}
    cpu: dict[str, float] = {}
    t = interleaved(methods, args.eval_repeats - 1, first, cpu)

    print(f"\n## (b) Evaluation: {m:.0e} points, n = {n} landmarks (plain TPS, same pairs)\n")
    print(
        "| method | time | ns / pair | throughput vs VTK | CPU ns / pair (all threads) "
        "| peak memory rise |"
    )
    print("|---|---|---|---|---|---|")
    vtk_ns = 1e9 * t["VTK TransformPoints"] / pairs["VTK TransformPoints"]
    for name, seconds in t.items():
        ns = 1e9 * seconds / pairs[name]
        cpu_ns = 1e9 * cpu[name] / pairs[name]
        mem = "-" if memory[name] is None else f"{memory[name]:.0f} MiB"
        label = f"{name} (n = {vtk_n})" if name.startswith("VTK") and vtk_n != n else name
        print(
            f"| {label} | {fmt_ms(seconds)} | {ns:.3g} | {vtk_ns / ns:.3g}x | {cpu_ns:.3g} "
            f"| {mem} |"
        )
    print(
        f"\nnumba threads: {numba_threads()}; numpy path: one thread per core; VTK and scipy "
        "as they come. CPU time is the process's over all threads: it is less sensitive to "
        "other jobs than wall time. First call of the spline (numba "
        f"cache load, or JIT compile in a fresh environment): {fmt_ms(first_call)}."
    )
    if vtk_n != n:
        print(
            f"VTK's transform has n = {vtk_n} landmarks here (--no-vtk-fit or --quick): its "
            "ns / pair is per (point, landmark) pair at that n."
        )
    check_agreement(spline, rbf, transform if vtk_n == n else None, points[:20000])


def check_agreement(spline, rbf, transform, points) -> None:
    ours = spline(points)
    with numpy_path():
        ours_numpy = spline(points)
    rows = [("numpy path", ours_numpy), ("scipy RBF", rbf(points))]
    if transform is not None:
        out = vtk_transform_points(transform, vtk_points(points))
        from vtkmodules.util.numpy_support import vtk_to_numpy

        rows.append(("VTK", vtk_to_numpy(out.GetData())[:, :2]))
    diffs = ", ".join(f"{name} {np.abs(v - ours).max():.1e}" for name, v in rows)
    print(f"Max |difference| from sectiontps (numba) on {len(points)} points: {diffs}.")


def numba_threads() -> str:
    if kernel.backend() != "numba":
        return "numba not available"
    import numba

    return str(numba.get_num_threads())


# --------------------------------------------------------------------------
# (c) diagnostics


def diagnostics(args) -> None:
    n = args.diag_n
    fixed, moving = landmark_pairs(n, args.seed)
    norm = normalise(fixed, moving)
    base = _fit(norm, fixed, "similarity", 0.0)  # internal: the fit the drops reuse

    methods = {
        "one fit": lambda: fit_tps(fixed, moving),
        "leave-one-out drops from a fit": lambda: leave_one_out_drop(base),
        "fit + drops": lambda: leave_one_out_drop(_fit(norm, fixed, "similarity", 0.0)),
        'register(method="paper")': lambda: register(fixed, moving, method="paper"),
        'fit_tps(smoothing="auto")': lambda: fit_tps(fixed, moving, smoothing="auto"),
        'register() (method="default")': lambda: register(fixed, moving),
    }
    t = interleaved(methods, args.diag_repeats)
    print(f"\n## (c) Diagnostics at n = {n}, relative to one fit_tps\n")
    print("| what | time | / one fit |")
    print("|---|---|---|")
    for name, seconds in t.items():
        print(f"| {name} | {fmt_ms(seconds)} | {ratio(seconds, t['one fit'])} |")
    print(
        '\nregister(method="paper") also fits the plain TPS for the anisotropy '
        "diagnostic; the drops are every landmark's leave-one-out energy drop from one "
        "factorisation (docs/method.md#leave-one-out)."
    )


def print_machine(args) -> None:
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print("# sectiontps speed benchmark\n")
    print(f"command: python bench/speed.py {' '.join(sys.argv[1:])}".rstrip())
    print(
        f"sectiontps {sectiontps.__version__} ({os.path.dirname(sectiontps.__file__)}), "
        f"numpy {np.__version__}, "
        f"scipy {__import__('scipy').__version__}, Python {platform.python_version()}, "
        f"{cores} cores, load average at start {', '.join(f'{x:.2f}' for x in load)}"
    )
    print(
        "NOTE: this machine is shared with other jobs; timings are medians of interleaved "
        "repeats, and the ratios (same run) are more trustworthy than absolute times."
    )
    if kernel.backend() != "numba":
        print("numba is not installed: only the numpy evaluation path is measured.")


if __name__ == "__main__":
    main()
