"""Large landmark sets: the low-rank path of ``register`` against the dense one.

Each measurement runs in a child process of its own (``python bench/large.py
--child ...``), so its peak resident memory (``VmHWM``, imports included) and
CPU time are its own. The landmarks are scattered over a 100 x 100 section,
turned 20 degrees, shifted (5, -3), bent by ``0.5 sin(x / 17)`` and given
0.2 units of noise; the object size is the diagonal of their bounding box.

Run:  python bench/large.py            (3,000 and 10,000 both ways, 50,000 low-rank)
      python bench/large.py --quick    (without the dense 10,000 solve, which takes minutes)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: (n, centres) pairs measured; "all" is the dense fit.
CASES = ((3000, "all"), (3000, 1000), (3000, 500), (10_000, "all"), (10_000, 1000), (10_000, 500),
         (50_000, 1000), (50_000, 500))
NOISE = 0.2
SEED = 2


def landmarks(n: int, seed: int = SEED) -> tuple[np.ndarray, np.ndarray]:
    """``n`` scattered landmarks and their turned, shifted, bent and noisy images."""
    rng = np.random.default_rng(seed)
    fixed = rng.uniform(0, 100, (n, 2))
    turn = np.radians(20)
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    moving = fixed @ rot.T + [5.0, -3.0] + 0.5 * np.sin(fixed / 17) + rng.normal(0, NOISE, (n, 2))
    return fixed, moving


def _peak_rss() -> int:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    import resource  # pragma: no cover - not Linux

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def child(n: int, centres) -> dict:
    """One default ``register`` call; what it gave and what it cost.

    Its rigid part is the robust linear fit's (``rigid="robust"``, the
    default); the spline's own (``rigid="spline"``: rotation of its linear
    part about C, C moved to S(C)) is taken from ``reg.tps``, fitted either way.
    """
    import os

    from sectiontps import register

    fixed, moving = landmarks(n)
    cpu0, wall0 = os.times(), time.perf_counter()
    reg = register(fixed, moving, centres=centres)
    wall = time.perf_counter() - wall0
    cpu1 = os.times()
    lin, c = reg.tps.linear, reg.center
    return {
        "n": n, "centres": centres, "wall": wall,
        "cpu": (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system),
        "peak": _peak_rss(), "smoothing": reg.options["smoothing_used"],
        "size": float(np.hypot(*np.ptp(fixed, axis=0))),
        "residual": float(np.sqrt(np.mean(np.sum((reg.warp(fixed) - moving) ** 2, axis=1)))),
        "robust": (reg.rotation_deg, reg.translation.tolist()),
        "spline": (float(np.degrees(np.arctan2(lin[1, 0], lin[0, 0]))),
                   (lin @ c + reg.tps.offset - c).tolist()),
    }


def measure(n: int, centres) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(n), str(centres)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _versus(row: dict, ref: dict | None, rigid: str) -> str:
    """Rotation and translation differences from the dense fit's, degrees and % of the object size."""
    if ref is None or row is ref:
        return "- | -"
    rot, shift = row[rigid][0] - ref[rigid][0], np.subtract(row[rigid][1], ref[rigid][1])
    return f"{rot:+.1e} | {100 * np.hypot(*shift) / row['size']:.1e}"


def table(rows: list[dict]) -> str:
    dense = {r["n"]: r for r in rows if r["centres"] == "all"}
    lines = [
        "| n | centres | wall s | CPU s | peak RSS MiB | lambda | RMS residual "
        "| robust rigid: rotation - dense, deg | translation - dense, % "
        "| spline rigid: rotation - dense, deg | translation - dense, % |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ref = dense.get(r["n"])
        lines.append(
            f"| {r['n']:,} | {r['centres']} | {r['wall']:.1f} | {r['cpu']:.1f} | {r['peak'] / 2**20:.0f} "
            f"| {r['smoothing']:.3g} | {r['residual']:.4f} | {_versus(r, ref, 'robust')} "
            f"| {_versus(r, ref, 'spline')} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the dense 10,000-landmark solve")
    parser.add_argument("--child", nargs=2, metavar=("N", "CENTRES"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        n, centres = args.child
        print(json.dumps(child(int(n), centres if centres in ("all", "auto") else int(centres))))
        return
    rows = []
    for n, centres in CASES:
        if args.quick and n >= 10_000 and centres == "all":
            continue
        rows.append(measure(n, centres))
        print(f"n={n} centres={centres}: {rows[-1]['wall']:.1f} s", file=sys.stderr)
    print(table(rows))


if __name__ == "__main__":
    main()
