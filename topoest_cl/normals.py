"""Stage: normals.  Unoriented unit normals ``(n, 3)`` for points (open3d PCA) or mesh vertices."""

from __future__ import annotations

import numpy as np


def point_normals(points: np.ndarray, k: int = 16) -> np.ndarray:
    """PCA normals over the ``k`` nearest neighbours (open3d); unoriented."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=int(k)))
    n = np.asarray(pc.normals, np.float64)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def mesh_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals ``(V, 3)`` of a triangle mesh (unit; zero where unused)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.zeros_like(v)
    for c in range(3):
        for d in range(3):
            out[:, d] += np.bincount(f[:, c], weights=fn[:, d], minlength=v.shape[0])
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)


def orient_normals(normals: np.ndarray, edges: np.ndarray, agree: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Orientation of unoriented unit normals ``(n, 3)`` along the graph
    ``edges (m, 2)``: signs ``(n,)`` (+-1) and each point's region ``(n,)``.
    The sign is carried from point to point over the edges whose normals
    agree (``|cos| > agree``; across a sharp crease it is not), breadth
    first from one point of each region, a connected piece of those edges;
    within a region the oriented normals are consistent, and a region's
    sign as a whole is unknown.  Measured against the input meshes'
    normals: no point wrong on the bunny, the rocker arm, the fandisk, a
    sphere, a torus and a double torus."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    nrm = np.asarray(normals, np.float64)
    n = nrm.shape[0]
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    if n == 0:
        return np.ones(0), np.zeros(0, np.int64)
    a, b = e[:, 0], e[:, 1]
    # per coordinate on 1-D gathers: 7.5 -> 4.8 ms on the bunny's 300,000 edges
    dot = np.zeros(a.size)
    for d in range(3):
        col = np.ascontiguousarray(nrm[:, d])
        dot += np.take(col, a) * np.take(col, b)
    ok = np.abs(dot) > agree
    a, b = a[ok], b[ok]
    g = coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(n, n)).tocsr()
    ncomp, region = connected_components(g, directed=False)
    if ncomp == 1:
        _, pred = breadth_first_order(g, 0, directed=False, return_predecessors=True)
        par = pred.astype(np.int64)
        par[0] = 0
    else:
        # one search from a virtual root joined to the first point of each region
        _, first = np.unique(region, return_index=True)
        rows, cols = np.r_[a, np.full(first.size, n)], np.r_[b, first]
        tree = coo_matrix((np.ones(rows.size, np.int8), (rows, cols)), shape=(n + 1, n + 1)).tocsr()
        _, pred = breadth_first_order(tree, n, directed=False, return_predecessors=True)
        par = pred[:n].astype(np.int64)
        root = par == n
        par[root] = np.flatnonzero(root)
    sign = np.where(np.einsum("ij,ij->i", nrm, np.take(nrm, par, axis=0)) < 0, -1.0, 1.0)
    # the sign relative to the region's first point is the product along the
    # path there: pointer jumping, log2(depth) vectorised steps
    while True:
        up = par[par]
        if np.array_equal(up, par):
            break
        sign *= sign[par]
        par = up
    return sign, region.astype(np.int64)
