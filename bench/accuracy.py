"""Accuracy of the rigid estimate on real section outlines under deformation.

Run (from the repository root)::

    python bench/accuracy.py                 # 200 trials per kind, the table
    python bench/accuracy.py --quick         # 40 trials per kind, while iterating
    python bench/accuracy.py --candidates    # also the option combinations tried
    python bench/accuracy.py --markdown      # the table as Markdown (README)
    python bench/accuracy.py --speed         # ms per registration at n = 31, 100
    python bench/accuracy.py --plot accuracy.png   # the TRE per kind as a figure

What a trial is
---------------
An outline of a real frog section (:mod:`outlines`, pyvista's
``frog_tissues.vti``) is the *fixed* section. ``n`` landmarks (31, 50 or 100,
cycling) are placed on it equally spaced by arc length from a random start.
A deformation ``D`` of the plane is drawn, the true misalignment
``T_true`` (rotation uniform in [-90, 90] degrees, translation uniform in a
disk of radius 200 px) is applied after it, and the *moving* landmarks are
``q_i = T_true(D(p_i))``; landmark noise, when the kind has it, is then
added to both the fixed and the moving landmarks (each coordinate,
``sigma`` uniform in [1, 3] px). Every method gets the same pairs and the
same centre (the area centroid of the fixed landmark polygon, what a user
has) and returns a rigid ``T`` (fixed -> moving).

Which rigid transform is "true"
-------------------------------
A deformation can always be traded for a small rigid motion, so the truth
needs a convention, and it is the same for every method:

* The *global* part ``G`` (smooth warp, compression, shrinkage) is made
  rigid-free over the section: the area centroid of ``G(section)`` is the
  section's area centroid ``c``, and the area-mean deformation gradient
  ``F = (1/A) integral grad G dA = (1/A) contour-integral G (x) n ds`` has no
  rotation in its polar decomposition ``F = R P`` (``R = I``). ``G`` is drawn,
  then corrected by the one rigid motion that makes both hold exactly
  (``x -> R^-1 (G(x) - c_G) + c``). Compression along a direction and
  isotropic shrinkage about ``c`` already satisfy it (``F`` is symmetric).
* A *local bump* leaves the rest of the section where it was: it is a
  compactly supported (Wendland) displacement along the outward normal at
  one contour point, zero beyond radius ``R``. The true pose is the pose of
  the undisturbed part. It is applied before ``G``: ``D = G o B``.

Errors, per trial, between ``T`` and ``T_true``: rotation (degrees),
translation of the true area centroid ``|T(c) - T_true(c)|`` (px) and TRE,
the RMS distance between the moving outline brought back by ``T_true^-1``
and by ``T^-1``, over all outline vertices (px).

Methods
-------
``LS rigid`` (Kabsch: what RECONSTRUCT, PyReconstruct and TrakEM2 fit),
``IRLS rigid`` (Tukey biweight), ``paper`` (``register(method="paper")``:
interpolating similarity-constrained TPS, rotation from its linear part,
translation from S(C)), ``TPS affine`` (the plain interpolating TPS, rotation
by polar decomposition of its affine part, same centring) and ``default``
(``register()`` with ``METHODS["default"]``). ``--candidates`` adds the
option combinations that were tried for the default and prints, for each,
the TRE ratio to LS per kind.

Deterministic: trial ``i`` of kind ``k`` draws from
``numpy.random.default_rng([seed, k, i])``, so ``--quick`` is the first 40
trials of the full run.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from outlines import outlines

from sectiontps import register, register_procrustes, registration
from sectiontps.contours import area_centroid, resample
from sectiontps.rigid import RigidTransform, polar_rotation

COMPONENTS = ("bump", "warp", "compression", "shrinkage", "noise")
KINDS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("bump", ("bump",)),
    ("warp", ("warp",)),
    ("compression", ("compression",)),
    ("shrinkage", ("shrinkage",)),
    ("noise", ("noise",)),
    ("bump+noise", ("bump", "noise")),
    ("warp+noise", ("warp", "noise")),
    ("compression+noise", ("compression", "noise")),
    ("shrinkage+noise", ("shrinkage", "noise")),
    ("bump+compression", ("bump", "compression")),
    ("compression+shrinkage", ("compression", "shrinkage")),
    ("warp+compression", ("warp", "compression")),
    ("all", COMPONENTS),
)
LANDMARK_COUNTS = (31, 50, 100)


# --------------------------------------------------------------------------
# Trials


@dataclass(frozen=True)
class Trial:
    fixed: np.ndarray  # (n, 2) fixed landmarks (noisy when the kind has noise)
    moving: np.ndarray  # (n, 2)
    center: np.ndarray  # what the methods get: area centroid of the fixed landmarks
    outline: np.ndarray  # (m, 2) true fixed outline
    moving_outline: np.ndarray  # (m, 2) T_true(D(outline))
    truth: RigidTransform
    true_center: np.ndarray  # area centroid of the fixed outline


def _rot(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def _outward_normals(loop: np.ndarray) -> np.ndarray:
    # For a counter-clockwise loop the outward normal is the tangent turned clockwise.
    tangent = np.roll(loop, -1, axis=0) - np.roll(loop, 1, axis=0)
    normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])
    return normal / np.linalg.norm(normal, axis=1, keepdims=True)


def _mean_gradient(loop: np.ndarray, image: np.ndarray) -> np.ndarray:
    """``(1/A) contour-integral G (x) n ds`` by the trapezoid rule on the polygon.

    Exact when ``G`` is affine (the divergence theorem on a polygon).
    """
    edge = np.roll(loop, -1, axis=0) - loop
    nds = np.column_stack([edge[:, 1], -edge[:, 0]])  # outward normal x length (CCW)
    mid = 0.5 * (image + np.roll(image, -1, axis=0))
    x, y = loop[:, 0] - loop[:, 0].mean(), loop[:, 1] - loop[:, 1].mean()
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return mid.T @ nds / area


class Deformation:
    """``D = G o B`` drawn for one trial; callable on ``(m, 2)`` points."""

    def __init__(self, rng: np.random.Generator, loop: np.ndarray, parts: tuple[str, ...]):
        self.center = area_centroid(loop)
        rho = float(np.sqrt(((loop - self.center) ** 2).sum(axis=1).mean()))
        self.bump = None
        if "bump" in parts:
            i = rng.integers(len(loop))
            radius = rho * rng.uniform(0.3, 0.6)
            amplitude = radius * rng.uniform(0.2, 0.4) * rng.choice([-1.0, 1.0])
            self.bump = (loop[i], _outward_normals(loop)[i], radius, amplitude)
        self.modes = []
        if "warp" in parts:
            for _ in range(3):
                where = self.center + rho * rng.uniform(-1.2, 1.2, 2)
                width = rho * rng.uniform(0.7, 1.5)
                push = rho * rng.uniform(0.03, 0.08) * _rot(rng.uniform(0, 2 * np.pi))[:, 0]
                self.modes.append((where, width, push))
        self.linear = np.eye(2)
        if "compression" in parts:
            u = _rot(rng.uniform(0, np.pi))
            self.linear = u @ np.diag([rng.uniform(0.85, 0.95), 1.0]) @ u.T @ self.linear
        if "shrinkage" in parts:
            self.linear = rng.uniform(0.90, 0.98) * self.linear
        # The rigid correction that makes G rigid-free over this section.
        self.fix_rotation, self.fix_from = np.eye(2), self.center
        image = self._global_raw(loop)
        angle = np.deg2rad(polar_rotation(_mean_gradient(loop, image)))
        self.fix_rotation = _rot(-angle)
        self.fix_from = area_centroid(image)

    def _global_raw(self, x: np.ndarray) -> np.ndarray:
        y = x.copy()
        for where, width, push in self.modes:
            y += np.exp(-((x - where) ** 2).sum(axis=1) / (2 * width**2))[:, None] * push
        return (y - self.center) @ self.linear.T + self.center

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self.bump is not None:
            at, normal, radius, amplitude = self.bump
            r = np.linalg.norm(x - at, axis=1) / radius
            wendland = np.where(r < 1, (1 - r) ** 4 * (4 * r + 1), 0.0)
            x = x + amplitude * wendland[:, None] * normal
        y = self._global_raw(x)
        return (y - self.fix_from) @ self.fix_rotation.T + self.center


def make_trial(kind: int, index: int, *, seed: int = 0, parts=None) -> Trial:
    """Trial ``index`` of ``KINDS[kind]``, fully determined by ``(seed, kind, index)``.

    ``parts`` overrides the kind's deformation components (``()``: rigid only).
    """
    parts = KINDS[kind][1] if parts is None else tuple(parts)
    unknown = set(parts) - set(COMPONENTS)
    if unknown:
        msg = f"unknown deformation components {sorted(unknown)}; choose from {COMPONENTS}"
        raise ValueError(msg)
    rng = np.random.default_rng([seed, kind, index])
    sections = list(outlines().values())
    loop = sections[index % len(sections)]
    n = LANDMARK_COUNTS[(index // len(sections)) % len(LANDMARK_COUNTS)]
    start = rng.integers(len(loop))
    landmarks = resample(np.roll(loop, -start, axis=0), n)
    deform = Deformation(rng, loop, parts)
    angle = rng.uniform(-90, 90)
    shift = 200 * np.sqrt(rng.uniform()) * _rot(rng.uniform(0, 2 * np.pi))[:, 0]
    c = deform.center
    truth = RigidTransform(angle, shift, c)
    fixed, moving = landmarks.copy(), truth(deform(landmarks))
    if "noise" in parts:
        sigma = rng.uniform(1, 3)
        fixed = fixed + rng.normal(0, sigma, fixed.shape)
        moving = moving + rng.normal(0, sigma, moving.shape)
    return Trial(fixed, moving, area_centroid(fixed), loop, truth(deform(loop)), truth, c)


def errors(estimate: RigidTransform, trial: Trial) -> tuple[float, float, float]:
    """(rotation error deg, centroid translation error px, TRE px)."""
    rotation = abs((estimate.angle_deg - trial.truth.angle_deg + 180) % 360 - 180)
    c = trial.true_center[None]
    translation = float(np.linalg.norm(estimate(c) - trial.truth(c)))
    back = estimate.inverse()(trial.moving_outline) - trial.truth.inverse()(trial.moving_outline)
    tre = float(np.sqrt((back**2).sum(axis=1).mean()))
    return rotation, translation, tre


# --------------------------------------------------------------------------
# Methods: each maps (fixed, moving, center) to a rigid transform.

Method = Callable[[np.ndarray, np.ndarray, np.ndarray], RigidTransform]


def _registered(**options) -> Method:
    return lambda f, m, c: register(f, m, center=c, **options).rigid


METHODS: dict[str, Method] = {
    "LS rigid": lambda f, m, c: register_procrustes(f, m, center=c).rigid,
    "IRLS rigid": lambda f, m, c: register_procrustes(f, m, center=c, robust=True).rigid,
    "paper": _registered(method="paper"),
    "TPS affine": _registered(method="paper", linear="affine"),
    "default": _registered(),
}


@contextlib.contextmanager
def _constant(name: str, value):
    """Set a threshold of :mod:`sectiontps.registration` for one call (sweeps only)."""
    old = getattr(registration, name)
    setattr(registration, name, value)
    try:
        yield
    finally:
        setattr(registration, name, old)


def _with(constants: dict, **options) -> Method:
    def method(f, m, c):
        with contextlib.ExitStack() as stack:
            for name, value in constants.items():
                stack.enter_context(_constant(name, value))
            return register(f, m, center=c, **options).rigid

    return method


def candidates() -> dict[str, Method]:
    """Option combinations of :func:`register` tried for the default.

    Spline-based rigid parts (the paper's source of the rigid transform) over
    smoothing, anchor and linear part, the leave-one-out robust mode at
    large smoothing (the best of them), and the robust linear fit
    (``rigid="robust"``) over its linear part, anchor and chi-squared level.
    """
    out = {}
    for linear in ("similarity", "auto"):
        for smoothing in ("auto", 0.0, 1.0, 100.0, 1e4):
            for anchor in ("similarity", "spline"):
                out[f"spline lin={linear} lam={smoothing} {anchor}"] = _registered(
                    method="paper", linear=linear, smoothing=smoothing, anchor=anchor
                )
    for threshold in (0.03, 0.05):
        out[f"spline lin=auto@{threshold} lam=1e4 spline LOO-robust"] = _with(
            {"ANISOTROPY_AFFINE": threshold},
            method="paper",
            linear="auto",
            smoothing=1e4,
            anchor="spline",
            drop_suspects=True,
        )
    for linear in ("similarity", "affine", "auto"):
        # (anchor="spline" with the robust rigid part is refused since this table showed it
        # 3x worse than least squares at the 95th percentile on bumps)
        out[f"robust lin={linear} similarity"] = _registered(linear=linear, anchor="similarity")
    for chi2 in (5.99, 9.21, 20.0, 50.0):
        out[f"robust lin=auto chi2>{chi2:g}"] = _with({"ANISOTROPY_CHI2": chi2})
    out["robust lin=auto + LOO-robust"] = _registered(drop_suspects=True)
    return out


# --------------------------------------------------------------------------
# Running and reporting


def run(methods: dict[str, Method], trials: int, kinds, *, seed: int = 0, progress=True):
    """``results[kind][method]``: (trials, 3) errors, NaN rows where the method raised.

    Also returns the seconds spent in each method and the failures
    ``{(kind, method): [(trial, message), ...]}``.
    """
    results: dict[str, dict[str, np.ndarray]] = {}
    seconds = dict.fromkeys(methods, 0.0)
    failures: dict[tuple[str, str], list] = {}
    for k in kinds:
        name = KINDS[k][0]
        rows = {m: np.full((trials, 3), np.nan) for m in methods}
        for i in range(trials):
            trial = make_trial(k, i, seed=seed)
            for m, method in methods.items():
                t0 = time.perf_counter()
                try:
                    rigid = method(trial.fixed, trial.moving, trial.center)
                except ValueError as error:  # RegistrationError is a ValueError
                    failures.setdefault((name, m), []).append((i, str(error)))
                    continue
                finally:
                    seconds[m] += time.perf_counter() - t0
                rows[m][i] = errors(rigid, trial)
        results[name] = rows
        if progress:
            print(f"  {name}: {trials} trials", file=sys.stderr, flush=True)
    return results, seconds, failures


TARGET_HALF = ("bump", "compression")


def target(kind: str) -> float:
    """The median TRE ratio to LS the default must reach on this kind."""
    return 0.5 if kind in TARGET_HALF else 1.05


def _stats(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Median and 95th percentile of each error over the trials that succeeded."""
    ok = e[np.isfinite(e).all(axis=1)]
    return np.median(ok, axis=0), np.percentile(ok, 95, axis=0)


def ratios(rows: dict[str, np.ndarray], method: str) -> tuple[float, float]:
    """(median, 95th percentile) TRE of ``method`` divided by LS rigid's."""
    (_, _, med), (_, _, p95) = _stats(rows[method])
    (_, _, ls_med), (_, _, ls_p95) = _stats(rows["LS rigid"])
    return float(med / ls_med), float(p95 / ls_p95)


def meets(rows, method, kind) -> bool:
    """The target, and no failure (a method that raises has not registered)."""
    med, p95 = ratios(rows, method)
    return med <= target(kind) and p95 <= 1.1 and bool(np.isfinite(rows[method]).all())


def print_table(results, methods, *, markdown=False):
    head = [
        "kind",
        "method",
        "rot med",
        "rot p95",
        "trans med",
        "trans p95",
        "TRE med",
        "TRE p95",
        "TRE/LS med",
        "TRE/LS p95",
        "failed",
    ]
    if markdown:
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
    else:
        print(f"{'kind':22s} {'method':10s} " + " ".join(f"{h:>9s}" for h in head[2:]))
    for kind, rows in results.items():
        for m in methods:
            med, p95 = _stats(rows[m])
            rm, rp = ratios(rows, m)
            failed = int((~np.isfinite(rows[m]).all(axis=1)).sum())
            cells = [
                f"{med[0]:.3f}",
                f"{p95[0]:.3f}",
                f"{med[1]:.3f}",
                f"{p95[1]:.3f}",
                f"{med[2]:.3f}",
                f"{p95[2]:.3f}",
                f"{rm:.2f}",
                f"{rp:.2f}",
                str(failed),
            ]
            if markdown:
                label = f"**{m}**" if m == "default" else m
                print(f"| {kind} | {label} | " + " | ".join(cells) + " |")
            else:
                print(f"{kind:22s} {m:10s} " + " ".join(f"{c:>9s}" for c in cells))
        if not markdown:
            print()


def print_summary(results, methods):
    """Markdown: TRE median / 95th percentile per kind and method, and default / LS."""
    print("| kind | " + " | ".join(methods) + " | default / LS |")
    print("|---|" + "---|" * (len(methods) + 1))
    for kind, rows in results.items():
        cells = []
        for m in methods:
            (_, _, med), (_, _, p95) = _stats(rows[m])
            failed = int((~np.isfinite(rows[m]).all(axis=1)).sum())
            cells.append(f"{med:.2f} / {p95:.2f}" + (f" ({failed} failed)" if failed else ""))
        rm, rp = ratios(rows, "default")
        print(f"| {kind} | " + " | ".join(cells) + f" | {rm:.2f} / {rp:.2f} |")


COLOURS = {
    "LS rigid": "#4c72b0",
    "IRLS rigid": "#55a868",
    "paper": "#c44e52",
    "TPS affine": "#dd8452",
    "default": "#222222",
}
FLOOR = 1e-3  # px: TRE below this (exact recoveries) is drawn at the floor


def plot(results, path):
    """TRE per kind and method: median (marker) and 5-95th percentile (bar), log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = list(results)
    methods = [m for m in COLOURS if m in next(iter(results.values()))]
    fig, ax = plt.subplots(figsize=(12, 5.2), layout="constrained")
    width = 0.8 / len(methods)
    for j, m in enumerate(methods):
        x = np.arange(len(kinds)) - 0.4 + (j + 0.5) * width
        tre = [results[k][m][:, 2][np.isfinite(results[k][m][:, 2])] for k in kinds]
        med = np.array([max(np.median(t), FLOOR) for t in tre])
        lo = np.array([max(np.percentile(t, 5), FLOOR) for t in tre])
        hi = np.array([max(np.percentile(t, 95), FLOOR) for t in tre])
        ax.errorbar(
            x,
            med,
            yerr=[med - lo, hi - med],
            fmt="o",
            ms=5,
            capsize=2,
            lw=1.2,
            color=COLOURS[m],
            label=m,
        )
    ax.set_yscale("log")
    ax.set_ylim(FLOOR / 1.5, None)
    ax.set_xticks(np.arange(len(kinds)), kinds, rotation=30, ha="right")
    ax.set_ylabel("TRE of the rigid estimate (px)")
    ax.grid(axis="y", which="major", alpha=0.3)
    for k in range(1, len(kinds)):
        ax.axvline(k - 0.5, color="0.85", lw=0.8)
    trials = len(next(iter(results.values()))["LS rigid"])
    fig.suptitle(
        "Rigid misalignment recovered from deformed frog sections: TRE, median and "
        f"5-95th percentile of {trials} trials per kind ({FLOOR:g} px = exact)"
    )
    fig.legend(loc="outside lower center", ncol=len(methods), frameon=False)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def landmark_count(index: int) -> int:
    """The number of landmarks trial ``index`` uses (the same rule as :func:`make_trial`)."""
    return LANDMARK_COUNTS[(index // len(outlines())) % len(LANDMARK_COUNTS)]


def print_by_count(results, method="default"):
    """Median TRE ratio of ``method`` to LS for each landmark count."""
    print(f"{method} / LS rigid, median TRE, by number of landmarks")
    print(f"  {'kind':22s}" + "".join(f"  n = {n:3d}" for n in LANDMARK_COUNTS))
    for kind, rows in results.items():
        index = np.array([landmark_count(i) for i in range(len(rows[method]))])
        cells = []
        for n in LANDMARK_COUNTS:
            sub = {m: rows[m][index == n] for m in (method, "LS rigid")}
            cells.append(f"{ratios(sub, method)[0]:9.2f}" if len(sub[method]) else "        -")
        print(f"  {kind:22s}" + "".join(cells))


def print_verdict(results, method="default"):
    print(
        f"target for {method!r}: median TRE <= 0.5x LS on bump and compression, <= 1.05x "
        "elsewhere; 95th percentile <= 1.1x LS everywhere; no failure"
    )
    missed = 0
    for kind, rows in results.items():
        med, p95 = ratios(rows, method)
        ok = meets(rows, method, kind)
        missed += not ok
        print(
            f"  {kind:22s} median {med:5.2f} (<= {target(kind):.2f})  p95 {p95:5.2f} (<= 1.10)"
            f"  {'ok' if ok else 'MISSED'}"
        )
    print(f"  {len(results) - missed} of {len(results)} kinds meet the target")


def print_candidates(results, names):
    kinds = list(results)
    print(
        "candidates: TRE ratio to LS rigid, median / 95th percentile, per kind "
        "(* = misses its target)"
    )
    print(f"{'':58s}" + " ".join(f"{k[:11]:>11s}" for k in kinds) + "  met")
    for m in names:
        cells, met = [], 0
        for kind in kinds:
            med, p95 = ratios(results[kind], m)
            ok = meets(results[kind], m, kind)
            met += ok
            cells.append(f"{med:4.2f}/{p95:4.2f}{' ' if ok else '*'}")
        print(f"{m[:57]:58s}" + " ".join(f"{c:>11s}" for c in cells) + f"  {met}")


def speed(repeats: int = 200):
    """Median ms per registration of each method at n = 31 and n = 100."""
    rng = np.random.default_rng(1)
    loop = outlines()["body_z80"]
    print(
        f"ms per registration (median of {repeats} runs, one process, body_z80 outline, 1 px noise)"
    )
    for n in (31, 100):
        fixed = resample(loop, n)
        moving = fixed @ _rot(0.3).T + rng.normal(0, 1, fixed.shape) + 50
        c = area_centroid(fixed)
        line = []
        for m, method in METHODS.items():
            method(fixed, moving, c)  # warm up (imports, thread pools)
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                method(fixed, moving, c)
                times.append(time.perf_counter() - t0)
            line.append(f"{m} {1e3 * np.median(times):.2f}")
        print(f"  n = {n:3d}: " + ", ".join(line))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=200, help="trials per kind (200)")
    parser.add_argument("--quick", action="store_true", help="40 trials per kind")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--kinds", default="all-kinds", help="comma-separated kind names (default: every kind)"
    )
    parser.add_argument(
        "--candidates",
        action="store_true",
        help="also run the option combinations tried for the default",
    )
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    parser.add_argument("--speed", action="store_true", help="only time the methods")
    parser.add_argument("--plot", metavar="PNG", help="also draw the TRE per kind to this file")
    args = parser.parse_args(argv)
    if args.speed:
        speed()
        return 0
    trials = 40 if args.quick else args.trials
    names = [k for k, _ in KINDS]
    if args.kinds == "all-kinds":
        kinds = list(range(len(KINDS)))
    else:
        wanted = args.kinds.split(",")
        unknown = [w for w in wanted if w not in names]
        if unknown:
            parser.error(f"unknown kinds {unknown}; choose from {names}")
        kinds = [names.index(w) for w in wanted]
    methods = dict(METHODS)
    if args.candidates:
        methods.update(candidates())
    t0 = time.perf_counter()
    results, seconds, failures = run(methods, trials, kinds, seed=args.seed)
    print(
        f"{trials} trials per kind, seed {args.seed}, {time.perf_counter() - t0:.0f} s; "
        f"landmarks n in {LANDMARK_COUNTS}, {len(outlines())} frog section outlines; "
        "errors: rotation deg, centroid translation px, TRE px"
    )
    shown = list(METHODS)
    if args.markdown:
        print("TRE (px), median / 95th percentile:\n")
        print_summary(results, shown)
        print()
    print_table(results, shown, markdown=args.markdown)
    print_verdict(results)
    print_by_count(results)
    if args.plot:
        plot(results, args.plot)
        print(f"wrote {args.plot}")
    count = trials * len(kinds)
    print(
        "ms per registration in this run: "
        + ", ".join(f"{m} {1e3 * seconds[m] / count:.2f}" for m in shown)
    )
    for (kind, m), items in failures.items():
        if m in shown:
            trial, message = items[0]
            print(f"{m} failed on {len(items)} {kind} trials, e.g. trial {trial}: {message}")
    if args.candidates:
        print()
        print_candidates(results, list(methods))
    return 0


if __name__ == "__main__":
    sys.exit(main())
