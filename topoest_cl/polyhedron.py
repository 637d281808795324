"""Stage: the polyhedral model (paper §IV-A) as the dual of the patch partition.

One dual vertex per patch, one dual triangle per junction (three patches
meeting; a four-patch junction is split into two triangles along the
Delaunay diagonal).  The junctions are found per patch, in its tangent
plane: the patch's PAT neighbours, sorted by angle around its centroid, are
thinned to their local Delaunay star (flipping every spoke whose two
opposite angles exceed 180 degrees), and each pair of consecutive
neighbours that are adjacent themselves and less than 180 degrees apart
proposes a junction.  A junction proposed by all three of its patches is
taken; then the dual is repaired into a manifold (edges with more than two
triangles, vertices with several fans, holes that are not on the data
border, faces folded flat onto a better-supported neighbour, which can
hinge a region on inside out) and checked, so that a failure is an error,
never a bad mesh.  A large piece cut off by the repairs is joined to the
rest again by a strip between the two border loops (:func:`_rejoin_cut_off`).
Where four patches meet (the two opposite patches of a dual edge touch as
well), the diagonal that brings their valences closer to 6 is taken
(:func:`_valence_flips`); four patches that meet with neither diagonal
adjacent, where the dual leaves them cut open, are joined by two triangles
(:func:`quad_junctions`, :func:`_open_quads`).
A hole along a border of the data is an opening (:data:`BORDER_SHARE`);
another hole is filled by ear-clipping (diagonals between adjacent patches
first) unless its fill would span a gap in the data or lie on data that is
meshed already (:func:`_hole_is_opening`); that decides, not the hole's size.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .adjacency import neighbour_lists
from .topology import analyse, edges_of, face_adjacency, graph_components, orient_faces, row_keys, unique1d, vertex_fans


@dataclass
class Dual:
    """The dual complex: ``faces (J, 3)`` of patch ids, consistently oriented."""

    faces: np.ndarray
    votes: np.ndarray
    stats: dict = field(default_factory=dict)
    #: ``(K,) bool``: patches on a border loop judged an opening of the data
    opening: np.ndarray | None = None


def _tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.where(np.abs(normals[:, 0]) < 0.9, 1.0, 0.0)
    ref = np.stack([a, 1.0 - a, np.zeros_like(a)], 1)
    e1 = np.cross(normals, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(normals, e1)


def _pair_keys(a: np.ndarray, b: np.ndarray, k: int) -> np.ndarray:
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return lo.astype(np.int64) * k + hi


def umbrella_candidates(centroids: np.ndarray, normals: np.ndarray, pairs: np.ndarray, gaps: bool = False):
    """Junction proposals ``(M, 3)`` (each row: patch, neighbour t, neighbour t+1)
    from the local Delaunay star of every patch in its tangent plane.  With
    ``gaps``, also the consecutive neighbours that are not adjacent themselves
    ``(G, 3)``, rows alike: ``(proposals, gaps)``."""
    k = centroids.shape[0]
    indptr, nbrs = neighbour_lists(pairs, k)
    deg = np.diff(indptr)
    D = int(deg.max()) if deg.size else 0
    if D < 2:
        return np.zeros((0, 3), np.int64)
    slot = np.arange(nbrs.size) - np.repeat(indptr[:-1], deg)
    owner = np.repeat(np.arange(k), deg)
    NB = np.full((k, D), -1, np.int64)
    NB[owner, slot] = nbrs
    valid = NB >= 0
    e1, e2 = _tangent_frames(normals)
    d = centroids[np.maximum(NB, 0)] - centroids[:, None, :]
    x = np.einsum("kdj,kj->kd", d, e1)
    y = np.einsum("kdj,kj->kd", d, e2)
    ang = np.where(valid, np.arctan2(y, x), np.inf)
    order = np.argsort(ang, axis=1)
    NB = np.take_along_axis(NB, order, 1)
    ang = np.take_along_axis(ang, order, 1)
    active = NB >= 0
    rows = np.arange(k)[:, None]
    d3 = np.take_along_axis(d, order[:, :, None], 1)

    def angle3(u, v):
        cr = np.linalg.norm(np.cross(u, v), axis=-1)
        return np.arctan2(cr, (u * v).sum(-1))

    two_pi = 2 * np.pi

    def neighbours_in_cycle(active):
        # index of previous / next active slot in cyclic order (per row)
        m = active.shape[0]
        idx = np.where(active, np.arange(D)[None, :], -1)
        last = np.maximum.accumulate(idx, axis=1)
        # previous: last active strictly before t, wrapping to the row's last active
        prev = np.concatenate([np.full((m, 1), -1), last[:, :-1]], axis=1)
        row_last = last[:, -1:]
        prev = np.where(prev < 0, row_last, prev)
        idx2 = np.where(active, np.arange(D)[None, :], D)
        nxt_r = np.minimum.accumulate(idx2[:, ::-1], axis=1)[:, ::-1]
        nxt = np.concatenate([nxt_r[:, 1:], np.full((m, 1), D)], axis=1)
        row_first = nxt_r[:, :1]
        nxt = np.where(nxt >= D, row_first, nxt)
        # rows with no active slot point anywhere valid; they are masked out
        return np.clip(prev, 0, D - 1), np.clip(nxt, 0, D - 1)

    def ccw_gap(a_from, a_to):
        with np.errstate(invalid="ignore"):  # inactive slots hold inf angles
            g = a_to - a_from
        return np.where(g <= 0, g + two_pi, g)

    # each row (patch) is its own star: a round looks only at the rows the
    # round before changed (a row that removed no spoke is left as it is,
    # and would remove none again); rocker arm points, K = 807: rounds of
    # 807, 440, 33 and 1 rows, 18.8 -> 10.4 ms
    live = np.arange(k)
    for _ in range(D):
        act, an, dl = active[live], ang[live], d3[live]
        lr = np.arange(live.size)[:, None]
        cnt = act.sum(axis=1)
        prev, nxt = neighbours_in_cycle(act)
        gap_total = ccw_gap(an[lr, prev], an[lr, nxt])
        gp = ccw_gap(an[lr, prev], an)
        gn = ccw_gap(an, an[lr, nxt])
        # angles at prev in (0, prev, t) and at next in (0, t, next), in 3-D, so that both ends of a spoke judge it alike
        P3, N3, T3 = dl[lr, prev], dl[lr, nxt], dl
        a1 = angle3(-P3, T3 - P3)
        a2 = angle3(-N3, T3 - N3)
        viol = a1 + a2 - np.pi
        flippable = act & (cnt[:, None] > 3) & (gap_total < np.pi) & (gp < np.pi) & (gn < np.pi) & (viol > 1e-9)
        v = np.where(flippable, viol, -np.inf)
        # remove only local maxima of the violation so neighbours are not removed together
        vp, vn = v[lr, prev], v[lr, nxt]
        rm = flippable & (v >= vp) & (v > vn)
        changed = rm.any(axis=1)
        if not changed.any():
            break
        active[live] = act & ~rm
        live = live[changed]
    prev, nxt = neighbours_in_cycle(active)
    gap = ccw_gap(ang, ang[rows, nxt])
    cnt = active.sum(axis=1)
    take = active & (gap < np.pi) & (cnt[:, None] >= 2) & (nxt != np.arange(D)[None, :])
    r, t = np.nonzero(take)
    a, b = NB[r, t], NB[r, nxt[r, t]]
    # the two neighbours must be adjacent themselves
    pk = np.sort(_pair_keys(pairs[:, 0], pairs[:, 1], k))
    key = _pair_keys(a, b, k)
    if pk.size == 0:
        return (np.zeros((0, 3), np.int64),) * 2 if gaps else np.zeros((0, 3), np.int64)
    pos = np.clip(np.searchsorted(pk, key), 0, pk.size - 1)
    ok = pk[pos] == key
    if gaps:
        return np.stack([r[ok], a[ok], b[ok]], 1), np.stack([r[~ok], a[~ok], b[~ok]], 1)
    return np.stack([r[ok], a[ok], b[ok]], 1)


def quad_junctions(gaps: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """Four-patch junctions whose diagonals are both missing from the PAT,
    ``(Q, 4)``: cycles p-a-d-b in which each patch sees its two cycle
    neighbours next to each other in its star, and not adjacent (``gaps``
    from :func:`umbrella_candidates`, rows: patch, neighbour, next
    neighbour); each rotated so that its shorter diagonal joins the first
    and third corners.  (The link of a valence-4 dual vertex is such a cycle
    too, but there the centre lies between the two in every star.)"""
    if len(gaps) < 4:
        return np.zeros((0, 4), np.int64)
    k = centroids.shape[0]
    g = np.c_[gaps[:, 0], np.sort(gaps[:, 1:], axis=1)]
    # (distinct rows in lexicographic order, by their keys)
    g = g[np.unique(row_keys(g), return_index=True)[1]]
    pk = g[:, 1] * k + g[:, 2]
    o = np.argsort(pk, kind="stable")
    g, pk = g[o], pk[o]
    # two patches p < d with the same non-adjacent pair {a, b} in their stars
    same = np.flatnonzero(pk[1:] == pk[:-1])
    if same.size == 0:
        return np.zeros((0, 4), np.int64)
    p, d = g[same, 0], g[same + 1, 0]
    a, b = g[same, 1], g[same, 2]
    lo, hi = np.minimum(p, d), np.maximum(p, d)
    # ... and each of a, b with p and d next to each other in its own star
    gk = (g[:, 0] * k + g[:, 1]) * k + g[:, 2]
    gk.sort()

    def has(x):
        pos = np.clip(np.searchsorted(gk, x), 0, gk.size - 1)
        return gk[pos] == x

    ok = has((a * k + lo) * k + hi) & has((b * k + lo) * k + hi)
    # (each such cycle is found twice, by either diagonal's pair)
    ok &= np.minimum(a, b) < lo
    p, d, a, b = p[ok], d[ok], a[ok], b[ok]
    # the shorter diagonal from the first corner to the third
    by_pd = np.linalg.norm(centroids[p] - centroids[d], axis=1) <= np.linalg.norm(centroids[a] - centroids[b], axis=1)
    return np.where(by_pd[:, None], np.stack([p, a, d, b], 1), np.stack([a, p, b, d], 1))


def _border_neighbours(b: np.ndarray) -> dict[int, list[int]]:
    """Each vertex of border edges ``b (B, 2)``: its neighbours along them
    (two on a loop)."""
    out: dict[int, list[int]] = {}
    for u, v in b.tolist():
        out.setdefault(u, []).append(v)
        out.setdefault(v, []).append(u)
    return out


def boundary_loops(faces: np.ndarray) -> list[list[int]]:
    """The border loops of ``faces (F, 3)``, each its vertices in order."""
    e, c, _ = edges_of(faces)
    return border_edge_loops(e[c == 1])


def border_edge_loops(b: np.ndarray) -> list[list[int]]:
    """The loops of border edges ``b (B, 2)``, each its vertices in order
    (a vertex on more than two of them ends its loop, which is left out)."""
    nxt = _border_neighbours(b)
    seen: set[tuple[int, int]] = set()
    loops = []
    for u, v in b.tolist():
        if (u, v) in seen or (v, u) in seen:
            continue
        loop = [u]
        prev, cur = u, v
        seen.add((u, v))
        ok = True
        while cur != u:
            loop.append(cur)
            cand = [w for w in nxt.get(cur, []) if w != prev and (cur, w) not in seen and (w, cur) not in seen]
            if len(nxt.get(cur, [])) != 2 or not cand:
                ok = False
                break
            seen.add((cur, cand[0]))
            prev, cur = cur, cand[0]
            if len(loop) > len(b) + 1:
                ok = False
                break
        if ok:
            loops.append(loop)
    return loops


#: Smallest angle between two triangles' half-planes across their shared
#: edge (180 degrees: flat) below which they fold onto each other; 60
#: degrees leaves room for sharp features (fandisk's are about 90).
FOLD_DEG = 60.0


#: A face folded flatter than this onto a better-supported neighbour is a
#: hinge (:func:`_hinge_faces`).  Measured: the rocker arm's hinge 5.6
#: degrees; the bunny's partial folds at K = 800, 38-53 degrees, are left to
#: the adaptation's unfolding (dropping them made its mesh worse).
HINGE_DEG = 20.0


def _folded(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, deg: float = FOLD_DEG) -> np.ndarray:
    """``(m,) bool``: triangles (a, b, c) and (b, a, d), points ``(m, 3)``,
    fold onto each other: their half-planes across edge ab are closer than
    ``deg`` (:data:`FOLD_DEG`)."""
    u = b - a
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-300)
    wc = (c - a) - np.einsum("ij,ij->i", c - a, u)[:, None] * u
    wd = (d - a) - np.einsum("ij,ij->i", d - a, u)[:, None] * u
    den = np.maximum(np.linalg.norm(wc, axis=-1) * np.linalg.norm(wd, axis=-1), 1e-300)
    return np.einsum("ij,ij->i", wc, wd) / den > np.cos(np.radians(deg))


def _fill_loop(
    loop: list[int],
    centroids: np.ndarray,
    edge_set: set[tuple[int, int]],
    pat: set[tuple[int, int]] = frozenset(),
    apex: dict[tuple[int, int], int] | None = None,
) -> list[tuple[int, int, int]] | None:
    """Ear-clip a hole loop, never reusing an existing edge.

    Without ``apex`` this is the probe fill that :func:`_hole_is_opening`
    judges: ears between adjacent patches (``pat``: the data joins them, so
    the triangle lies on the surface) shortest first, the others in loop
    order, so that a fill over data already meshed (a disk's rim) reaches
    into it.  With ``apex`` (loop edge -> third vertex of the triangle on it)
    it is the fill that goes into the mesh: ears that do not fold over the
    triangle across one of their edges come first (a fold there turns the
    rest of the fill, and the mesh beyond it, inside out), then diagonals
    between adjacent patches, then the shortest."""
    L = list(loop)
    tris = []
    new_edges: set[tuple[int, int]] = set()
    probe = apex is None
    apex = dict(apex or {})
    folds: dict[tuple[int, ...], bool] = {}

    def key2(x: int, y: int) -> tuple[int, int]:
        return (x, y) if x < y else (y, x)

    while len(L) > 3:
        n = len(L)
        cands = [(L[t - 1], L[t], L[(t + 1) % n]) for t in range(n)]
        fkeys = [(a, v, b, apex.get(key2(a, v), -1), apex.get(key2(v, b), -1)) for a, v, b in cands]
        todo = [] if probe else [f for f in fkeys if f not in folds]
        if todo:
            F = np.asarray(todo, np.int64)
            bad = np.zeros(len(todo), bool)
            # edge a-v against its triangle's apex, then edge v-b
            for e0, e1, far, opp in ((0, 1, 2, 3), (1, 2, 0, 4)):
                has = F[:, opp] >= 0
                if has.any():
                    P = centroids[F[has]]
                    bad[has] |= _folded(P[:, e0], P[:, e1], P[:, far], P[:, opp])
            folds.update(zip(todo, bad.tolist()))
        best, best_cost = -1, (True, True, np.inf)
        for t, (a, v, b) in enumerate(cands):
            key = key2(a, b)
            if key in edge_set or key in new_edges or a == b:
                continue
            adjacent = key in pat
            if probe:
                cost = (False, not adjacent, float(np.linalg.norm(centroids[a] - centroids[b])) if adjacent else 0.0)
            else:
                cost = (folds[fkeys[t]], not adjacent, float(np.linalg.norm(centroids[a] - centroids[b])))
            if best < 0 or cost < best_cost:
                best, best_cost = t, cost
        if best < 0:
            return None
        a, v, b = cands[best]
        tris.append((a, v, b))
        new_edges.add(key2(a, b))
        if not probe:
            apex[key2(a, b)] = v
        L.pop(best)
    tris.append((L[0], L[1], L[2]))
    return tris


#: Probes of a fill triangle, barycentric ``(S, 3)``: the centroid first,
#: then the grid of step 1/4 inside and on the edges (not the corners).
_PROBES = np.array(
    [[1 / 3, 1 / 3, 1 / 3]] + [[i / 4, j / 4, (4 - i - j) / 4] for i in range(5) for j in range(5 - i) if max(i, j, 4 - i - j) < 4]
)

#: A probe farther than this many mean loop edges from the data (in the
#: fill's plane) is in a gap: the loop is an opening.  A gap 2 g wide
#: against a mean edge of about 0.95 patch diameters: 0.45 opens holes
#: from about 0.85 patches across.
GAP_EDGE = 0.45

#: ... and more than 1.5 spacings of the probe's nearest point and this
#: many of the median over the probes.
GAP_SPACING = 2.0


class _SpacingTree:
    """A ``cKDTree`` (``n``, ``data``, ``query``) that keeps each point's
    :meth:`spacing` once found: the hole probes ask for the same points'
    again and again (10^6 points, K = 10,000: 2,298 holes judged)."""

    def __init__(self, tree):
        self.tree, self.n, self.data = tree, tree.n, tree.data
        self.known = np.full(tree.n, -1.0)

    def query(self, *args, **kwargs):
        return self.tree.query(*args, **kwargs)

    def spacing(self, idx: np.ndarray) -> np.ndarray:
        """Distance ``(m,)`` from points ``idx (m,)`` to their 8th nearest
        neighbour (the median of 16)."""
        ask = unique1d(idx[self.known[idx] < 0])
        if ask.size:
            ks = min(17, self.n)
            self.known[ask] = self.tree.query(self.data[ask], ks)[0][:, ks // 2]
        return self.known[idx]


def _probe_fill(
    tris: list[tuple[int, int, int]],
    loop: np.ndarray,
    centroids: np.ndarray,
    tree,
    labels: np.ndarray,
    used: np.ndarray,
    strict: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Probe the triangles ``tris`` that would fill the hole ``loop`` at
    the points :data:`_PROBES` ``(T, S)``, each in its triangle's plane: is
    it in a gap of the data (see :func:`_hole_is_opening`; ``strict``: more
    than 1.5 of its nearest point's spacings off the data, the test of
    :func:`_on_data_part`), is the data there the loop's own (or a patch's
    without a junction)?  Also the triangles' unit normals ``(T, 3)``.
    None for collinear centroids."""
    T = np.asarray(tris, np.int64)
    nrm = np.cross(centroids[T[:, 1]] - centroids[T[:, 0]], centroids[T[:, 2]] - centroids[T[:, 0]])
    ln_n = np.linalg.norm(nrm, axis=1, keepdims=True)
    if (ln_n < 1e-300).any():
        return None
    nrm /= ln_n
    # a grid over each triangle, not its centroid alone: a diagonal of the
    # fill crosses the middle of the hole, where the centroids of a few
    # large triangles do not reach (bunny points, K = 800, seed 4: a base
    # hole 1.6 patches wide, its centroids 0.0048 from the data, under the
    # bound 0.0049; its diagonals' mid-points 0.0068)
    V = centroids[T]
    cen = np.einsum("sj,tjk->tsk", _PROBES, V).reshape(-1, 3)
    pn = np.repeat(nrm, len(_PROBES), axis=0)
    kk = min(8, tree.n)
    _, idx = tree.query(cen, kk)
    idx = idx.reshape(len(cen), -1)
    off = tree.data[idx] - cen[:, None, :]
    tang = off - np.einsum("ekj,ej->ek", off, pn)[..., None] * pn[:, None, :]
    gap = np.linalg.norm(tang, axis=2).min(axis=1)
    spacing = tree.spacing(idx[:, 0])
    edge = np.linalg.norm(centroids[loop] - centroids[np.roll(loop, -1)], axis=1).mean()
    if strict:
        in_gap = gap > 1.5 * spacing
    else:
        # also against the median spacing over all probes: the sampling's
        # own gaps on a torus at 14 points per patch came to 1.53-1.74
        # spacings of the probe's nearest point but 1.13-1.26 of the median,
        # the bunny's base holes to 2.2-3.5 and 2.67-3.91
        in_gap = gap > np.maximum(np.maximum(1.5 * spacing, GAP_SPACING * np.median(spacing)), GAP_EDGE * edge)
    own = np.zeros(centroids.shape[0], bool)
    own[loop] = True
    own |= ~used
    lab = labels[idx]
    covered = ((lab >= 0) & own[np.maximum(lab, 0)]).any(axis=1)
    return in_gap.reshape(len(T), -1), covered.reshape(len(T), -1), nrm


def _hole_is_opening(
    tris: list[tuple[int, int, int]],
    loop: np.ndarray,
    centroids: np.ndarray,
    tree,
    labels: np.ndarray,
    used: np.ndarray,
) -> bool:
    """Is a hole of the dual an opening of the data (to keep), judged by the
    triangles that would fill it (:func:`_probe_fill`)?  It is an opening
    if a probe lies in a gap of the data (farther from the input points
    than both 1.5 x the local sample spacing, the median distance to 16
    neighbours, and :data:`GAP_EDGE` x the hole's mean edge), or if for most centroids
    none of the 8 nearest input points belongs to the loop's own patches or
    to a patch without a junction: the data there is already meshed (a
    disk's rim would be filled by a second copy of the disk).  Measured
    here (centroids only, before the grid): on the closed rocker arm at 10
    points per patch, dual holes came to at most 1.24 spacings and 0.8
    edges, the bunny's base holes to 1.8-2.8 spacings, an open cylinder's
    rim to 15."""
    probe = _probe_fill(tris, loop, centroids, tree, labels, used)
    if probe is None:
        return True  # collinear centroids: nothing to fill
    in_gap, covered, _ = probe
    return bool(in_gap.any() or covered[:, 0].mean() < 0.5)


#: An opening of the dual with at least this many patches on its loop may
#: hold data as well as the gap: :func:`_on_data_part` fills that part.
PARTIAL_MIN = 8


def _on_data_part(
    tris: list[tuple[int, int, int]],
    loop: np.ndarray,
    centroids: np.ndarray,
    normals: np.ndarray,
    tree,
    labels: np.ndarray,
    used: np.ndarray,
) -> list[tuple[int, int, int]]:
    """The triangles of a fill of an opening that lie on the data: no probe
    in a gap, every probe on the loop's own data, and the triangle within
    45 degrees of its three patches' planes (a fill across a cylinder's rim
    stands at right angles to them).  The bunny's base at K = 400 and 800
    has four holes with strips of data between them; the dual's hole took
    them all in, one loop of 26-36 patches, and left the strips unmeshed.
    Also: does every probe of the whole fill lie on the loop's own data
    (whatever the triangles' slopes)?"""
    probe = _probe_fill(tris, loop, centroids, tree, labels, used, strict=True)
    if probe is None:
        return [], False
    in_gap, covered, nrm = probe
    T = np.asarray(tris, np.int64)
    flat = (np.abs(np.einsum("tk,tjk->tj", nrm, normals[T])) > np.cos(np.radians(45.0))).all(axis=1)
    on_data = ~in_gap.any(axis=1) & covered.all(axis=1)
    keep = on_data & flat
    return [t for t, k in zip(tris, keep.tolist()) if k], bool(on_data.all())


def _dual_components(faces: np.ndarray, edges: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Connected component of each of the ``k`` dual vertices ``(k,)`` (over
    the dual ``edges``) and the number of used vertices in each component."""
    _, comp = graph_components(edges[:, 0], edges[:, 1], k)
    used = np.zeros(k, bool)
    used[faces.reshape(-1)] = True
    return comp, np.bincount(comp[used], minlength=comp.max() + 1)


#: A closed component of a point-cloud dual with at most this many patches,
#: flat (its centroids' thinnest spread under :data:`PILLOW_FLAT` of the
#: widest) and on the data's border is a pillow over a small piece of data
#: (bun000's ear at K = 100: four patches, closed into a flat tetrahedron).
PILLOW_MAX = 12
PILLOW_FLAT = 0.25


def _open_pillows(faces, votes, centroids, labels, border) -> tuple[np.ndarray, np.ndarray, list[list[int]]]:
    """Small flat closed components on the data's border (see
    :data:`PILLOW_MAX`) get the Delaunay triangulation of their centroids in
    their plane instead (one layer, open).  Returns faces, votes and the new
    border loops."""
    from scipy.spatial import Delaunay

    k = centroids.shape[0]
    e, c, _ = edges_of(faces)
    comp, size = _dual_components(faces, e, k)
    fcomp = comp[faces[:, 0]]
    open_comp = np.zeros(comp.max() + 1, bool)
    open_comp[comp[e[c == 1, 0]]] = True
    new_loops: list[list[int]] = []
    for cid in np.flatnonzero((size > 3) & (size <= PILLOW_MAX) & ~open_comp[: size.size]).tolist():
        sel = fcomp == cid
        pts = np.unique(faces[sel])
        P = centroids[pts] - centroids[pts].mean(axis=0)
        w, vec = np.linalg.eigh(P.T @ P)
        if w[0] > PILLOW_FLAT**2 * w[2] or border_share(pts, labels, border) < BORDER_SHARE:
            continue
        uv = P @ vec[:, 1:]
        try:
            tri = Delaunay(uv).simplices
        except Exception:  # degenerate (collinear) centroids: leave it
            continue
        new = np.sort(pts[tri], axis=1)
        old = {tuple(t): int(v) for t, v in zip(np.sort(faces[sel], axis=1).tolist(), votes[sel].tolist())}
        faces = np.concatenate([faces[~sel], new])
        votes = np.concatenate([votes[~sel], np.array([old.get(tuple(t), 0) for t in new.tolist()], np.int64)])
        fcomp = np.concatenate([fcomp[~sel], np.full(len(new), -1)])
        new_loops.extend(boundary_loops(new))
    return faces, votes, new_loops


def _orientable(faces: np.ndarray) -> bool:
    """Can the (edge-manifold) faces be oriented consistently?  The
    vectorised :func:`orient_faces` answers in a few ms where the face by
    face :func:`_twisted_faces` takes about 15 (bunny, K = 800)."""
    try:
        orient_faces(faces)
    except ValueError:
        return False
    return True


#: A hole of the dual is an opening of the data when at least this share of
#: its patches hold a point on a border of the data.  Measured here: holes
#: along the bunny mesh's base openings 1.0, a false hole beside them 0.
BORDER_SHARE = 0.5

#: A hole of a point-cloud dual is the whole rim of a strip of data (one to
#: four patches wide: a single view of an ear), not a hole to fill, when its
#: loop has at least ``STRIP_RIM * sqrt(patches of its component)`` patches
#: (a disc of N patches has about 3.5 sqrt(N) on its rim) and
#: :data:`BORDER_SHARE` of them are on the data's border.  Filling it would
#: close the strip into a flat pillow, a second copy of the data folded onto
#: the first.  Measured here: bun000's ear strips 5.3 and 4.7, its chin
#: piece 3.8; every other hole on the tested files and shapes at most 1.1
#: (the bunny's base 0.5), but an open disk's rim 3.5 (an opening anyway).
STRIP_RIM = 2.5
#: ... and at least this share of its patches hold a point on the data's
#: border (the point-cloud test, rougher than a mesh's, :data:`BORDER_SHARE`).
#: Measured here: bun000's strip rims and openings 0.89-1.0; a hole of 61
#: patches on the closed rocker arm points (K = 567, seed 1663, 2.55
#: sqrt(N)), whose rows of samples give false border points, 0.59.
STRIP_SHARE = 0.75


def border_shares(loops: "list[np.ndarray]", labels: np.ndarray, border, least: int = 1) -> np.ndarray:
    """Share of each loop's patches with a point on a border of the data
    (``border``: point ids ``(m,)`` -> ``(m,) bool``) ``(len(loops),)``; one
    border test for the points of all of them (a test per loop cost 6 ms
    each on the bunny, K = 800)."""
    loops = [np.asarray(lp, np.int64) for lp in loops]
    if not loops:
        return np.zeros(0)
    pts = np.flatnonzero(np.isin(labels, np.concatenate(loops)))
    cnt = np.bincount(labels[pts[border(pts)]], minlength=int(labels.max()) + 1)
    return np.array([(cnt[lp] >= least).mean() for lp in loops])


def border_share(loop: np.ndarray, labels: np.ndarray, border, least: int = 1) -> float:
    """:func:`border_shares` of one loop."""
    return float(border_shares([loop], labels, border, least)[0])


def _loop_width(p: np.ndarray) -> float:
    """The diameter of a disc of the area of the closed polygon ``p (m, 3)``
    (its vector area: a slit is narrow however long)."""
    q = p - p.mean(axis=0)
    return 2.0 * float(np.sqrt(0.5 * np.linalg.norm(np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0)) / np.pi))


#: A hole of the dual at least ``wide`` across (:func:`build_dual`) is an
#: opening where this share of its patches hold WIDE_BORDER_POINTS border
#: points of the data or more each.
WIDE_BORDER_SHARE = 0.5
WIDE_BORDER_POINTS = 2


def _twisted_faces(faces: np.ndarray, votes: np.ndarray) -> np.ndarray:
    """Faces to drop so that the rest can be oriented: grow an orientation
    from the best-supported faces over shared edges; a face that meets
    already oriented neighbours with contradicting windings is dropped."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order

    nf = faces.shape[0]
    _, _, a, b, _ = face_adjacency(faces)
    g = coo_matrix((np.ones(a.size), (a, b)), shape=(nf, nf)).tocsr()
    g = g + g.T
    state = np.zeros(nf, np.int8)  # 0 unknown, +1 as given, -1 flipped
    drop = np.zeros(nf, bool)
    he_of = [{(r[0], r[1]), (r[1], r[2]), (r[2], r[0])} for r in faces.tolist()]
    for start in np.argsort(-votes, kind="stable").tolist():
        if state[start] or drop[start]:
            continue
        order = breadth_first_order(g, start, directed=False, return_predecessors=False)
        state[start] = 1
        for f in order[1:].tolist():
            if drop[f] or state[f]:
                continue
            want = 0
            bad = False
            for nb in g.indices[g.indptr[f] : g.indptr[f + 1]].tolist():
                if not state[nb] or drop[nb]:
                    continue
                hn = he_of[nb] if state[nb] > 0 else {(y, x) for x, y in he_of[nb]}
                # consistent as given when they share an edge in opposite directions
                s_ = 1 if any((y, x) in hn for x, y in he_of[f]) else -1
                if want == 0:
                    want = s_
                elif want != s_:
                    bad = True
                    break
            if bad:
                drop[f] = True
            else:
                state[f] = want or 1
    return drop


#: A twist of the dual (an orientation-reversing cycle of faces) at most
#: this many faces long is a local defect: its least supported face is
#: dropped.  Longer ones fall back to :func:`_twisted_faces`.
TWIST_CYCLE_MAX = 40


def _local_twist(faces: np.ndarray, votes: np.ndarray) -> np.ndarray:
    """``(T,) bool``: the least supported face of the shortest
    orientation-reversing cycle of faces, if that cycle is local (at most
    :data:`TWIST_CYCLE_MAX` faces); none otherwise.  Growing an orientation
    over the whole dual (:func:`_twisted_faces`) drops the faces where its
    fronts meet: on an open cylinder with one small twist by its rim
    (K = 530, seed 22995) two seams from rim to rim, which cut off half of
    it; the twist itself was a cycle of 14 faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    nf = faces.shape[0]
    drop = np.zeros(nf, bool)
    _, _, fa, fb, he = face_adjacency(faces)
    if fa.size == 0:
        return drop
    # consistent as given: the shared edge runs opposite ways in the two faces
    flip = faces[fb, he[:, 1] % 3] != faces[fa, (he[:, 0] + 1) % 3]
    g = coo_matrix((np.ones(fa.size), (fa, fb)), shape=(nf, nf)).tocsr()
    g = g + g.T
    # a search tree per component of the face graph, from its first face;
    # each tree edge's flip by its pair's key
    pk = np.minimum(fa, fb) * nf + np.maximum(fa, fb)
    pk_order = np.argsort(pk, kind="stable")
    pk_sorted = pk[pk_order]
    _, comp = connected_components(g, directed=False)
    parent = np.full(nf, -1, np.int64)
    up_flip = np.zeros(nf, np.int64)
    for start in np.unique(comp, return_index=True)[1].tolist():
        order, pred = breadth_first_order(g, start, directed=False, return_predecessors=True)
        kids = order[1:]
        up = pred[kids].astype(np.int64)
        parent[kids] = up
        # (the last pair of equal keys, should two faces share two edges)
        up_flip[kids] = flip[pk_order[np.searchsorted(pk_sorted, np.minimum(kids, up) * nf + np.maximum(kids, up), side="right") - 1]]
    # parity and depth along the trees to their roots, by pointer jumping
    parity, depth, jump = up_flip, (parent >= 0).astype(np.int64), parent.copy()
    while True:
        on = np.flatnonzero(jump >= 0)
        if on.size == 0:
            break
        parity[on] ^= parity[jump[on]]
        depth[on] += depth[jump[on]]
        jump[on] = jump[jump[on]]
    conflict = np.flatnonzero((parity[fa] ^ parity[fb]) != flip)
    if conflict.size == 0:
        return drop
    best: list[int] | None = None
    for i in conflict[np.argsort(depth[fa[conflict]] + depth[fb[conflict]], kind="stable")][:64].tolist():
        x, y = int(fa[i]), int(fb[i])
        px, py = [x], [y]
        while px[-1] != py[-1]:
            if depth[px[-1]] >= depth[py[-1]] and parent[px[-1]] >= 0:
                px.append(int(parent[px[-1]]))
            elif parent[py[-1]] >= 0:
                py.append(int(parent[py[-1]]))
            else:
                break
        cycle = px + py[:-1]
        if best is None or len(cycle) < len(best):
            best = cycle
    if best is None or len(best) > TWIST_CYCLE_MAX:
        return drop
    cyc = np.asarray(best, np.int64)
    drop[cyc[np.argmin(votes[cyc])]] = True
    return drop


def _hinge_faces(faces: np.ndarray, votes: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """Proposed faces to drop ``(F,) bool``: of two faces folded flat onto
    each other across an edge (:data:`HINGE_DEG`), the one fewer patches proposed.
    Such a fold can hinge a whole region of the dual onto the rest, turned
    inside out (rocker arm points, K = 1000: the top over the ring, 236 of
    1,913 faces, on one edge between a face of 1 vote and one of 3)."""
    _, _, fa, fb, he = face_adjacency(faces)
    drop = np.zeros(len(faces), bool)
    if fa.size == 0:
        return drop
    ca, cb = he[:, 0] % 3, he[:, 1] % 3
    P = centroids[np.stack([faces[fa, ca], faces[fa, (ca + 1) % 3], faces[fa, (ca + 2) % 3], faces[fb, (cb + 2) % 3]], 1)]
    i = np.flatnonzero(_folded(P[:, 0], P[:, 1], P[:, 2], P[:, 3], HINGE_DEG))
    va, vb = votes[fa[i]], votes[fb[i]]
    # only proposals (fills have 0 votes) and only where one side has more support
    weak = np.where(va < vb, fa[i], np.where(vb < va, fb[i], -1))
    wv = np.minimum(va, vb)
    weak = weak[(weak >= 0) & (wv > 0)]
    drop[weak] = True
    return drop


#: A piece cut off from the dual with at least this many faces, on the
#: data's border (:data:`WIDE_BORDER_SHARE`), is a flap of the data
#: (:func:`_open_flaps`).
FLAP_MIN_FACES = 4


def _piece_ids(faces: np.ndarray, k: int) -> np.ndarray:
    """The connected piece ``(F,)`` of each of ``faces (F, 3)`` (over ``k`` vertices)."""
    e = edges_of(faces)[0]
    _, comp = graph_components(e[:, 0], e[:, 1], k)
    return comp[faces[:, 0]]


def _open_flaps(faces: np.ndarray, drop: np.ndarray, labels: np.ndarray, border, k: int) -> np.ndarray:
    """``(F,) bool``: the faces of the pieces cut off from the dual
    (``drop``) that are a flap of open data: at least
    :data:`FLAP_MIN_FACES` faces, and at least :data:`WIDE_BORDER_SHARE` of
    their patches with :data:`WIDE_BORDER_POINTS` points on a border of the
    data (``border``: point ids -> bool; ``labels (n,)``: the points'
    patches).  Such a piece touches the rest only through a neck narrower
    than a patch (bun000, K = 400, seed 3: a sheet seen at a grazing angle,
    about 4 samples wide, 11 patches; dropped, its points were up to 7 % of
    the diagonal from the mesh); its patches are its own, so it covers data
    that no other face does.  A piece a repair cut off on closed data (the
    bunny's ear at K = 100) holds no border: it is dropped and refined."""
    out = np.zeros(len(faces), bool)
    idx = np.flatnonzero(drop)
    if idx.size < FLAP_MIN_FACES:
        return out
    cut = faces[idx]
    piece = _piece_ids(cut, k)
    for pid in np.flatnonzero(np.bincount(piece) >= FLAP_MIN_FACES).tolist():
        sel = piece == pid
        if border_share(np.unique(cut[sel]), labels, border, WIDE_BORDER_POINTS) >= WIDE_BORDER_SHARE:
            out[idx[sel]] = True
    return out


def _spurious_components(faces: np.ndarray, pairs: np.ndarray, k: int) -> np.ndarray:
    """Faces of dual components that are not the largest one within their
    connected piece of the patch adjacency graph (pieces cut off by repairs)."""
    _, pat = graph_components(pairs[:, 0], pairs[:, 1], k)
    e, _, _ = edges_of(faces)
    _, dc = graph_components(e[:, 0], e[:, 1], k)
    fcomp = dc[faces[:, 0]]
    size = np.bincount(fcomp, minlength=k)
    piece = pat[faces[:, 0]]
    best = np.full(k, -1, np.int64)
    order = np.argsort(size[fcomp], kind="stable")
    best[piece[order]] = fcomp[order]  # the last write is the largest
    return fcomp != best[piece]


def _border_apex(faces: np.ndarray, e: np.ndarray, c: np.ndarray, fe: np.ndarray) -> dict[tuple[int, int], int]:
    """Border edge (sorted pair) -> third vertex of the one triangle on it,
    from :func:`edges_of`'s ``e``, ``c``, ``fe`` of ``faces``."""
    fb, tb = np.nonzero(c[fe] == 1)
    return dict(zip(map(tuple, e[fe[fb, tb]].tolist()), faces[fb, (tb + 2) % 3].tolist()))


def _zip(a: list[int], b: list[int], centroids: np.ndarray) -> tuple[list[tuple[int, int, int]], float]:
    """A strip of ``len(a) + len(b)`` triangles joining two vertex-disjoint
    loops, from their closest pair, advancing each time on the loop whose
    next diagonal is shorter; ``b`` is taken in the direction that gives the
    shorter strip.  Returns the triangles and their mean diagonal length."""
    A, B = centroids[a], centroids[b]
    d = np.linalg.norm(A[:, None, :] - B[None, :, :], axis=2)
    i0, j0 = np.unravel_index(int(np.argmin(d)), d.shape)
    best: tuple[list[tuple[int, int, int]], float] = ([], np.inf)
    for step in (1, -1):
        ai = [a[(i0 + t) % len(a)] for t in range(len(a) + 1)]
        bj = [b[(j0 + step * t) % len(b)] for t in range(len(b) + 1)]
        i = j = 0
        tris, total = [], 0.0
        while i < len(a) or j < len(b):
            da = np.linalg.norm(centroids[ai[i + 1]] - centroids[bj[j]]) if i < len(a) else np.inf
            db = np.linalg.norm(centroids[ai[i]] - centroids[bj[j + 1]]) if j < len(b) else np.inf
            if da <= db:
                tris.append((ai[i], ai[i + 1], bj[j]))
                i += 1
                total += da
            else:
                tris.append((ai[i], bj[j + 1], bj[j]))
                j += 1
                total += db
        if total < best[1]:
            best = (tris, total)
    return best[0], best[1] / max(1, len(best[0]))


def _rejoin_cut_off(faces: np.ndarray, drop: np.ndarray, centroids: np.ndarray, min_faces: int = 20) -> list[tuple[int, int, int]]:
    """Strips (:func:`_zip`) that join each large piece cut off from the
    dual (``drop``: its faces, about to be removed) by its longest border loop to
    the closest border loop of the rest, where the strip is short (mean
    diagonal under twice the loops' mean edge) and folds over neither side.
    A region hinged on by a fold (:func:`_hinge_faces`) is cut off by the
    repairs; joined again this way it comes out the right way round."""
    rest_loops = [l for l in boundary_loops(faces[~drop]) if len(l) >= 3]
    cut = faces[drop]
    if not rest_loops or len(cut) < min_faces:
        return []
    e_all, c_all, fe_all = edges_of(faces)
    edge_set = {tuple(x) for x in e_all.tolist()}
    k = centroids.shape[0]
    e, _, _ = edges_of(cut)
    _, comp = graph_components(e[:, 0], e[:, 1], k)
    fcomp = comp[cut[:, 0]]
    out: list[tuple[int, int, int]] = []
    used_loops: set[int] = set()
    for cid in np.flatnonzero(np.bincount(fcomp) >= min_faces).tolist():
        loops = boundary_loops(cut[fcomp == cid])
        if not loops:
            continue
        lc = max(loops, key=len)  # its outer border; the others are holes still to fill
        cands = []
        for li, lb in enumerate(rest_loops):
            if li in used_loops or set(lb) & set(lc):
                continue
            tris, mean_diag = _zip(lc, lb, centroids)
            ring = np.r_[centroids[lc] - np.roll(centroids[lc], -1, 0), centroids[lb] - np.roll(centroids[lb], -1, 0)]
            cands.append((mean_diag / float(np.linalg.norm(ring, axis=1).mean()), li, tris))
        if not cands:
            continue
        ratio, li, tris = min(cands, key=lambda c: c[0])
        new = {(min(x, y), max(x, y)) for t in tris for x, y in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
        loop_edges = {(min(x, y), max(x, y)) for l in (lc, rest_loops[li]) for x, y in zip(l, l[1:] + l[:1])}
        if ratio >= 2.0 or (new - loop_edges) & edge_set:
            continue
        # no strip triangle may fold over the triangle beyond its loop edge
        apex = _border_apex(faces, e_all, c_all, fe_all)
        rows = [(x, y, t[(j + 2) % 3], apex[(min(x, y), max(x, y))]) for t in tris for j, (x, y) in enumerate(((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))) if (min(x, y), max(x, y)) in apex]
        if rows:
            P = centroids[np.asarray(rows, np.int64)]
            if _folded(P[:, 0], P[:, 1], P[:, 2], P[:, 3]).mean() > 0.1:
                continue
        used_loops.add(li)
        out.extend(tris)
    return out


#: Bridges at most per piece cut off from the dual (:func:`_bridge_cut_off`):
#: a flap of data joined to the rest at its two ends.
BRIDGES_PER_PIECE = 2
#: A bridge's new edges are at most this many times the mean border edge
#: of the two loops it joins round its ends.
BRIDGE_RUNG = 2.0
#: A bridge triangle folds (:func:`_folded`) where its half-plane and its
#: neighbour's across an edge stand closer than this: stricter than
#: :data:`FOLD_DEG`, as the fan mesh's faces round a bridge bend further
#: than the dual's (bun000, K = 100, seed 4: a bridge at 60 degrees gave two
#: fan faces 120 degrees apart).
BRIDGE_FOLD_DEG = 90.0


def _smallest_angle(p: np.ndarray) -> float:
    """The smallest interior angle (degrees) of triangles ``p (t, 3, 3)``."""
    e = [p[:, (i + 1) % 3] - p[:, i] for i in range(3)]
    cos = [-(e[i] * e[i - 1]).sum(axis=1) / np.maximum(np.linalg.norm(e[i], axis=1) * np.linalg.norm(e[i - 1], axis=1), 1e-300) for i in range(3)]
    return float(np.degrees(np.arccos(np.clip(np.max(cos), -1.0, 1.0))))


def _bridge_cut_off(faces: np.ndarray, drop: np.ndarray, centroids: np.ndarray, pairs: np.ndarray, tried: set, labels: np.ndarray, border) -> list[tuple[int, int, int]]:
    """Bridges of two triangles each that join each piece cut off from the
    dual (``drop``: its faces, about to be removed) where a PAT pair ``(P,
    2)`` links a vertex of its border loop to one of the rest's: a flap of
    data that touches the rest only through necks narrower than a patch, so
    that no junction joins the two (bun000's silhouette, K = 400-1,500: a
    piece of 2-11 faces, dropped before, left points 7 % of the diagonal
    from the mesh).  A bridge takes in a loop edge beside each end of the
    pair: a quad across the two, or two triangles on the pair itself; at
    most :data:`BRIDGES_PER_PIECE` a piece, apart, short
    (:data:`BRIDGE_RUNG`), folding over neither side nor onto itself, and
    the whole orientable.  Both patches of the pair hold a point on a border
    of the data (``labels (n,)``: the points' patches; ``border``: point ids
    -> bool, :meth:`Surface.border`): the gap beside a neck is an opening of
    the data; elsewhere a piece cut off is a repair's (the bunny points' ear
    at K = 100, whose patches the topology rounds then refine).  A piece is
    tried once (``tried``: the vertex sets of those tried, updated), so that
    a repair that cuts it off again ends it.  Returns the triangles to add."""
    rest, cut = faces[~drop], faces[drop]
    if len(rest) == 0 or len(cut) == 0:
        return []
    k = centroids.shape[0]
    e_all, c_all, fe_all = edges_of(faces)
    nbr = _border_neighbours(e_all[c_all == 1])
    apex = _border_apex(faces, e_all, c_all, fe_all)
    edge_set = set(map(tuple, e_all.tolist()))
    in_rest = np.zeros(k, bool)
    in_rest[rest.reshape(-1)] = True
    e, _, _ = edges_of(cut)
    _, comp = graph_components(e[:, 0], e[:, 1], k)
    piece = np.full(k, -1, np.int64)
    cv = unique1d(cut)
    piece[cv] = comp[cv]
    # a loop vertex has exactly two border neighbours (else its fan is not a disk's edge)
    on_loop = np.zeros(k, bool)
    on_loop[[v for v, w in nbr.items() if len(w) == 2]] = True
    P = centroids

    def key2(x: int, y: int) -> tuple[int, int]:
        return (x, y) if x < y else (y, x)

    def folds(tris: list[tuple[int, int, int]]) -> bool:
        rows = []
        for t in tris:
            for j in range(3):
                x, y = t[j], t[(j + 1) % 3]
                if key2(x, y) in apex:
                    rows.append((x, y, t[(j + 2) % 3], apex[key2(x, y)]))
        # the quad's two halves across its diagonal
        s = set(tris[0]) & set(tris[1])
        x, y = sorted(s)
        rows.append((x, y, (set(tris[0]) - s).pop(), (set(tris[1]) - s).pop()))
        R = P[np.asarray(rows, np.int64)]
        return bool(_folded(R[:, 0], R[:, 1], R[:, 2], R[:, 3], BRIDGE_FOLD_DEG).any())

    # one bridge joins two components and cannot twist; a second can, which
    # is told only where the rest is orientable (its twists may be repaired
    # later in the round: a piece of bun000 at K = 1,500)
    rest_ok: bool | None = None
    out: list[tuple[int, int, int]] = []
    pa, pb = pairs[:, 0], pairs[:, 1]
    for cid in np.unique(piece[cv]).tolist():
        verts = frozenset(np.flatnonzero(piece == cid).tolist())
        if verts in tried:
            continue
        tried.add(verts)
        mine = piece == cid
        sel = np.flatnonzero(mine[pa] & in_rest[pb] & on_loop[pa] & on_loop[pb])
        sel2 = np.flatnonzero(mine[pb] & in_rest[pa] & on_loop[pa] & on_loop[pb])
        links = [(int(pa[i]), int(pb[i])) for i in sel] + [(int(pb[i]), int(pa[i])) for i in sel2]
        if links:
            ends = np.unique(np.array(links).reshape(-1))
            pts = np.flatnonzero(np.isin(labels, ends))
            hit = set(unique1d(labels[pts[border(pts)]]).tolist())
            links = [(a, b) for a, b in links if a in hit and b in hit]
        if not links:
            continue
        cands = []
        for a, b in links:
            for a2 in nbr[a]:
                for b2 in nbr[b]:
                    if not (mine[a2] and in_rest[b2]):
                        continue
                    ring = np.mean([np.linalg.norm(P[x] - P[y]) for x, y in ((a, a2), (b, b2), (a, nbr[a][0]), (a, nbr[a][1]), (b, nbr[b][0]), (b, nbr[b][1]))])
                    # a quad across the two loop edges (rungs ab, a2b2), or two
                    # triangles on the pair itself (rungs ab, a2b, ab2), where
                    # the neck is narrower than the loop edges
                    for tris, new in (([(a, a2, b2), (a, b2, b)], ((a, b), (a2, b2), (a, b2))), ([(a, a2, b), (a2, b2, b)], ((a, b), (a2, b2), (a2, b))),
                                      ([(a, a2, b), (a, b, b2)], ((a, b), (a2, b), (a, b2)))):
                        lengths = [float(np.linalg.norm(P[x] - P[y])) for x, y in new]
                        if max(lengths) > BRIDGE_RUNG * ring or any(key2(x, y) in edge_set for x, y in new) or folds(tris):
                            continue
                        cands.append((-_smallest_angle(P[np.asarray(tris, np.int64)]), (a, a2, b, b2), tris))
        # the best shaped first: the adaptation holds a border node where it is
        # (bun000, K = 400, seeds 2 and 4: the shortest rungs first left a
        # smallest angle of 3.4 and 3.8 degrees)
        cands.sort(key=lambda c: c[0])
        chosen: list[tuple[int, int, int]] = []
        used: set[int] = set()
        n_bridges = 0
        for _, quad, tris in cands:
            if n_bridges == BRIDGES_PER_PIECE:
                break
            # apart from the bridges taken: one loop edge at least between them
            near = set(quad).union(*(nbr[v] for v in quad))
            if near & used:
                continue
            if n_bridges:
                if rest_ok is None:
                    rest_ok = _orientable(rest)
                if not rest_ok or not _orientable(np.concatenate([faces, np.array(out + chosen + tris, np.int64)])):
                    continue
            chosen.extend(tris)
            used.update(quad)
            n_bridges += 1
        out.extend(chosen)
    return out


def _valence_flips(
    faces: np.ndarray, centroids: np.ndarray, pat: set[tuple[int, int]], free: np.ndarray | None = None, rounds: int = 8
) -> tuple[np.ndarray, int]:
    """Flip dual edges (a, c) between triangles (a, c, b) and (c, a, d) to
    (b, d) where b and d are adjacent patches as well (four patches meet
    there, so both diagonals represent the junction) or both triangles are
    ``free`` (``(T,) bool``: hole fills, which no data decides), the flip brings the
    valences of a, b, c, d closer to 6 by at least 2, and the two new
    triangles do not fold onto each other.  A patch's valence in the dual is
    the corner count of its polygon, so this makes more hexagons.  Returns
    the faces and the number of flips."""
    faces = np.asarray(faces, np.int64).copy()
    k = centroids.shape[0]
    total = 0
    for _ in range(rounds):
        e, c, fe = edges_of(faces)
        deg = np.bincount(e.reshape(-1), minlength=k)
        _, ei, fa, fb, he = face_adjacency(faces)
        ca, cb = he[:, 0] % 3, he[:, 1] % 3
        a, cc = faces[fa, ca], faces[fa, (ca + 1) % 3]
        b, d = faces[fa, (ca + 2) % 3], faces[fb, (cb + 2) % 3]
        dev = lambda v: np.abs(v - 6)  # noqa: E731
        gain = dev(deg[a]) + dev(deg[cc]) + dev(deg[b]) + dev(deg[d]) - dev(deg[a] - 1) - dev(deg[cc] - 1) - dev(deg[b] + 1) - dev(deg[d] + 1)
        cand = (b != d) & (c[ei] == 2) & (gain >= 2) & (deg[a] > 3) & (deg[cc] > 3)
        # the set lookups only for the few that gain
        ci = np.flatnonzero(cand)
        lo, hi = np.minimum(b[ci], d[ci]), np.maximum(b[ci], d[ci])
        # is (lo, hi) an edge already: a search in the edges' keys, sorted as
        # edges_of sorts its pairs (a set of all the edges' tuples took 3.3
        # ms a round on the rocker arm points at K = 807, two thirds of the
        # flips' time)
        ekeys, ckeys = _pair_keys(e[:, 0], e[:, 1], k), _pair_keys(lo, hi, k)
        pos = np.minimum(np.searchsorted(ekeys, ckeys), max(ekeys.size - 1, 0))
        is_edge = ((ekeys[pos] == ckeys) if ekeys.size else np.zeros(ci.size, bool)).tolist()
        both_free = (free[fa[ci]] & free[fb[ci]]).tolist() if free is not None else [False] * ci.size
        cand[ci] = [((x, y) in pat or fr) and not ie for x, y, fr, ie in zip(lo.tolist(), hi.tolist(), both_free, is_edge)]
        if cand.any():
            P = centroids[np.stack([b, d, a, cc], 1)[cand]]
            ok = ~_folded(P[:, 0], P[:, 1], P[:, 2], P[:, 3])
            idx = np.flatnonzero(cand)[ok]
        else:
            idx = np.zeros(0, np.int64)
        if idx.size == 0:
            break
        # one flip per patch and round (valences change under each other)
        idx = idx[np.argsort(-gain[idx], kind="stable")]
        busy = np.zeros(k, bool)
        take = []
        for i in idx.tolist():
            q = (a[i], cc[i], b[i], d[i])
            if busy[list(q)].any():
                continue
            busy[list(q)] = True
            take.append(i)
        t = np.asarray(take, np.int64)
        faces[fa[t]] = np.stack([a[t], b[t], d[t]], 1)
        faces[fb[t]] = np.stack([cc[t], d[t], b[t]], 1)
        total += t.size
    return np.sort(faces, axis=1), total


def _add_edges(edge_set: set[tuple[int, int]], tris: list[tuple[int, int, int]]) -> None:
    """Add the edges of ``tris`` to ``edge_set`` (sorted pairs)."""
    for a, b, c in tris:
        edge_set.update({(min(a, b), max(a, b)), (min(b, c), max(b, c)), (min(a, c), max(a, c))})


#: A proposed junction whose mid-point (of its three centroids) lies at
#: least this share of its mean side from the nearest sample may be false
#: (:func:`_false_junctions`).  Measured: the three patches round an open
#: cylinder's rim at K = 6 propose a cap at 0.63-0.64; the proposals taken
#: on the data files and the tests' shapes (K = 6-807) reach 0.53 (a torus
#: at K = 12), those of them that no point meets 0.28.
JUNCTION_GAP = 0.45


def _false_junctions(tri: np.ndarray, centroids: np.ndarray, tree, labels: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``(J,) bool``: proposed junctions ``tri (J, 3)`` that are no meeting
    of their three patches: the mid-point of their centroids at least
    :data:`JUNCTION_GAP` of their mean side off the data, and no point of
    one of the three with graph ``edges (m, 2)`` to both others (the
    patches round a rim each meet the next on the rim, and all three
    nowhere: a cap over the opening).  ``labels (n,)``: the points' patches."""
    c = centroids[tri]
    side = np.linalg.norm(c - np.roll(c, 1, axis=1), axis=2).mean(axis=1)
    far = np.flatnonzero(tree.query(c.mean(axis=1))[0] >= JUNCTION_GAP * side)
    out = np.zeros(len(tri), bool)
    if far.size == 0:
        return out
    k = centroids.shape[0]
    involved = np.zeros(k + 1, bool)
    involved[tri[far].reshape(-1)] = True
    la, lb = labels[edges[:, 0]], labels[edges[:, 1]]
    m = (la != lb) & involved[la] & involved[lb]
    # (point, patch it touches) pairs, each point's own patch besides
    p = np.r_[edges[m, 0], edges[m, 1]].astype(np.int64)
    q = np.r_[lb[m], la[m]].astype(np.int64)
    touch = unique1d(p * (k + 1) + q)
    p, q = touch // (k + 1), touch % (k + 1)
    out[far] = True
    if p.size == 0:
        return out
    # each point's own patch with every two patches it touches: the triples
    # that meet at it (a point touches a few patches: a loop over those few)
    start = np.flatnonzero(np.r_[True, p[1:] != p[:-1]])
    count = np.diff(np.r_[start, p.size])
    own = labels[p[start]].astype(np.int64)
    met = [np.zeros(0, np.int64)]
    for i in range(int(count.max(initial=0))):
        for j in range(i + 1, int(count.max(initial=0))):
            g = np.flatnonzero(count > j)
            t = np.sort(np.stack([own[g], q[start[g] + i], q[start[g] + j]], axis=1), axis=1)
            met.append((t[:, 0] * (k + 1) + t[:, 1]) * (k + 1) + t[:, 2])
    f = np.sort(tri[far], axis=1).astype(np.int64)
    out[far] = ~np.isin((f[:, 0] * (k + 1) + f[:, 1]) * (k + 1) + f[:, 2], np.concatenate(met))
    return out


#: Four-patch junctions that the dual cuts open are taken (:func:`_open_quads`).
QUADS = True


def _open_quads(faces: np.ndarray, quads: np.ndarray, centroids: np.ndarray, tree, labels: np.ndarray, edges: np.ndarray | None, border=None) -> np.ndarray:
    """The two triangles ``(2Q', 3)`` of each of ``quads (Q, 4)``
    (:func:`quad_junctions`) that ``faces`` leave cut open (no cycle edge
    in two faces, one at least in none: no loop of the dual's border runs
    round it, so no hole fill sees it) and whose diagonal is no edge yet;
    neither half a false junction (:func:`_false_junctions`, where the
    points' graph ``edges`` is given), nor the pair the fill of an opening
    (:func:`_hole_is_opening`, and along an input mesh's ``border`` by
    :data:`BORDER_SHARE`, as a hole is).  Where such quads overlap, the
    dual's repairs that follow settle it."""
    e, c, _ = edges_of(faces)
    k = centroids.shape[0]
    keys = _pair_keys(e[:, 0], e[:, 1], k)
    o = np.argsort(keys)
    keys, c = keys[o], c[o]

    def count(x, y):
        # faces on each edge (x, y)
        q = _pair_keys(x, y, k)
        if keys.size == 0:
            return np.zeros(q.shape, np.int64)
        pos = np.minimum(np.searchsorted(keys, q), keys.size - 1)
        return np.where(keys[pos] == q, c[pos], 0)

    ring = np.stack([count(quads[:, i], quads[:, (i + 1) % 4]) for i in range(4)], 1)
    ok = (ring <= 1).all(axis=1) & (ring == 0).any(axis=1) & (count(quads[:, 0], quads[:, 2]) == 0)
    q = quads[ok]
    halves = np.stack([q[:, [0, 1, 2]], q[:, [0, 2, 3]]], 1)
    if len(q) and edges is not None:
        halves = halves[~_false_junctions(np.sort(halves.reshape(-1, 3), axis=1), centroids, tree, labels, edges).reshape(-1, 2).any(axis=1)]
    if len(halves):
        # ... nor a gap in the data, judged as a hole's fill is (a base hole
        # of the bunny mesh at K = 64 beside a cut-open quad)
        used = np.zeros(k, bool)
        used[faces.reshape(-1)] = True
        halves = halves[[not _hole_is_opening(h.tolist(), np.r_[h[0], h[1][2]], centroids, tree, labels, used)
                         and (border is None or border_share(np.r_[h[0], h[1][2]], labels, border) < BORDER_SHARE) for h in halves]]
    return halves.reshape(-1, 3)


def build_dual(
    centroids: np.ndarray,
    normals: np.ndarray,
    pairs: np.ndarray,
    points: np.ndarray,
    labels: np.ndarray,
    max_rounds: int = 40,
    max_hole: int = 400,
    tree=None,
    border=None,
    strip_border=None,
    flip_valence: bool = True,
    wide: float | None = None,
    flaps: bool = False,
    edges: np.ndarray | None = None,
) -> Dual:
    """The dual complex of ``K`` patches: centroids ``(K, 3)``, patch normals
    ``(K, 3)``, PAT pairs ``(P, 2)``, the input ``points (n, 3)`` and their
    patch ``labels (n,)`` (to tell holes of the dual from openings of the data).  Raises RuntimeError if no
    manifold dual can be made.  ``tree``: a ``cKDTree`` of ``points`` to
    reuse; ``border``: point ids ``(m,)`` -> ``(m,) bool``, on a border of the
    data (:meth:`Surface.border`): a hole along the data's border is an
    opening (:data:`BORDER_SHARE`), never filled; ``strip_border`` (the same
    for a point cloud, whose border test is rougher): only a hole that is
    the whole rim of a strip of data is kept open by it (:data:`STRIP_RIM`);
    ``wide``: a hole whose loop through the centroids is at least this wide
    (:func:`_loop_width`) is kept open where its patches hold the data's border
    (:data:`WIDE_BORDER_SHARE`; the mesh at a K too coarse for the gap probes
    to see a wide opening of its finer reference); ``flaps``: a piece cut
    off that no strip nor bridge joins to the rest stays, as a piece of its
    own, where it is a flap of open data (:func:`_open_flaps`); ``edges``:
    the points' graph ``(m, 2)``, by which a proposed junction whose
    mid-point lies off the data is dropped where no point meets its three
    patches (:func:`_false_junctions`)."""
    from scipy.spatial import cKDTree

    if tree is None or tree.n != len(points):
        tree = cKDTree(points)
    tree = _SpacingTree(tree)
    k = centroids.shape[0]
    cand, gaps = umbrella_candidates(centroids, normals, pairs, gaps=True)
    quads = quad_junctions(gaps, centroids) if QUADS else np.zeros((0, 4), np.int64)
    tri = np.sort(cand, axis=1)
    if tri.size == 0:
        raise RuntimeError("no junctions found: the patches do not form a surface (too few patches or points?)")
    key = (tri[:, 0] * k + tri[:, 1]) * k + tri[:, 2]
    uk, first, votes = np.unique(key, return_index=True, return_counts=True)
    tri = tri[first]
    false = _false_junctions(tri, centroids, tree, labels, edges) if edges is not None else np.zeros(len(tri), bool)
    tri, votes = tri[~false], votes[~false]
    order = np.argsort(-votes, kind="stable")
    faces, fvotes = tri[order], votes[order]
    stats = {"proposed": int(uk.size), "agreed": int((votes >= 3).sum()), "filled": 0, "removed": 0, "hinges": 0, "rejoined": 0, "bridged": 0, "flaps": 0,
             "false_junctions": int(false.sum()), "quad_junctions": 0}
    flap = np.zeros(k, bool)  # patches of flaps kept as pieces of their own (:func:`_open_flaps`)
    rim = border if border is not None else strip_border  # the data's border test, either kind
    kept_open: set[tuple[int, ...]] = set()  # holes left open (openings, or no fill found)
    openings: set[tuple[int, ...]] = set()  # holes judged openings of the data
    partial_tried: set[tuple[int, ...]] = set()  # openings whose on-data part was filled once
    partial_parents: list[frozenset[int]] = []  # their loops' patches
    pat_set = set(map(tuple, np.sort(pairs, axis=1).tolist()))
    bridged: set[frozenset[int]] = set()  # pieces cut off that :func:`_bridge_cut_off` tried
    quads_tried = False

    def cut_quads() -> bool:
        # 5. once nothing else changes: four-patch junctions that the dual
        # cuts open (a cycle edge in no face, none in two), which no hole
        # fill sees (a band between an open cylinder's rims at K = 6 met at
        # one, and was cut from rim to rim)
        nonlocal quads_tried, faces, fvotes
        if quads_tried or not len(quads):
            return False
        quads_tried = True
        halves = _open_quads(faces, quads, centroids, tree, labels, edges, border)
        if not len(halves):
            return False
        faces = np.concatenate([faces, halves])
        fvotes = np.concatenate([fvotes, np.full(len(halves), 3, np.int64)])
        stats["quad_junctions"] += len(halves) // 2
        return True

    for _ in range(max_rounds):
        changed = False
        # 1. edges with more than two triangles: keep the two best supported
        e, c, fe = edges_of(faces)
        if (c > 2).any():
            order = np.argsort(-fvotes, kind="stable")
            faces, fvotes, fe = faces[order], fvotes[order], fe[order]
            # only faces on such edges can lose (the rest have no edge in 3 faces)
            over = c > 2
            seen = np.zeros(len(e), np.int64)
            keep = np.ones(len(faces), bool)
            for t in np.flatnonzero(over[fe].any(axis=1)).tolist():
                es = [x for x in fe[t].tolist() if over[x]]
                if any(seen[x] >= 2 for x in es):
                    keep[t] = False
                else:
                    for x in es:
                        seen[x] += 1
            stats["removed"] += int((~keep).sum())
            faces, fvotes = faces[keep], fvotes[keep]
            changed = True
        # 2. vertices with several fans: keep the largest fan
        fans = vertex_fans(faces, k)
        bad_v = np.flatnonzero(fans > 1)
        if bad_v.size:
            drop: set[int] = set()
            for v in bad_v.tolist():
                fs = np.flatnonzero((faces == v).any(axis=1)).tolist()
                groups: list[set[int]] = []
                for f in fs:
                    others = set(faces[f].tolist()) - {v}
                    hit = [g for g in groups if any(others & (set(faces[h].tolist()) - {v}) for h in g)]
                    merged = {f}.union(*hit) if hit else {f}
                    groups = [g for g in groups if g not in hit] + [merged]
                groups.sort(key=lambda g: (len(g), sum(int(fvotes[h]) for h in g)), reverse=True)
                for g in groups[1:]:
                    drop.update(g)
            keep = np.ones(len(faces), bool)
            keep[list(drop)] = False
            faces, fvotes = faces[keep], fvotes[keep]
            stats["removed"] += len(drop)
            continue
        # 3. pieces cut off from their surface, and faces that prevent a
        # consistent orientation
        drop = _spurious_components(faces, pairs, k) & ~flap[faces].all(axis=1)
        if drop.any():
            strips = _rejoin_cut_off(faces, drop, centroids)
            if strips:
                faces = np.concatenate([faces, np.array(strips, np.int64)])
                fvotes = np.concatenate([fvotes, np.zeros(len(strips), np.int64)])
                stats["rejoined"] += len(strips)
                continue
            bridges = _bridge_cut_off(faces, drop, centroids, pairs, bridged, labels, border if border is not None else strip_border) if border is not None or strip_border is not None else []
            if bridges:
                faces = np.concatenate([faces, np.array(bridges, np.int64)])
                fvotes = np.concatenate([fvotes, np.zeros(len(bridges), np.int64)])
                stats["bridged"] += len(bridges) // 2
                continue
            if flaps and rim is not None:
                # a flap of open data that no strip nor bridge joins to the
                # rest stands as a piece of its own rather than being dropped
                keep = _open_flaps(faces, drop, labels, rim, k)
                if keep.any():
                    flap[faces[keep].reshape(-1)] = True
                    stats["flaps"] += int(len(np.unique(_piece_ids(faces[keep], k))))
                    drop &= ~keep
        if not drop.any() and not _orientable(faces):
            drop = _local_twist(faces, fvotes)
            if not drop.any():
                drop = _twisted_faces(faces, fvotes)
        if not drop.any():
            drop = _hinge_faces(faces, fvotes, centroids)
            stats["hinges"] += int(drop.sum())
        if drop.any():
            faces, fvotes = faces[~drop], fvotes[~drop]
            stats["removed"] += int(drop.sum())
            continue
        # 4. holes of the dual where the data goes on: fill them
        loops = [lp for lp in boundary_loops(faces) if len(lp) <= max_hole and tuple(sorted(lp)) not in kept_open]
        if not loops:
            # nothing to judge (the last round, as a rule): the edge sets
            # below cost a fifth of the model here (bunny points, K = 800)
            if changed or cut_quads():
                continue
            break
        e, c, fe = edges_of(faces)
        edge_set = {tuple(x) for x in e.tolist()}
        face_keys = set(map(tuple, np.sort(faces, axis=1).tolist())) if any(len(lp) == 3 for lp in loops) else set()
        apex = _border_apex(faces, e, c, fe)
        comp_of, comp_size = _dual_components(faces, e, k)
        added = []
        used = np.zeros(k, bool)
        used[faces.reshape(-1)] = True
        for loop in loops:
            lp = np.array(loop)
            # along the data's border: a strip's whole rim, an input mesh's
            # border, or a hole as wide as ``wide``
            along = (
                (strip_border is not None and len(loop) >= STRIP_RIM * np.sqrt(comp_size[comp_of[lp[0]]])
                 and border_share(lp, labels, strip_border) >= STRIP_SHARE)
                or (border is not None and border_share(lp, labels, border) >= BORDER_SHARE)
                or (wide is not None and rim is not None and _loop_width(centroids[lp]) >= wide
                    and border_share(lp, labels, rim, WIDE_BORDER_POINTS) >= WIDE_BORDER_SHARE)
            )
            if along:
                kept_open.add(tuple(sorted(loop)))
                openings.add(tuple(sorted(loop)))
                continue
            if len(loop) == 3 and tuple(sorted(loop)) in face_keys:
                # the rim of a lone triangle (a piece of the data three
                # patches large): its fill would be the same face again
                # (bun000, K = 146, seed 523: a duplicate face, and no model)
                kept_open.add(tuple(sorted(loop)))
                continue
            tris = _fill_loop(loop, centroids, edge_set, pat_set)
            if tris is None:
                kept_open.add(tuple(sorted(loop)))
                continue
            key = tuple(sorted(loop))
            parent = next((pv for pv in partial_parents if pv.issuperset(loop)), None)
            if parent is not None and len(parent) > len(loop):
                # what a partial fill left of an opening: open where a probe
                # is off the data (the loop's own edges are the fill's, longer
                # than the opening's, and would close it by the rule below)
                probe = _probe_fill(tris, lp, centroids, tree, labels, used, strict=True)
                if probe is None or probe[0].any():
                    kept_open.add(key)
                    openings.add(key)
                    continue
            untried = key not in partial_tried
            opening = _hole_is_opening(tris, lp, centroids, tree, labels, used)
            # the fill that goes in: ears that do not fold, where that fill
            # also lies on the data (measured on the rocker arm points, K =
            # 800: 7-22 faces against the surface after adaptation -> 0)
            fill = _fill_loop(loop, centroids, edge_set, pat_set, apex) if untried or not opening else None
            # an opening if either fill finds a gap in the data (the second,
            # across the hole the other way, can find one the first missed)
            opening = opening or (fill is not None and _hole_is_opening(fill, lp, centroids, tree, labels, used))
            if opening and untried:
                partial_tried.add(key)
                whole = fill or tris
                part, on_data = _on_data_part(whole, lp, centroids, normals, tree, labels, used)
                if on_data:
                    # all of the fill lies on the data: the gap one probe
                    # found is the sampling's own (a torus at 14 points per
                    # patch: 1 probe of 78, 6 random K and seeds opened; at
                    # K = 154, seed 54911, a 7-patch hole, 1 probe of 65;
                    # the rocker arm points at K = 196, seed 87146: a fill
                    # on the data over a crease, 54 and 73 degrees from two
                    # patches' planes)
                    opening = False
                elif part and len(loop) >= PARTIAL_MIN:
                    # a large opening may hold data beside its gap: that
                    # part is filled, and the holes left are judged in turn
                    stats["partial_fills"] = stats.get("partial_fills", 0) + 1
                    partial_parents.append(frozenset(loop))
                    added.extend(part)
                    _add_edges(edge_set, part)
                    continue
            if opening:
                kept_open.add(key)
                openings.add(key)
                continue
            if fill is not None:
                tris = fill
            added.extend(tris)
            _add_edges(edge_set, tris)
        if added:
            faces = np.concatenate([faces, np.array(added, np.int64)])
            fvotes = np.concatenate([fvotes, np.zeros(len(added), np.int64)])
            stats["filled"] += len(added)
            changed = True
        if not changed and not cut_quads():
            break
    if faces.size == 0:
        raise RuntimeError("could not build a polyhedral model: no junctions survived")
    if strip_border is not None:
        faces, fvotes, pillow_loops = _open_pillows(faces, fvotes, centroids, labels, strip_border)
        openings.update(tuple(sorted(lp)) for lp in pillow_loops)
        stats["pillows_opened"] = len(pillow_loops)
    if flip_valence:
        faces, nflip = _valence_flips(faces, centroids, pat_set, free=fvotes == 0)
        stats["valence_flips"] = nflip
    topo = analyse(np.asarray(centroids), faces)
    if topo.non_manifold_edges or topo.non_manifold_vertices or topo.duplicate_faces:
        raise RuntimeError(f"could not build a manifold polyhedral model ({', '.join(topo.problems())})")
    try:
        faces = orient_faces(faces, centroids)
    except ValueError as exc:
        raise RuntimeError(f"could not build a polyhedral model: {exc}") from None
    used = unique1d(faces)
    stats["isolated_patches"] = int(k - used.size)
    opening = np.zeros(k, bool)
    for loop in boundary_loops(faces):
        if len(loop) > max_hole or tuple(sorted(loop)) in openings:
            opening[loop] = True
    return Dual(faces=faces, votes=fvotes, stats=stats, opening=opening)
