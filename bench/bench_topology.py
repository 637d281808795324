"""Stage timings of the topology core (stages 2-4) and the input-to-mesh error.

    python bench/bench_topology.py [--quick]

Bunny point cloud (vertices of ../shared/data/stanford-bunny.obj) at k = 800,
seeds 0-4, warm (kernels built, a first run discarded), best of 3 per seed;
refinement rounds (a re-partition and a whole new meshing round) count
towards stages 2-4.  The mean distance from
every input point to the output mesh is exact point-to-triangle distance
(open3d RaycastingScene), in % of the bounding-box diagonal.
"""

from __future__ import annotations

import argparse

import numpy as np

from _common import DATA
from topoest_cl import estimate, io

STAGES_2_4 = ("subcluster", "adjacency", "polyhedron", "mesh")


def mean_distance_pct(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> tuple[float, float]:
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
    diag = float(np.linalg.norm(np.ptp(points, axis=0)))
    return 100 * float(d.mean()) / diag, 100 * float(d.max()) / diag


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    pts = io.read_points(DATA / "stanford-bunny.obj")
    k = 800
    if args.quick:
        pts, k = pts[::4], 100
    estimate(pts, k)
    print(f"bunny points n={len(pts):,} k={k}; per seed the best of {1 if args.quick else 3} warm runs (ms)")
    print("| seed | T | loops | subcluster | adjacency | polyhedron | mesh | refinement rounds | stages 2-4 with refinement |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    totals = []
    best = None
    for seed in range(1 if args.quick else args.seeds):
        runs = [estimate(pts, k, seed=seed) for _ in range(1 if args.quick else 3)]

        def cost(r) -> float:
            return sum(r.timings[s] for s in STAGES_2_4) + r.timings.get("refine", 0.0)

        b = min(runs, key=cost)
        best = best or b
        t = b.timings
        totals.append(cost(b))
        cells = " | ".join(f"{1e3 * t[s]:.1f}" for s in STAGES_2_4)
        print(f"| {seed} | {b.stats['T']} | {b.stats['boundary_loops']} | {cells} | {1e3 * t.get('refine', 0.0):.1f} | {1e3 * cost(b):.1f} |")
    print(f"stages 2-4 with refinement: median {1e3 * float(np.median(totals)):.1f} ms, largest {1e3 * max(totals):.1f} ms (target 150)")
    t = best.timings
    print(f"seed 0: normals {1e3 * t['normals']:.1f}, surface {1e3 * t['surface']:.1f}, partition {1e3 * t['partition']:.1f}, total {1e3 * t['total']:.1f} ms")
    for name, verts in (("fan mesh (before adaptation)", best.initial_vertices), ("after 50 adaptation steps", best.vertices)):
        mean, mx = mean_distance_pct(pts, verts, best.faces)
        print(f"input-to-mesh distance, {name}: mean {mean:.3f} %, max {mx:.3f} % of the bounding-box diagonal")


if __name__ == "__main__":
    main()
