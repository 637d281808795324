"""Combinatorial checks of a triangle mesh: the complete topological structure (CTS).

All functions take faces ``(F, 3)`` of vertex indices and count edges and
vertex fans themselves (no mesh library involved), so that tests and the
pipeline's own validation share one independent definition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import connected_components


def row_keys(rows: np.ndarray) -> np.ndarray:
    """One int64 key per row of a non-negative integer array ``(m, c)``, equal
    keys for equal rows: 1-D uniques are far faster than ``np.unique(axis=0)``."""
    r = np.asarray(rows, np.int64)
    if r.shape[0] == 0:
        return np.zeros(0, np.int64)
    base = int(r.max()) + 1
    if base ** r.shape[1] >= 2**63:
        raise OverflowError("rows too large for int64 keys")
    key = r[:, 0].copy()
    for c in range(1, r.shape[1]):
        key = key * base + r[:, c]
    return key


def edges_of(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique undirected edges ``(E, 2)`` (sorted pairs), the number of faces on
    each ``(E,)``, and for each face corner its edge index ``(F, 3)`` (edge
    ``t`` of face ``f`` joins corners ``t`` and ``t + 1``)."""
    f = np.asarray(faces, np.int64)
    if f.size == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    a, b = f.reshape(-1), np.roll(f, -1, axis=1).reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    base = int(f.max()) + 1
    if base * base >= 2**63:
        raise OverflowError("vertex indices too large for int64 edge keys")
    key = lo * base + hi
    # one unstable argsort instead of np.unique's stable one with its three
    # extra outputs (bunny mesh, 69,451 faces: 42 -> 14 ms; the same result)
    order = np.argsort(key)
    ks = key[order]
    new = np.empty(ks.size, bool)
    new[0] = True
    np.not_equal(ks[1:], ks[:-1], out=new[1:])
    starts = np.flatnonzero(new)
    inv = np.empty(ks.size, np.int64)
    inv[order] = np.cumsum(new) - 1
    counts = np.diff(np.append(starts, ks.size))
    first = order[starts]
    return np.stack([lo[first], hi[first]], 1), counts, inv.reshape(-1, 3)


def face_adjacency(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of faces across a shared edge.

    Returns the unique edges ``(E, 2)`` and, per pair ``(P,)``: the shared
    edge's index, the two faces, and the two half-edge ids (``3 * face +
    corner``, the half-edge running from that corner to the next).  An edge in
    more than two faces gives a pair for each consecutive two of them.
    """
    e, _, fe = edges_of(faces)
    flat = fe.reshape(-1)
    order = np.argsort(flat, kind="stable")
    fl = flat[order]
    same = np.flatnonzero(fl[1:] == fl[:-1])
    ha, hb = order[same], order[same + 1]
    return e, fl[same], ha // 3, hb // 3, np.stack([ha, hb], 1)


def boundary_loops(faces: np.ndarray, edges: tuple[np.ndarray, np.ndarray] | None = None) -> int:
    """Number of boundary loops (cycles of edges used by one face); assumes the
    mesh is vertex-manifold, so that boundary vertices have two boundary edges.
    ``edges``: the faces' unique edges and their face counts (:func:`edges_of`)
    where already known."""
    e, c = edges if edges is not None else edges_of(faces)[:2]
    b = e[c == 1]
    if b.size == 0:
        return 0
    verts, inv = np.unique(b, return_inverse=True)
    inv = inv.reshape(-1, 2)
    return int(graph_components(inv[:, 0], inv[:, 1], len(verts))[0])


def vertex_fans(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """For each vertex, the number of edge-connected fans of faces around it
    (1 for a manifold vertex, 0 for an unreferenced one) -> ``(V,)``."""
    f = np.asarray(faces, np.int64)
    nf = f.shape[0]
    if nf == 0:
        return np.zeros(n_vertices, np.int64)
    # nodes: the face corners; link two corners of the same vertex when
    # their faces share an edge that contains that vertex
    corner_v = f.reshape(-1)
    e, _, fe = edges_of(f)
    # per edge, the faces using it
    ef = fe.reshape(-1)
    ff = np.repeat(np.arange(nf), 3)
    order = np.argsort(ef, kind="stable")
    ef, ff = ef[order], ff[order]
    starts = np.flatnonzero(np.r_[True, ef[1:] != ef[:-1]])
    counts = np.diff(np.r_[starts, ef.size])
    pairs_a = []
    for m in np.unique(counts):
        if m < 2:
            continue
        s = starts[counts == m]
        for a in range(m):
            for b in range(a + 1, m):
                pairs_a.append(np.stack([ef[s + a], ff[s + a], ff[s + b]], 1))
    # (corner 3 t + c is vertex f[t, c] of face t)
    if pairs_a:
        p = np.concatenate(pairs_a)
        ev = e[p[:, 0]]
        ends = [ev[:, 0], ev[:, 1]]
        na = np.concatenate([3 * p[:, 1] + (f[p[:, 1]] == x[:, None]).argmax(axis=1) for x in ends])
        nb = np.concatenate([3 * p[:, 2] + (f[p[:, 2]] == x[:, None]).argmax(axis=1) for x in ends])
    else:
        na = nb = np.zeros(0, np.int64)
    n_comp, comp = graph_components(na, nb, 3 * nf)
    # a fan's corners are all one vertex's: each fan counts once, for its vertex
    vertex_of = np.zeros(n_comp, np.int64)
    vertex_of[comp] = corner_v
    return np.bincount(vertex_of, minlength=n_vertices)


def is_consistently_oriented(faces: np.ndarray) -> bool:
    """Every interior edge is traversed once in each direction."""
    f = np.asarray(faces, np.int64)
    he = np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)
    return unique1d(row_keys(he)).size == he.shape[0]


@dataclass
class MeshTopology:
    """Counts of a triangle mesh; see :func:`analyse`."""

    V: int
    E: int
    F: int
    components: int
    boundary_loops: int
    euler: int
    genus: int  # summed over components: sum(2 - 2 g_i - b_i) = V - E + F
    non_manifold_edges: int
    non_manifold_vertices: int
    unreferenced_vertices: int
    degenerate_faces: int
    duplicate_faces: int
    oriented: bool

    @property
    def is_cts(self) -> bool:
        return (
            self.non_manifold_edges == 0
            and self.non_manifold_vertices == 0
            and self.unreferenced_vertices == 0
            and self.degenerate_faces == 0
            and self.duplicate_faces == 0
            and self.oriented
            and self.F > 0
        )

    def counts(self) -> dict[str, int]:
        """V, E, T, genus, boundary_loops, components and euler, as reported."""
        return {
            "V": self.V, "E": self.E, "T": self.F, "genus": self.genus,
            "boundary_loops": self.boundary_loops, "components": self.components, "euler": self.euler,
        }

    def problems(self) -> list[str]:
        out = []
        for name in ("non_manifold_edges", "non_manifold_vertices", "unreferenced_vertices", "degenerate_faces", "duplicate_faces"):
            if getattr(self, name):
                out.append(f"{getattr(self, name)} {name.replace('_', ' ')}")
        if not self.oriented:
            out.append("inconsistent orientation")
        return out


def local_handles(faces: np.ndarray, n_vertices: int, rings: int = 3, centres: np.ndarray | None = None) -> np.ndarray:
    """``(C,) bool`` for the ``centres`` ``(C,)`` (default: every vertex):
    whether the neighbourhood of ``rings`` rings round it (the faces with
    all three corners within ``rings`` edges of it) holds a handle, a
    connected piece of genus at least 1.  A handle that small is the
    sampling's, not the surface's, where the mesh is much larger than the
    neighbourhood (the fandisk points at K = 642, 10 points a patch: a
    handle 80 faces round, across a groove; the rocker arm's own handle is
    no such neighbourhood's at K = 50-1000, nor a torus's at K = 20-200).
    Neighbourhoods with Euler characteristic under 0 (genus 1 with one
    border has -1) are candidates; each is then checked by
    :func:`surface_shape`."""
    from scipy.sparse import csr_matrix

    f = np.asarray(faces, np.int64)
    c = np.arange(n_vertices) if centres is None else np.asarray(centres, np.int64)
    out = np.zeros(c.size, bool)
    if f.shape[0] == 0 or c.size == 0:
        return out
    e, _, fe = edges_of(f)
    nv, nt, ne = n_vertices, f.shape[0], len(e)
    adj = csr_matrix((np.ones(2 * ne, np.int32), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(nv, nv))
    reach = csr_matrix((np.ones(c.size, np.int32), (np.arange(c.size), c)), shape=(c.size, nv))
    for _ in range(rings):
        reach = reach + reach @ adj
        reach.data[:] = 1
    # faces inside each neighbourhood (C, T): all three corners reached
    rows = np.repeat(np.arange(nt), 3)
    fv = csr_matrix((np.ones(3 * nt, np.int32), (rows, f.reshape(-1))), shape=(nt, nv))
    inside = (reach @ fv.T.tocsr()).tocsr()
    inside.data = (inside.data == 3).astype(np.int32)
    inside.eliminate_zeros()
    # their vertices and edges, each counted once
    fed = csr_matrix((np.ones(3 * nt, np.int32), (rows, fe.reshape(-1))), shape=(nt, ne))
    n_f = inside.getnnz(axis=1)
    chi = (inside @ fv).getnnz(axis=1) - (inside @ fed).getnnz(axis=1) + n_f
    for i in np.flatnonzero((chi < 0) & (n_f < nt)):
        sub = f[inside.indices[inside.indptr[i]:inside.indptr[i + 1]]]
        shape = surface_shape(np.unique(sub, return_inverse=True)[1].reshape(-1, 3))
        out[i] = shape is not None and shape[2] == 1 and shape[0] >= 1
    return out


def surface_shape(faces: np.ndarray, edges: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[int, int, int] | None:
    """Genus (summed over components), boundary loops and components of the
    surface ``faces (F, 3)`` form, from its connectivity alone; None where an
    edge has more than two faces (no genus).  A cheaper part of
    :func:`analyse` (no vertex fans, winding or geometry: 30 ms instead of
    146 on the 69,451 faces of the bunny; 9 given its ``edges``, the
    unique edges ``(E, 2)`` and their face counts ``(E,)`` of :func:`edges_of`)."""
    f = np.asarray(faces, np.int64)
    if f.size == 0:
        return 0, 0, 0
    e, ec = edges if edges is not None else edges_of(f)[:2]
    if (ec > 2).any():
        return None
    used = unique1d(f)
    nv = int(f.max()) + 1
    _, comp = graph_components(e[:, 0], e[:, 1], nv)
    ncomp = int(unique1d(comp[used]).size)
    bl = boundary_loops(f, (e, ec))
    genus2 = 2 * ncomp - bl - (int(used.size) - len(e) + f.shape[0])
    return (genus2 // 2 if genus2 % 2 == 0 else -1), bl, ncomp


def analyse(vertices: np.ndarray, faces: np.ndarray) -> MeshTopology:
    """Count everything the CTS definition needs, from scratch."""
    v = np.asarray(vertices)
    f = np.asarray(faces, np.int64)
    nv = v.shape[0]
    degenerate = int(((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])).sum())
    if f.size:
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
        scale = max(float(np.ptp(v, axis=0).max()), 1e-300)
        degenerate = int(max(degenerate, (area2 <= 1e-14 * scale * scale).sum()))
    dup = f.shape[0] - unique1d(row_keys(np.sort(f, axis=1))).size
    e, ec, _ = edges_of(f)
    fans = vertex_fans(f, nv)
    used = np.zeros(nv, bool)
    used[f.reshape(-1)] = True
    ncomp, comp = graph_components(e[:, 0], e[:, 1], nv)
    ncomp = int(unique1d(comp[used]).size)
    nm_edges = int((ec > 2).sum())
    bl = boundary_loops(f, (e, ec)) if nm_edges == 0 else -1
    V, E, F = int(used.sum()), int(len(e)), int(f.shape[0])
    chi = V - E + F
    # chi = sum_i (2 - 2 g_i - b_i)  ->  total genus g = (2 C - b - chi) / 2
    genus2 = 2 * ncomp - max(bl, 0) - chi
    return MeshTopology(
        V=V,
        E=E,
        F=F,
        components=ncomp,
        boundary_loops=bl,
        euler=chi,
        genus=genus2 // 2 if genus2 % 2 == 0 else -1,
        non_manifold_edges=nm_edges,
        non_manifold_vertices=int((fans > 1).sum()),
        unreferenced_vertices=int((~used).sum()),
        degenerate_faces=degenerate,
        duplicate_faces=int(dup),
        oriented=is_consistently_oriented(f),
    )


def orient_faces(faces: np.ndarray, vertices: np.ndarray | None = None) -> np.ndarray:
    """Faces with a consistent winding per component; with ``vertices``, closed
    components are turned outward (positive signed volume).  Raises ValueError
    on a non-manifold or non-orientable mesh.

    Vectorised as connected components of the orientation double cover: node
    ``f`` is face f as given, node ``f + F`` is f flipped; faces sharing an edge
    link same-state nodes when the edge runs opposite ways in them, crossed
    nodes otherwise.
    """
    f = np.array(faces, np.int64, copy=True)
    nf = f.shape[0]
    e, ec, fe = edges_of(f)
    if (ec > 2).any():
        raise ValueError("cannot orient: the mesh has non-manifold edges")
    he = np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)
    forward = he[:, 0] < he[:, 1]  # direction of each half-edge relative to its sorted edge
    _, _, a, b, hh = face_adjacency(f)
    consistent = forward[hh[:, 0]] != forward[hh[:, 1]]
    src = np.concatenate([np.where(consistent, a, a), np.where(consistent, a + nf, a + nf)])
    dst = np.concatenate([np.where(consistent, b, b + nf), np.where(consistent, b + nf, b)])
    _, lab = graph_components(src, dst, 2 * nf)
    if (lab[:nf] == lab[nf:]).any():
        raise ValueError("cannot orient: the mesh is not orientable")
    # per component of the cover pick the state that holds the smallest face
    # index as given; faces whose chosen state is the flipped one get flipped
    comp_face = np.minimum(lab[:nf], lab[nf:])  # one id per original component
    root = np.full(lab.max() + 1, nf, np.int64)
    np.minimum.at(root, comp_face, np.arange(nf))
    root_state = lab[root[comp_face]]  # the "as given" state of each component's root
    flip = lab[nf:] == root_state
    f[flip] = f[flip][:, ::-1]
    if vertices is not None:
        v = np.asarray(vertices, np.float64)
        vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]]))
        _, comp = np.unique(comp_face, return_inverse=True)
        nc = comp.max() + 1
        open_face = (ec[fe] == 1).any(axis=1)
        comp_open = np.bincount(comp, weights=open_face, minlength=nc) > 0
        comp_vol = np.bincount(comp, weights=vol, minlength=nc)
        sel = ((~comp_open) & (comp_vol < 0))[comp]
        f[sel] = f[sel][:, ::-1]
    return f


def graph_components(a: np.ndarray, b: np.ndarray, n: int) -> tuple[int, np.ndarray]:
    """Connected components of the undirected graph on ``n`` vertices with
    edges ``(a[i], b[i])``: their number and each vertex's ``(n,) int32``,
    as ``scipy.sparse.csgraph.connected_components`` numbers them (by their
    lowest vertex).  The CSR matrix is built here, by a count of ``a``
    (sorted first where it is not): scipy's own path from a COO matrix cost
    14 ms against 3.3 on the bunny points' 299,428 graph edges."""
    from scipy.sparse import csr_matrix

    a = np.asarray(a, np.int64)
    b = np.asarray(b, np.int64)
    if a.size and (a[1:] < a[:-1]).any():
        o = np.argsort(a, kind="stable")
        a, b = a[o], b[o]
    # (int32 indices where they fit: scipy's csgraph converts to them)
    it = np.int32 if max(n, a.size) < 2**31 - 1 else np.int64
    indptr = np.zeros(n + 1, it)
    np.cumsum(np.bincount(a, minlength=n), out=indptr[1:])
    return connected_components(csr_matrix((np.ones(a.size), b.astype(it), indptr), shape=(n, n)), directed=False)


def unique1d(a: np.ndarray) -> np.ndarray:
    """Sorted distinct values of a 1-D array: a sort and a mask, about 25x
    faster here than NumPy 2's hash-based ``np.unique`` on 10^5-10^6 ints."""
    s = np.sort(np.ravel(a))
    return s[np.r_[True, s[1:] != s[:-1]]] if s.size else s
