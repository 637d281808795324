"""Mesh adaptation on the bunny point cloud at k = 1,500, warm: the whole
``adapt`` call (50 iterations, then the sliver and steep passes) and the 50
iterations' own share (springs, re-projection onto the surface, fold checks),
each with the OpenCL step and with the NumPy reference step in the same run;
the whole call without the last passes, and on a surface just made (as
estimate calls it: the surface's quadric fits are made on first use); the
angle statistics before and after.

    python bench/bench_adapt.py [--quick] > bench/results/adapt.md
"""

from __future__ import annotations

import argparse

from _common import DATA, best_of
from topoest_cl import estimate, io
from topoest_cl.adapt import adapt
from topoest_cl.normals import point_normals
from topoest_cl.report import quality
from topoest_cl.surface import PointSurface


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    pts = io.read_points(DATA / "stanford-bunny.obj")
    k = 1500
    if args.quick:
        pts, k = pts[::4], 150
    r = estimate(pts, k, adapt_iterations=0)
    surf = PointSurface(pts, point_normals(pts))
    adapt(r.vertices, r.faces, surf, iterations=2)  # build the kernel, fit the surface once
    # best of 15: run to run this machine's timings vary by 25 % and more
    reps = 3 if args.quick else 15
    steps = []

    def full():
        out = adapt(r.vertices, r.faces, surf, iterations=50)
        steps.append(out.timings["iterations"])
        return out

    t_k, a = best_of(full, reps)
    t_k0, _ = best_of(lambda: adapt(r.vertices, r.faces, surf, iterations=50, sliver_deg=0.0), reps)
    t_ks, _ = best_of(lambda: adapt(r.vertices, r.faces, surf, iterations=50, steep_cos=None), reps)
    np_steps = []

    def numpy_ref():
        out = adapt(r.vertices, r.faces, surf, iterations=50, use_kernel=False)
        np_steps.append(out.timings["iterations"])
        return out

    t_np, _ = best_of(numpy_ref, 3)
    # as estimate calls it: on a surface just made (made untimed), whose
    # quadric fits and sample grid come on first use
    normals = point_normals(pts)
    t_cold = float("inf")
    for _ in range(3 if args.quick else 5):
        fresh = PointSurface(pts, normals)
        t_cold = min(t_cold, best_of(lambda: adapt(r.vertices, r.faces, fresh, iterations=50), 1)[0])
    it_k, it_np = min(steps), min(np_steps)
    print(f"bunny points k={k}: V={len(r.vertices)} T={len(r.faces)}; warm, best of {reps} (NumPy: of 3)")
    print()
    print("| adaptation, 50 iterations | OpenCL ms | NumPy reference ms | NumPy / OpenCL |")
    print("|---|---:|---:|---:|")
    print(f"| the 50 iterations (springs, re-projection, fold checks) | {1e3 * it_k:.1f} | {1e3 * it_np:.1f} | {it_np / it_k:.2f}x |")
    print(f"| the whole call (the iterations, then the sliver and steep passes) | {1e3 * t_k:.1f} | {1e3 * t_np:.1f} | {t_np / t_k:.2f}x |")
    print(f"| the whole call without the sliver pass | {1e3 * t_k0:.1f} | | |")
    print(f"| the whole call without the steep pass ({a.steep_moved} nodes moved with it) | {1e3 * t_ks:.1f} | | |")
    print(f"| the whole call on a surface just made (its fits made on first use, as in estimate) | {1e3 * t_cold:.1f} | | |")
    # the quality targets are set at k = 800 (estimate, seed 0)
    k_q = 100 if args.quick else 800
    e = estimate(pts, k_q)
    rows = (
        (f"k = {k}", quality(r.vertices, r.faces), quality(a.vertices, r.faces)),
        (f"k = {k_q}", quality(e.initial_vertices, e.faces), quality(e.vertices, e.faces)),
    )
    print("| quality | before | after |")
    print("|---|---:|---:|")
    for label, b, q in rows:
        for key in ("angles_45_75", "min_angle", "mean_q", "valence6"):
            print(f"| {label}: {key} | {b[key]:.3f} | {q[key]:.3f} |")
    print()
    print("largest displacement per iteration (first, 10th, last):", a.max_displacement[[0, 9, -1]])


if __name__ == "__main__":
    main()
