"""Stage timings of the topology core (stages 2-4) and the input-to-mesh error.

    python bench/bench_topology.py [--quick]

Bunny point cloud (vertices of ../shared/data/stanford-bunny.obj) at k = 800,
warm (kernels built, a first run discarded), best of 3.  The mean distance from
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
    args = ap.parse_args()
    pts = io.read_points(DATA / "stanford-bunny.obj")
    k = 800
    if args.quick:
        pts, k = pts[::4], 100
    estimate(pts, k)
    runs = [estimate(pts, k) for _ in range(1 if args.quick else 3)]
    best = min(runs, key=lambda r: sum(r.timings[s] for s in STAGES_2_4))
    t = best.timings
    print(f"bunny points n={len(pts):,} k={k}: T={best.stats['T']} V={best.stats['V']} genus={best.stats['genus']} loops={best.stats['boundary_loops']}")
    print("| stage | ms |")
    print("|---|---:|")
    for s in ("normals", "surface", "partition", *STAGES_2_4):
        print(f"| {s} | {1e3 * t[s]:.1f} |")
    print(f"| stages 2-4 together | {1e3 * sum(t[s] for s in STAGES_2_4):.1f} |")
    print(f"| total | {1e3 * t['total']:.1f} |")
    for name, verts in (("fan mesh (before adaptation)", best.initial_vertices), ("after 50 adaptation steps", best.vertices)):
        mean, mx = mean_distance_pct(pts, verts, best.faces)
        print(f"input-to-mesh distance, {name}: mean {mean:.3f} %, max {mx:.3f} % of the bounding-box diagonal")


if __name__ == "__main__":
    main()
