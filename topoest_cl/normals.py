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
