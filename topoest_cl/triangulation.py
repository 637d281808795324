"""Stage: the triangle mesh (paper §IV-B, Fig. 4): every patch polygon fanned to its centroid.

Vertices are the patch centroids followed by the junctions (one per dual
triangle).  Each interior dual edge (a, b), with dual triangles t1 and t2 on
its two sides, is the polygon edge J_t1 J_t2 shared by patches a and b, so it
gives the two fan triangles (a, J_t1, J_t2) and (b, J_t2, J_t1).
"""

from __future__ import annotations

import numpy as np

from .topology import face_adjacency


def fan_triangulate(dual_faces: np.ndarray, k: int) -> np.ndarray:
    """Dual triangles ``(J, 3)`` over ``k`` patches -> fan triangles ``(T, 3)``
    indexing ``[patch 0..k-1, junction k..k+J-1]``."""
    e, shared, fa, fb, _ = face_adjacency(dual_faces)
    ed = e[shared]
    t1, t2 = fa + k, fb + k
    return np.concatenate([np.stack([ed[:, 0], t1, t2], 1), np.stack([ed[:, 1], t2, t1], 1)])


def patch_polygons(dual_faces: np.ndarray, k: int) -> list[np.ndarray]:
    """For each patch, its junction vertex ids (k + dual face index) in cyclic
    order around it (an open chain for a patch on the border)."""
    f = np.asarray(dual_faces, np.int64)
    nf = f.shape[0]
    # incidence (face t, corner c) with vertex v = f[t, c]; the corner before v
    # is w = f[t, c - 1] (half-edge w->v), and the next face around v is the
    # one holding the half-edge v->w, i.e. the twin across edge (v, w)
    v = f.reshape(-1)
    w = np.roll(f, 1, axis=1).reshape(-1)
    he_from, he_to = f.reshape(-1), np.roll(f, -1, axis=1).reshape(-1)  # half-edge of incidence: v -> next
    base = max(k, int(f.max()) + 1 if nf else 1)
    keys = he_from * base + he_to
    order = np.argsort(keys)
    want = v * base + w
    pos = np.clip(np.searchsorted(keys[order], want), 0, max(keys.size - 1, 0))
    hit = keys[order][pos] == want
    succ_face = np.where(hit, order[pos] // 3, -1)
    # successor as an incidence: the corner of v in that face
    succ = np.full(v.size, -1, np.int64)
    ok = succ_face >= 0
    corner = (f[succ_face[ok]] == v[ok][:, None]).argmax(axis=1)
    succ[ok] = succ_face[ok] * 3 + corner
    has_pred = np.zeros(v.size, bool)
    has_pred[succ[ok]] = True
    by_vertex = np.argsort(v, kind="stable")
    starts_at = np.searchsorted(v[by_vertex], np.arange(k + 1))
    succ_l, pred_l, byv = succ.tolist(), has_pred.tolist(), by_vertex.tolist()
    polys = []
    for p in range(k):
        inc = byv[starts_at[p] : starts_at[p + 1]]
        if not inc:
            polys.append(np.zeros(0, np.int64))
            continue
        # an open fan starts where no face precedes
        start = next((i for i in inc if not pred_l[i]), inc[0])
        seq = [start]
        cur = succ_l[start]
        while cur >= 0 and cur != start and len(seq) < len(inc):
            seq.append(cur)
            cur = succ_l[cur]
        polys.append(np.array(seq, np.int64) // 3 + k)
    return polys
