"""Stage: the triangle mesh (paper §IV-B, Fig. 4): every patch polygon fanned to its centroid.

Vertices are the patch centroids followed by the junctions (one per dual
triangle).  Each interior dual edge (a, b), with dual triangles t1 and t2 on
its two sides, is the polygon edge J_t1 J_t2 shared by patches a and b, so it
gives the two fan triangles (a, J_t1, J_t2) and (b, J_t2, J_t1).
"""

from __future__ import annotations

import numpy as np

from .report import triangle_angles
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
    # each patch's chain starts at its first incidence (in index order) that
    # no face precedes, else (a closed fan) at its first incidence; a closed
    # fan is cut before its start, and the chains are ranked by pointer
    # jumping (a loop over patches cost 5-9 ms at K = 800)
    by_vertex = np.argsort(v, kind="stable")
    vs = v[by_vertex]
    first = np.r_[True, vs[1:] != vs[:-1]] if vs.size else np.zeros(0, bool)
    start_of = np.full(k, -1, np.int64)
    start_of[vs[first]] = by_vertex[first]
    free = by_vertex[~has_pred[by_vertex]]
    fv, at = np.unique(v[free], return_index=True)
    start_of[fv] = free[at]
    nxt = succ.copy()
    nxt[(nxt >= 0) & (nxt == start_of[v])] = -1
    pred = np.full(v.size, -1, np.int64)
    pred[nxt[nxt >= 0]] = np.flatnonzero(nxt >= 0)
    depth = (pred >= 0).astype(np.int64)
    root = np.where(pred >= 0, pred, np.arange(v.size))
    jump = pred.copy()
    while (jump >= 0).any():
        on = jump >= 0
        depth[on] += depth[jump[on]]
        root[on] = root[jump[on]]
        jump[on] = jump[jump[on]]
    # (only the chain from the start: one per patch of a vertex-manifold dual)
    keep = np.flatnonzero(root == start_of[v])
    order = keep[np.lexsort((depth[keep], v[keep]))]
    counts = np.bincount(v[keep], minlength=k)
    return np.split(order // 3 + k, np.cumsum(counts)[:-1])


def border_half_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The border of an oriented mesh ``faces (T, 3)``: its half-edges u -> v
    (those without a twin) and the face of each, ``(B,)`` each."""
    f = np.asarray(faces, np.int64)
    if f.size == 0:
        return (np.zeros(0, np.int64),) * 3
    frm, to = f.reshape(-1), np.roll(f, -1, axis=1).reshape(-1)
    base = int(f.max()) + 1
    he = np.flatnonzero(~np.isin(to * base + frm, frm * base + to))
    return frm[he], to[he], he // 3


def _smallest_angle(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Smallest corner angle of each face ``(F,)``, degrees."""
    return triangle_angles(v, f).min(axis=1)


def _unit_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


#: Smallest angle of a border band face (:func:`border_band`), degrees
#: (the adaptation's bound on the bunny points, K = 800: at 10, a base
#: hole's band face came out at 17.8 degrees).
BAND_MIN_ANGLE = 10.0
#: ... and the least cosine between it and a face beside it (60 degrees).
BAND_MIN_COS = 0.5
#: Smallest angle of the face that closes a lone old border vertex's notch
#: (:func:`border_band`; at 10 degrees the bunny points, K = 800, ended at
#: 19.3 degrees, under the adaptation's 20).
LONE_MIN_ANGLE = 25.0


def border_band(
    vertices: np.ndarray,
    faces: np.ndarray,
    border_points: np.ndarray,
    min_angle: float = BAND_MIN_ANGLE,
    rounds: int = 8,
    half_edges: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The band between a mesh's border and the data's: the fan mesh stops
    at its border patches' centroids and junctions, half a patch short of
    the data's border.  ``border_points (V, 3)``: for each vertex on the
    border a point on the data's border straight out from it (NaN: none,
    and for every other vertex), its band vertex E.  Each border half-edge
    u -> v whose two ends have one gets the quad u, v, E_v, E_u as the faces
    (v, u, E_v) and (u, E_u, E_v); where only v has one the ramp (v, u,
    E_v), where only u has one (v, u, E_u).  The new border runs along the
    E (each in two or three faces, as a border vertex of a regular mesh)
    and back to the old border where they stop; an old vertex alone
    between two E gets the face (v, E_before, E_after).  A band vertex
    whose faces would have an angle under ``min_angle`` or stand more than
    60 degrees from a face beside them (:data:`BAND_MIN_COS`) is given up,
    and its neighbours' faces found again (at most ``rounds`` times); so is
    one on a face of a fold of the fan mesh.  The genus and the loops
    stay.  ``half_edges``: :func:`border_half_edges` of ``faces``, where
    already found.  Returns the vertices ``(V + e, 3)``, the faces ``(T +
    t, 3)`` and each old vertex's E ``(V,)`` (-1: none)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    nv = v.shape[0]
    e_of = np.full(nv, -1, np.int64)
    u, w, face = border_half_edges(f) if half_edges is None else half_edges
    has = ~np.isnan(border_points).any(axis=1)
    if u.size == 0 or not has.any():
        return v, f, e_of
    # none beside a fold of the fan mesh (faces turned against each other):
    # the adaptation's unfolding undoes those, and a band beside them held
    # it back (bun000, K = 3000: 3 pairs of faces left over 120 degrees apart)
    nrm = _unit_normals(v, f)
    _, _, fa, fb, _ = face_adjacency(f)
    folded = (nrm[fa] * nrm[fb]).sum(axis=1) < 0.0
    has[f[np.r_[fa[folded], fb[folded]]].reshape(-1)] = False
    if not has.any():
        return v, f, e_of
    vv = np.concatenate([v, np.where(has[:, None], border_points, 0.0)])
    uf, face_slot = np.unique(face, return_inverse=True)
    old_faces = f[uf]
    n_old = old_faces.shape[0]
    nrm_old = _unit_normals(vv, old_faces)
    for _ in range(rounds):
        hu, hw = has[u], has[w]
        quad, up, down = hu & hw, hw & ~hu, hu & ~hw
        # per half-edge its faces (v, u, E) and, for a quad, (u, E_u, E_v)
        t1 = np.stack([w, u, nv + np.where(hw, w, u)], 1)
        t2 = np.stack([u, nv + u, nv + w], 1)
        bad1 = (quad | up | down) & (_smallest_angle(vv, t1) <= min_angle)
        bad2 = quad & (_smallest_angle(vv, t2) <= min_angle)
        # no band face more than 60 degrees from a face beside it (band or old)
        on1, on2 = np.flatnonzero(quad | up | down), np.flatnonzero(quad)
        both = np.concatenate([old_faces, t1[on1], t2[on2]])
        nrm = _unit_normals(vv, both)
        _, _, fa, fb, _ = face_adjacency(both)
        steep = (nrm[fa] * nrm[fb]).sum(axis=1) <= BAND_MIN_COS
        # of two band faces the one further from the old face on its edge
        # (a point inside the mesh turns its own faces, not its neighbours')
        agree = np.ones(both.shape[0])
        agree[n_old:] = np.einsum("ij,ij->i", nrm[n_old:], nrm_old[np.r_[face_slot[on1], face_slot[on2]]])
        fa, fb = fa[steep], fb[steep]
        turned = np.zeros(both.shape[0], bool)
        turned[fa[agree[fa] <= agree[fb]]] = True
        turned[fb[agree[fb] <= agree[fa]]] = True
        turned[:n_old] = False
        bad1[on1[turned[n_old : n_old + on1.size]]] = True
        bad2[on2[turned[n_old + on1.size :]]] = True
        if not (bad1.any() or bad2.any()):
            break
        # give up the band vertices of the bad faces: a ramp's one; of a
        # quad's two the one in more bad faces (a point inside the mesh
        # turns the faces on both its sides, its neighbours' one each)
        e1 = np.where(hw, w, u)
        cnt = np.bincount(np.r_[e1[bad1], u[bad2], w[bad2]], minlength=nv)
        drop = np.zeros(nv, bool)
        drop[e1[bad1]] = True
        cu, cw = cnt[u[bad2]], cnt[w[bad2]]
        drop[u[bad2][cu >= cw]] = True
        drop[w[bad2][cw >= cu]] = True
        has &= ~drop
    else:
        return v, f, e_of
    keep1, keep2 = quad | up | down, quad
    added = np.concatenate([t1[keep1], t2[keep2]])
    # an old border vertex alone between two band vertices (its own given
    # up) closes its notch: (v, E_before, E_after), the border runs on
    # along the band (open, its two ramps' ends passed each other on a disk)
    nxt = np.full(nv, -1, np.int64)
    prv = np.full(nv, -1, np.int64)
    nxt[u], prv[w] = w, u
    lone = np.flatnonzero(~has[:nv] & (nxt >= 0) & (prv >= 0))
    lone = lone[has[prv[lone]] & has[nxt[lone]]]
    if lone.size:
        tn = np.stack([lone, nv + prv[lone], nv + nxt[lone]], 1)
        ramp_dn = np.stack([lone, prv[lone], nv + prv[lone]], 1)
        ramp_up = np.stack([nxt[lone], lone, nv + nxt[lone]], 1)
        nt = _unit_normals(vv, tn)
        ok = _smallest_angle(vv, tn) > LONE_MIN_ANGLE
        for r in (ramp_dn, ramp_up):
            ok &= np.einsum("ij,ij->i", nt, _unit_normals(vv, r)) > BAND_MIN_COS
        added = np.concatenate([added, tn[ok]])
    if added.size == 0:
        return v, f, e_of
    used = np.zeros(vv.shape[0], bool)
    used[:nv] = True
    used[added.reshape(-1)] = True
    new_id = np.cumsum(used) - 1
    e_of[used[nv:]] = new_id[nv:][used[nv:]]
    return vv[used], np.concatenate([f, new_id[added]]), e_of


#: A data border point is taken for a border vertex's band vertex
#: (:func:`border_points`) up to this many border edges out from the mesh.
BAND_REACH = 2.0


def border_points(
    vertices: np.ndarray,
    faces: np.ndarray,
    n_centroids: int,
    patch_of: np.ndarray,
    data_border: np.ndarray,
    data_labels: np.ndarray,
    reach: float = BAND_REACH,
    candidates: int = 16,
    half_edges: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """The band vertices of :func:`border_band` for a fan mesh ``faces``
    (vertices below ``n_centroids`` are patch centroids, of patches
    ``patch_of (n_centroids,)``; its border alternates centroids and
    junctions): for each border vertex the point of the data's border
    ``data_border (m, 3)`` straight out from it (nearest the line out of the
    mesh, across the border there), of its own or its neighbouring border
    patches (``data_labels (m,)``), so that the band's quads keep the
    border's spacing.  NaN where none lies within ``reach`` border edges out;
    each data point serves one vertex (the one it is nearest to), so that no
    two coincide (``half_edges`` as for :func:`border_band`).  ``(V, 3)``."""
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    out = np.full(v.shape, np.nan)
    u, w, face = border_half_edges(f) if half_edges is None else half_edges
    if u.size == 0 or data_border.shape[0] == 0:
        return out
    # out of the mesh across each border edge: away from its face's third vertex
    third = f[face].sum(axis=1) - u - w
    d = v[w] - v[u]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    o = 0.5 * (v[u] + v[w]) - v[third]
    o -= np.einsum("ij,ij->i", o, d)[:, None] * d
    o /= np.maximum(np.linalg.norm(o, axis=1, keepdims=True), 1e-300)
    ln = np.linalg.norm(v[w] - v[u], axis=1)
    nv = v.shape[0]
    nxt = np.full(nv, -1, np.int64)
    prv = np.full(nv, -1, np.int64)
    nxt[u], prv[w] = w, u
    out_dir = np.zeros(v.shape)
    np.add.at(out_dir, u, o)
    np.add.at(out_dir, w, o)
    edge = np.zeros(nv)
    np.add.at(edge, u, 0.5 * ln)
    np.add.at(edge, w, 0.5 * ln)
    b = np.flatnonzero((nxt >= 0) & (prv >= 0))
    od = out_dir[b] / np.maximum(np.linalg.norm(out_dir[b], axis=1, keepdims=True), 1e-300)
    # the patches whose border points may serve: a centroid's own and the
    # next centroids along the border; a junction's two centroids
    near = np.stack([b, prv[b], nxt[b], prv[np.maximum(prv[b], 0)], nxt[np.maximum(nxt[b], 0)]], 1)
    near = np.where((near >= 0) & (near < n_centroids), near, -1)
    pat = np.where(near >= 0, patch_of[np.maximum(near, 0)], -1)
    kq = min(candidates, data_border.shape[0])
    _, idx = cKDTree(data_border).query(v[b] + 0.5 * edge[b, None] * od, kq)
    idx = idx.reshape(b.size, -1)
    rel = data_border[idx] - v[b][:, None]
    t = np.einsum("bkj,bj->bk", rel, od)
    side = np.linalg.norm(rel - t[..., None] * od[:, None], axis=2)
    lab = data_labels[idx]
    mine = (lab[:, :, None] == pat[:, None, :]).any(axis=2)
    cost = side + 0.1 * np.abs(t)
    ok = mine & (t > -0.25 * edge[b, None]) & (t <= reach * edge[b, None]) & (side <= 0.5 * edge[b, None])
    cost = np.where(ok, cost, np.inf)
    taken = np.zeros(data_border.shape[0], bool)
    pick = np.full(b.size, -1, np.int64)
    for _ in range(3):
        # each vertex its best free point; a point wanted twice goes to the nearer
        free = np.where(taken[idx] | (pick >= 0)[:, None], np.inf, cost)
        best = free.argmin(axis=1)
        bc = free[np.arange(b.size), best]
        want = np.flatnonzero(np.isfinite(bc))
        if want.size == 0:
            break
        order = want[np.argsort(bc[want], kind="stable")]
        _, first = np.unique(idx[order, best[order]], return_index=True)
        win = order[first]
        pick[win] = idx[win, best[win]]
        taken[pick[win]] = True
    got = pick >= 0
    out[b[got]] = data_border[pick[got]]
    return out


def vertex_rings(faces: np.ndarray, which: np.ndarray) -> list[np.ndarray]:
    """The neighbours of each vertex of ``which`` in order round it (an open
    chain for a border vertex), from the oriented ``faces (T, 3)``."""
    f = np.asarray(faces, np.int64)
    rows, cols = np.nonzero(np.isin(f, which))
    out = []
    order = np.argsort(f[rows, cols], kind="stable")
    rows, cols = rows[order], cols[order]
    starts = np.searchsorted(f[rows, cols], which)
    ends = np.searchsorted(f[rows, cols], which, side="right")
    for a, b in zip(starts.tolist(), ends.tolist()):
        r, c = rows[a:b], cols[a:b]
        nxt = dict(zip(f[r, (c + 1) % 3].tolist(), f[r, (c + 2) % 3].tolist()))
        start = next((x for x in nxt if x not in set(nxt.values())), next(iter(nxt)))
        ring = [start]
        while ring[-1] in nxt and len(ring) <= len(nxt):
            nx = nxt[ring[-1]]
            if nx == start:
                break
            ring.append(nx)
        out.append(np.asarray(ring, np.int64))
    return out
