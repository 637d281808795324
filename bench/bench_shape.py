"""What the shape check costs (pipeline._shape_rounds: the reference's dual
and, where the mesh differs from it, the refinement rounds).

    python bench/bench_shape.py [--quick]

Each data file as a point cloud (and as a mesh where it has faces) at
K = 50, 100, 200, 400, seed 0: ``estimate`` end to end with the check and
with it switched off (no reference), in the same run, alternating, best of
3, warm.  Prints a Markdown table: both times, their ratio, the
reference's own time, and genus / loops with and without the check.
"""

from __future__ import annotations

import argparse
import time

from _common import DATA
import topoest_cl.pipeline as pipeline
from topoest_cl import estimate, io

FILES = ("stanford-bunny.obj", "rocker-arm.obj", "fandisk.obj", "bun000.ply")


def _no_reference(prep, part, k, **kw):
    return None, 0.0


def timed(data, k: int, check: bool, repeat: int):
    """Best wall time (s) of ``repeat`` runs and the last result."""
    saved = pipeline._reference_shape
    if not check:
        pipeline._reference_shape = _no_reference
    try:
        best, out = float("inf"), None
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = estimate(data, k)
            best = min(best, time.perf_counter() - t0)
        return best, out
    finally:
        pipeline._reference_shape = saved


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    files = FILES[2:3] if args.quick else FILES
    ks = (50,) if args.quick else (50, 100, 200, 400)
    repeat = 1 if args.quick else 3
    print("| input | K | with check (s) | without (s) | ratio | reference (s) | genus/loops with | without | shape rounds |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in files:
        path = DATA / name
        v, f = io.read_mesh(path) if name.endswith(".obj") else (io.read_points(path), None)
        for mode in ("points", "mesh") if f is not None else ("points",):
            data = v if mode == "points" else (v, f)
            estimate(data, ks[0])  # kernels built, caches warm
            for k in ks:
                # alternating: the second of two back-to-back runs is often the slower
                t_off, r_off = timed(data, k, False, repeat)
                t_on, r_on = timed(data, k, True, repeat)
                t_off2, _ = timed(data, k, False, repeat)
                t_off = min(t_off, t_off2)
                print(
                    f"| {name} {mode} | {k} | {t_on:.3f} | {t_off:.3f} | {t_on / t_off:.2f} | {r_on.timings['reference']:.3f} "
                    f"| {r_on.stats['genus']}/{r_on.stats['boundary_loops']} | {r_off.stats['genus']}/{r_off.stats['boundary_loops']} "
                    f"| {r_on.stats['shape_rounds']} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
