"""Mesh adaptation: 50 iterations on the bunny point cloud at k = 1,500, OpenCL
spring step against the NumPy reference step in the same run (re-projection
included in both), the 50 steps' own share, the same without the last
passes (slivers, steep faces), the same on a surface just made (as estimate
calls it: the surface's quadric fits are made on first use), plus the angle
statistics before and after.

    python bench/bench_adapt.py [--quick]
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
    t_np, _ = best_of(lambda: adapt(r.vertices, r.faces, surf, iterations=50, use_kernel=False), 3)
    # as estimate calls it: on a surface just made (made untimed), whose
    # quadric fits and sample grid come on first use
    normals = point_normals(pts)
    t_cold = float("inf")
    for _ in range(3 if args.quick else 5):
        fresh = PointSurface(pts, normals)
        t_cold = min(t_cold, best_of(lambda: adapt(r.vertices, r.faces, fresh, iterations=50), 1)[0])
    print(f"bunny points k={k}: V={len(r.vertices)} T={len(r.faces)}")
    print("| 50 iterations, warm | ms |")
    print("|---|---:|")
    print(f"| OpenCL spring step + re-projection | {1e3 * t_k:.1f} |")
    print(f"| of which the 50 steps alone (springs, re-projection, fold checks) | {1e3 * min(steps):.1f} |")
    print(f"| the same without the sliver pass | {1e3 * t_k0:.1f} |")
    print(f"| the same without the steep pass ({a.steep_moved} nodes moved with it) | {1e3 * t_ks:.1f} |")
    print(f"| the same on a surface just made (its fits made on first use, as in estimate) | {1e3 * t_cold:.1f} |")
    print(f"| NumPy reference step + re-projection | {1e3 * t_np:.1f} |")
    print(f"| ratio (NumPy / OpenCL) | {t_np / t_k:.2f}x |")
    b, q = quality(r.vertices, r.faces), quality(a.vertices, r.faces)
    print("| quality | before | after |")
    print("|---|---:|---:|")
    for key in ("angles_45_75", "min_angle", "mean_q", "valence6"):
        print(f"| {key} | {b[key]:.3f} | {q[key]:.3f} |")
    print("largest displacement per iteration (first, 10th, last):", a.max_displacement[[0, 9, -1]])


if __name__ == "__main__":
    main()
