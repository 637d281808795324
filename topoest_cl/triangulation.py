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
    # half-edge v->w of face t; the face after t around v holds v->(third corner of t)
    nxt_face: dict[tuple[int, int], int] = {}
    for t, (a, b, c) in enumerate(f.tolist()):
        nxt_face[(a, b)] = t
        nxt_face[(b, c)] = t
        nxt_face[(c, a)] = t
    around: list[list[int]] = [[] for _ in range(k)]
    for t, row in enumerate(f.tolist()):
        for v in row:
            around[v].append(t)
    polys = []
    for v in range(k):
        ts = around[v]
        if not ts:
            polys.append(np.zeros(0, np.int64))
            continue
        def step(t: int) -> int | None:
            a, b, c = f[t].tolist()
            w = {a: c, b: a, c: b}[v]  # corner before v in t: half-edge w->v
            return nxt_face.get((v, w))  # the face with v->w lies on the other side of edge (v, w)
        # for an open fan, start where stepping backwards is impossible
        start = ts[0]
        back = {}
        for t in ts:
            s = step(t)
            if s is not None:
                back[s] = t
        starts = [t for t in ts if t not in back]
        start = starts[0] if starts else ts[0]
        seq = [start]
        cur = step(start)
        while cur is not None and cur != start and len(seq) <= len(ts):
            seq.append(cur)
            cur = step(cur)
        polys.append(np.array(seq, np.int64) + k)
    return polys
