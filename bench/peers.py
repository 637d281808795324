"""topoest_cl against its peers, same machine, same run, equal triangle counts.

    python bench/peers.py [--quick] [--out DIR] [--repeat 3]

Inputs: the bunny point cloud, the bunny mesh and the rocker arm (points and
mesh); targets of about 600, 4,800 and 9,000 triangles.  Peers: pyacvd (mesh
input), Instant Meshes (pyinstantmeshes; points and mesh), Open3D screened
Poisson + quadric decimation and ball pivoting + quadric decimation (points),
PyMeshLab screened Poisson + isotropic explicit remeshing (points) and quadric
edge collapse (mesh).  A peer that does not import is skipped with its reason;
one that fails on an input gets a row with its own error (the pyinstantmeshes
wheel reads no point cloud: "No faces found").
Each method: wall time of the method call only (best of --repeat; our kernels
warm, normals included for us and for the point-cloud peers that need them),
and the bench's own counts of non-manifold edges and vertices, genus,
boundary loops, angle statistics and distances (metrics.error_report).
Writes ``peers.md``, ``peers.json`` and ``peers.png`` into DIR.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import numpy as np

from _common import DATA
from topoest_cl import estimate, io, metrics
from topoest_cl.topology import analyse


# ---------------------------------------------------------------- methods: (points, faces|None, T) -> (V, F)


def ours(pts, faces, T, k=None):
    k = max(10, int(round(T / 5.95))) if k is None else k
    r = estimate(pts if faces is None else (pts, faces), k)
    return r.vertices, r.faces


def calibrated_k(pts, faces, T) -> int:
    """Our k for about ``T`` faces, set before the timed runs.  A mesh has
    about 6 k faces, more where thin parts need more patches (the bunny's
    ears: k = 101 gives 942 from the points, 989 from the mesh); k is then
    scaled by the target over the faces of a trial run, and the run nearer
    the target is kept."""
    k0 = max(10, int(round(T / 5.95)))
    t0 = len(ours(pts, faces, T, k0)[1])
    if abs(t0 - T) <= 0.1 * T:
        return k0
    k1 = max(10, int(round(k0 * T / t0)))
    t1 = len(ours(pts, faces, T, k1)[1])
    return k1 if abs(t1 - T) < abs(t0 - T) else k0


def _o3d_normals(pts):
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(16))
    pc.orient_normals_consistent_tangent_plane(16)
    return pc


def _decimate(m, T):
    m = m.simplify_quadric_decimation(int(T))
    m.remove_unreferenced_vertices()
    return np.asarray(m.vertices, np.float64), np.asarray(m.triangles, np.int64)


def o3d_poisson(pts, faces, T):
    import open3d as o3d

    pc = _o3d_normals(pts)
    m, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pc, depth=8)
    return _decimate(m, T)


def o3d_ball_pivoting(pts, faces, T):
    import open3d as o3d

    pc = _o3d_normals(pts)
    d = np.asarray(pc.compute_nearest_neighbor_distance()).mean()
    m = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(pc, o3d.utility.DoubleVector([1.5 * d, 3 * d, 6 * d]))
    return _decimate(m, T)


def _in_child(fn, *args):
    """Run ``fn(*args) -> (V, F)`` in a forked process: a peer that crashes
    (segfault) becomes a failed row instead of ending the bench."""
    import multiprocessing as mp
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r.npz"

        err = Path(tmp) / "error.txt"

        def run():
            t0 = time.perf_counter()
            try:
                v, f = fn(*args)
            except Exception as exc:  # the parent reports it
                err.write_text(f"{type(exc).__name__}: {exc}")
                raise
            np.savez(out, v=v, f=f, t=time.perf_counter() - t0)

        p = mp.get_context("fork").Process(target=run)
        p.start()
        p.join()
        if err.exists():
            raise RuntimeError(err.read_text())
        if p.exitcode != 0 or not out.exists():
            raise RuntimeError(f"crashed (exit code {p.exitcode})")
        r = np.load(out)
        return float(r["t"]), (r["v"], r["f"])


def instant_meshes(pts, faces, T):
    return _in_child(_instant_meshes, pts, faces, T)


def _instant_meshes(pts, faces, T):
    import tempfile

    import pyinstantmeshes

    opts = dict(target_face_count=int(T), rosy=6, posy=3, deterministic=True)
    if faces is None:
        # Instant Meshes meshes point clouds, but this wheel's readers take
        # none: its OBJ reader keeps only vertices that faces use (V = 0, then
        # a floating-point exception; remesh() with no faces goes the same
        # way), its PLY reader refuses a file without faces.  The PLY is
        # tried, so that the row says why
        with tempfile.TemporaryDirectory() as tmp:
            ply = Path(tmp) / "in.ply"
            head = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
            ply.write_bytes(head.encode() + pts.astype("<f4").tobytes())
            try:
                v, F = pyinstantmeshes.remesh_file(str(ply), str(Path(tmp) / "out.obj"), **opts)
            except RuntimeError as exc:
                if "No faces found" not in str(exc):
                    raise
                raise RuntimeError("reads no point cloud: 'No faces found'") from None
    else:
        v, F = pyinstantmeshes.remesh(pts.astype(np.float32), faces.astype(np.int32), **opts)
    return np.asarray(v, np.float64), np.asarray(F, np.int64)


def pyacvd_cluster(pts, faces, T):
    import pyacvd
    import pyvista as pv

    mesh = pv.PolyData(pts, np.c_[np.full(len(faces), 3), faces].reshape(-1))
    c = pyacvd.Clustering(mesh)
    c.subdivide(3)
    c.cluster(int(T // 2))
    out = c.create_mesh()
    return np.asarray(out.points, np.float64), np.asarray(out.faces).reshape(-1, 4)[:, 1:].astype(np.int64)


def _ms_result(ms):
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64)


def meshlab_poisson_remesh(pts, faces, T):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=pts))
    ms.compute_normal_for_point_clouds(k=16)
    ms.generate_surface_reconstruction_screened_poisson(depth=8)
    v, f = _ms_result(ms)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    edge = np.sqrt(4 * area / (np.sqrt(3) * T))  # equilateral triangles of the target count
    ms.meshing_isotropic_explicit_remeshing(targetlen=pymeshlab.PureValue(edge), iterations=5)
    return _ms_result(ms)


def meshlab_quadric(pts, faces, T):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=pts, face_matrix=faces.astype(np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(T), preservetopology=True)
    return _ms_result(ms)


POINT_METHODS = {
    "topoest_cl": ours,
    "Instant Meshes": instant_meshes,
    "Open3D Poisson + decimation": o3d_poisson,
    "Open3D ball pivoting + decimation": o3d_ball_pivoting,
    "PyMeshLab Poisson + remeshing": meshlab_poisson_remesh,
}
MESH_METHODS = {
    "topoest_cl": ours,
    "pyacvd": pyacvd_cluster,
    "Instant Meshes": instant_meshes,
    "PyMeshLab quadric edge collapse": meshlab_quadric,
}


def measure(fn, pts, faces, T, repeat):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(pts, faces, T)
        t = time.perf_counter() - t0
        if isinstance(out[0], float):  # run in a child: its own timing of the call
            t, out = out
        best = min(best, t)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="one small case (smoke test)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bv, bf = io.read_mesh(DATA / "stanford-bunny.obj")
    bp = io.read_points(DATA / "stanford-bunny.obj")
    rv, rf = io.read_mesh(DATA / "rocker-arm.obj")
    inputs = [
        ("bunny points", bp, None),
        ("bunny mesh", bv, bf),
        ("rocker arm points", rv, None),
        ("rocker arm mesh", rv, rf),
    ]
    targets = [600, 4800, 9000]
    repeat = args.repeat
    if args.quick:
        inputs, targets, repeat = [("bunny points", bp[::3], None), ("bunny mesh", bv, bf)], [600], 1
    estimate(bp[::4], 100, adapt_iterations=2)  # our kernels warm
    rows, shots = [], []
    for name, pts, faces in inputs:
        methods = POINT_METHODS if faces is None else MESH_METHODS
        for T in targets:
            base = None
            for mname, fn in methods.items():
                k_ours = None
                try:
                    if fn is ours:
                        k_ours = calibrated_k(pts, faces, T)
                        fn = functools.partial(ours, k=k_ours)
                    t, (v, f) = measure(fn, pts, faces, T, repeat)
                except ImportError as exc:
                    print(f"skip {mname}: does not import ({exc})", flush=True)
                    continue
                except Exception as exc:  # a peer failing is a result, not a crash of the bench
                    print(f"{mname} on {name} T={T}: failed ({type(exc).__name__}: {exc})", flush=True)
                    rows.append({"input": name, "target": T, "method": mname, "failed": str(exc)})
                    continue
                topo = analyse(v, f)
                rep = metrics.error_report(pts, v, f, faces, samples=100_000) if len(f) else {}
                row = {
                    "input": name, "target": T, "method": mname, "seconds": t, "T": int(len(f)), "k": k_ours,
                    "nm_edges": topo.non_manifold_edges, "nm_vertices": topo.non_manifold_vertices,
                    "manifold": topo.non_manifold_edges == 0 and topo.non_manifold_vertices == 0,
                    "oriented": topo.oriented, "genus": topo.genus, "loops": topo.boundary_loops, "components": topo.components,
                    **{k: rep.get(k) for k in ("angles_45_75", "min_angle", "mean_q", "valence6", "usiad", "max", "hausdorff")},
                }
                if mname == "topoest_cl":
                    base = t
                row["ratio"] = t / base if base else None
                rows.append(row)
                print(f"{name} T~{T} {mname}: {t:.3f} s, T={row['T']}, manifold={row['manifold']}, genus={row['genus']}, loops={row['loops']}", flush=True)
                if T == targets[len(targets) // 2]:
                    shots.append((f"{name}\n{mname} (T = {len(f)})", v, f))
    head = "| input | T target | method | seconds | x ours | T | non-manifold e/v | genus | loops | comp. | angles 45-75 | min angle | mean Q | val. 6 | mean dist % | max dist % | Hausdorff % |"
    lines = ["# Peers on this machine", "", f"Method call only, best of {repeat}; distances in % of the bounding-box diagonal.",
             "Our k is set before the timed runs, from trial runs, for the face count nearest the target (`calibrated_k`).", "", head, "|" + "---|" * 17]
    for r in rows:
        if "failed" in r:
            lines.append(f"| {r['input']} | {r['target']} | {r['method']} | failed: {r['failed'][:60]} |" + " |" * 13)
            continue
        f2 = lambda x, s="{:.3f}": "-" if x is None else s.format(x)  # noqa: E731
        meth = r["method"] if r.get("k") is None else f"{r['method']} (k = {r['k']})"
        lines.append(
            f"| {r['input']} | {r['target']} | {meth} | {r['seconds']:.3f} | {f2(r['ratio'], '{:.1f}')} | {r['T']} "
            f"| {r['nm_edges']}/{r['nm_vertices']} | {r['genus']} | {r['loops']} | {r['components']} | {f2(r['angles_45_75'], '{:.1%}')} "
            f"| {f2(r['min_angle'], '{:.1f}')} | {f2(r['mean_q'])} | {f2(r['valence6'], '{:.1%}')} | {f2(r['usiad'], '{:.4f}')} | {f2(r['max'], '{:.3f}')} | {f2(r['hausdorff'], '{:.3f}')} |"
        )
    md = "\n".join(lines) + "\n"
    (out / "peers.md").write_text(md)
    (out / "peers.json").write_text(json.dumps(rows, indent=2, default=float) + "\n")
    _panel(shots, out / "peers.png")
    print(md)


def _panel(shots, path: Path) -> None:
    """The meshes of the middle target side by side (the package's rasteriser)."""
    import open3d as o3d

    from topoest_cl._raster import rasterize
    from topoest_cl.viz import _edges, camera

    tiles, titles = [], []
    for title, v, f in shots:
        if len(f) == 0:
            continue
        centre, eye, up = camera(v, (0.0, 0.0, 1.0))
        items = [{"kind": "mesh", "vertices": v, "colors": np.tile([0.78, 0.74, 0.66], (len(v), 1)), "triangles": f},
                 {"kind": "lines", "vertices": v, "colors": np.tile([0.15, 0.15, 0.2], (len(_edges(f)), 1)), "lines": _edges(f)}]
        tiles.append(rasterize(items, centre, eye, up, 320, 240))
        titles.append(title)
    if not tiles:
        return
    cols = 5
    rows_ = -(-len(tiles) // cols)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # no captions without matplotlib: the bare grid
        canvas = np.full((rows_ * 240, cols * 320, 3), 255, np.uint8)
        for i, t in enumerate(tiles):
            r, c = divmod(i, cols)
            canvas[r * 240 : (r + 1) * 240, c * 320 : (c + 1) * 320] = t
        o3d.io.write_image(str(path), o3d.geometry.Image(canvas))
        return
    fig, axes = plt.subplots(rows_, cols, figsize=(cols * 3.2, rows_ * 2.7), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, t, title in zip(axes.ravel(), tiles, titles):
        ax.imshow(t)
        ax.set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
