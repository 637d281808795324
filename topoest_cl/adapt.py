"""Stage: dynamic mesh adaptation (paper §V, Fig. 5): a damped mass-spring mesh on the surface.

Each edge is a spring of stiffness ``c`` whose rest length is the side of the
equilateral triangle with the area of each of its triangles (eq. 12),
averaged over its two triangles (eq. 11).  Nodes of mass ``m`` with damping
``gamma`` are moved by explicit Euler steps (eqs. 7-10) in the tangent plane
of the sampled surface and then projected back onto it, so the angles
improve while the approximation error stays put.  The spring step is the
OpenCL kernel ``kernels/springs.cl``.  On a point cloud the whole step stays
on the device: re-projection onto the quadric fitted at each node's nearest
input sample (``kernels/project.cl``; the KD-tree search for that sample is
refreshed on the host every few steps) and the fold check and undo
(``kernels/folds.cl``), in batches of steps that the host does not wait
for (:class:`_DeviceSteps`).  On an input mesh the re-projection is the closest
point on the input triangles around a vertex that walks with each node
(``kernels/project_mesh.cl``; the exact closest triangle is found with open3d
every few steps): a point on the mesh always, and 1.5-2x faster than an
open3d query per step on the host (bunny mesh, K = 800: 174 -> 69-96 ms for
the 50 steps).  ``use_kernel=False`` projects exactly (open3d) every step.

Sign convention: eq. (7) reads f - gamma v - g with g = sum_j s_ij; we take
the internal force as +sum_j s_ij (a stretched spring pulls its ends
together), which is the physically meaningful reading and the one that
converges.  Rest lengths are computed from the mesh at the start of
adaptation and recomputed from the current mesh every ``rest_every`` (10)
steps: the reference mesh (§V) made from the fan mesh's areas keeps its
uneven areas (a large fan triangle beside a small one), and an edge
between them has no length that suits both; renewing it lets the areas
even out (bunny points, K = 800, seeds 0-4: 93.7-94.8 % of angles in
[45, 75] with the initial rest lengths, 96.7-97.4 % renewed, the mean
distance to the data unchanged).  Within each 10 steps the target is
fixed, so the springs converge towards one equilibrium at a time.
Border nodes move along the border only:
the force on them is projected onto the direction between their two border
neighbours (then re-projected onto the surface), so the border keeps its
place while its triangles improve; where the border turns by more than
120 degrees (a corner) the node stays fixed, so the border keeps its shape.
Faces that the topology stage left folded against the surface are unfolded
first (:func:`_untangle`); a step that would turn a triangle over, or
against its nodes' surface normals, is undone for that triangle's nodes.
After the last step a sliver pass (:func:`_relax_slivers`, ``sliver_deg``;
0 turns it off) moves the nodes of triangles with an angle under 20 degrees
within their tangent plane where that widens the smallest angle around them.
Then the nodes of faces that stand steeply on the data, judged by the
data's own normals at their centroid and corners (edge-on across a thin
rim, or turned over where the nodes' normals, carried along the mesh, have
turned with them), take such a move where it lays them down
(:func:`_flatten_steep`, ``steep_cos``; None turns it off).
The faces left turned over at the end are reported (``AdaptResult.against``),
judged on a point cloud by the data's normals oriented along its graph
(:func:`normals.orient_normals`), which a wide fold of the mesh does not
turn; the pipeline refines the patches round them (``pipeline.FOLD_ROUNDS``).
Before that it tries :func:`side_repair`: on a part thinner than a patch (a
plate's rim wrapped by patches) a centroid or junction lies inside the
part, as near one side as the other, and some land on the side the mesh is
not on there; put back across, the faces round them face the right way.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from . import device as _device
from . import progress
from .report import triangle_angles, triangle_quality
from .topology import edges_of, face_adjacency, unique1d


@dataclass
class AdaptResult:
    """vertices ``(V, 3)`` after adaptation; max_displacement ``(iterations,)``
    largest node move per iteration (input units); timings in seconds."""

    vertices: np.ndarray
    max_displacement: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    reverted: int = 0
    unfolded: int = 0
    slivers_relaxed: int = 0
    #: nodes :func:`_side_repair` moved to the other side of a thin part
    side_moved: int = 0
    #: nodes :func:`_flatten_steep` moved off faces standing steeply on the data
    steep_moved: int = 0
    #: nodes :func:`_uncrease` moved to smooth out creases the steps made
    crease_moved: int = 0
    #: ``(T,) bool``: :attr:`against` as the springs and the sliver pass left
    #: it, before that last pass (the pipeline's fold rounds go by it, so
    #: that they take the same course with the pass as without)
    against_springs: np.ndarray | None = None
    #: ``(T,) bool``: faces left turned over, against the surface normal at
    #: their nodes (see the end of :func:`adapt`), the normals oriented by
    #: the data where it tells (:func:`_data_side`)
    against: np.ndarray | None = None


def rest_lengths(vertices: np.ndarray, faces: np.ndarray, edges=None) -> tuple[np.ndarray, np.ndarray]:
    """Unique edges ``(E, 2)`` and their rest lengths ``(E,)`` (eqs. 11-12);
    ``edges``: :func:`topology.edges_of` of the faces, if already at hand."""
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    p = np.take(v, f, axis=0)
    cr = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area = 0.5 * np.sqrt(np.einsum("ij,ij->i", cr, cr))
    side = np.sqrt(4.0 * np.sqrt(3.0) / 3.0 * area)
    e, cnt, fe = edges if edges is not None else edges_of(f)
    total = np.bincount(fe.reshape(-1), weights=np.repeat(side, 3), minlength=len(e))
    return e, total / cnt


def edge_faces(face_edges: np.ndarray, n_edges: int) -> np.ndarray:
    """The faces on each edge ``(E, 2)``, -1 second on a border edge, from
    each face corner's edge ``(F, 3)`` (:func:`topology.edges_of`)."""
    fe = np.asarray(face_edges, np.int64).reshape(-1)
    # an edge's two lowest corners, as a stable sort of the corners by edge
    # would give them first (bunny points, K = 1,500: 2.1 -> 0.7 ms)
    corner = np.arange(fe.size)
    first = np.full(n_edges, fe.size)
    np.minimum.at(first, fe, corner)
    other = corner != first[fe]
    second = np.full(n_edges, fe.size)
    np.minimum.at(second, fe[other], corner[other])
    out = np.full((n_edges, 2), -1, np.int64)
    out[:, 0] = first // 3
    two = second < fe.size
    out[two, 1] = second[two] // 3
    return out


def vertex_faces(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each node's face corners: the corner indices ``(3F,)`` grouped by
    node, in face order (corner ``c`` is corner ``c % 3`` of face ``c //
    3``), and the groups' CSR pointer ``(n + 1,)``."""
    corners = np.asarray(faces, np.int64).reshape(-1)
    return np.argsort(corners, kind="stable"), np.r_[0, np.cumsum(np.bincount(corners, minlength=n))]


def csr_adjacency(n: int, edges: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR vertex adjacency: ``indptr (n + 1,)``, neighbours and rest lengths per slot."""
    a = np.concatenate([edges[:, 0], edges[:, 1]]).astype(np.int64)
    b = np.concatenate([edges[:, 1], edges[:, 0]]).astype(np.int64)
    r = np.concatenate([rest, rest])
    # the (a, b) keys are unique: one argsort, not a lexsort (bunny K = 1,500:
    # 2.7 -> 0.5 ms, the same order)
    o = np.argsort(a * n + b)
    indptr = np.zeros(n + 1, np.int64)
    indptr[1:] = np.cumsum(np.bincount(a, minlength=n))
    return indptr, b[o], r[o]


def spring_step_reference(x, v, nrm, indptr, nbr, rest, line, c, gamma, m, dt):
    """NumPy reference of ``spring_step``: returns new velocities and positions
    ``(V, 3)``; ``line (V, 4)``: w = 1 for a border node moving along the unit
    direction xyz only (zero: fixed), w = 0 for a node in its tangent plane."""
    deg = np.diff(indptr)
    own = np.repeat(np.arange(len(x)), deg)
    r = x[nbr] - x[own]
    ln = np.linalg.norm(r, axis=1)
    k = np.where(ln > 0, c * (ln - rest) / np.where(ln > 0, ln, 1.0), 0.0)
    g = np.zeros_like(x)
    for d in range(3):
        g[:, d] = np.bincount(own, weights=k * r[:, d], minlength=len(x))
    f = g - gamma * v
    on_line = line[:, 3] > 0.5
    t = line[:, :3]
    fp = f - (f * nrm).sum(1, keepdims=True) * nrm
    v2 = v + dt / m * fp
    v2 -= (v2 * nrm).sum(1, keepdims=True) * nrm
    vl = v + dt / m * (f * t).sum(1, keepdims=True) * t
    vl = (vl * t).sum(1, keepdims=True) * t
    v2 = np.where(on_line[:, None], vl, v2)
    return v2, x + dt * v2


def border_lines(x: np.ndarray, border_edges: np.ndarray, corner_deg: float = 120.0) -> np.ndarray:
    """Constraints ``(V, 4)`` for :func:`spring_step_reference` / the kernel:
    each border node (two border edges ``(B, 2)``) moves along the unit
    direction between its border neighbours; where the border turns by more
    than ``corner_deg`` there, or the node is not on exactly two border
    edges, the direction is zero (held in place); other nodes get w = 0."""
    n = x.shape[0]
    out = np.zeros((n, 4))
    if border_edges.size == 0:
        return out
    cnt = np.bincount(border_edges.reshape(-1), minlength=n)
    out[cnt > 0, 3] = 1.0
    nd = np.flatnonzero(cnt == 2)
    bn = _border_neighbours(border_edges, n)
    p, q = bn[nd, 0], bn[nd, 1]
    u, w = x[nd] - x[p], x[q] - x[nd]
    lu, lw = np.linalg.norm(u, axis=1), np.linalg.norm(w, axis=1)
    cos_turn = (u * w).sum(1) / np.maximum(lu * lw, 1e-300)
    t = x[q] - x[p]
    lt = np.linalg.norm(t, axis=1, keepdims=True)
    t = np.where(lt > 0, t / np.maximum(lt, 1e-300), 0.0)
    t[cos_turn < np.cos(np.radians(corner_deg))] = 0.0
    out[nd, :3] = t
    return out


class SpringKernel:
    """The spring step on one device for one mesh (buffers kept between steps)."""

    def __init__(self, dev: "_device.Device", indptr, nbr, rest, line):
        self.dev = dev
        self.n = len(indptr) - 1
        ls = dev.local_size("spring_step")
        self.items = -(-self.n // ls) * ls
        self.kernel = dev.kernel("springs", "spring_step")
        self.indptr = dev.to_device(indptr.astype(np.int32))
        self.nbr = dev.to_device(nbr.astype(np.int32))
        self.rest = dev.to_device(rest.astype(np.float32))
        nb = 16 * self.n
        self.x, self.v, self.nrm, self.xo, self.line = (dev.empty(nb) for _ in range(5))
        self.set_lines(line)
        dev.write(self.v, np.zeros((self.n, 4), np.float32))
        self._out = np.empty((self.n, 4), np.float32)

    @staticmethod
    def _f4(a: np.ndarray) -> np.ndarray:
        out = np.zeros((a.shape[0], 4), np.float32)
        out[:, :3] = a
        return out

    def set_lines(self, line: np.ndarray) -> None:
        """Border constraints ``(V, 4)``, see :func:`border_lines`."""
        self.dev.write(self.line, np.ascontiguousarray(line, np.float32))

    def set_rest(self, rest: np.ndarray) -> None:
        """Rest lengths per CSR slot."""
        self.dev.write(self.rest, np.ascontiguousarray(rest, np.float32))

    def set_velocity(self, v: np.ndarray) -> None:
        self.dev.write(self.v, self._f4(v))

    def velocity(self) -> np.ndarray:
        out = np.empty((self.n, 4), np.float32)
        return self.dev.read(self.v, out)[:, :3].astype(np.float64)

    def step(self, x: np.ndarray, nrm: np.ndarray, c: float, gamma: float, m: float, dt: float) -> np.ndarray:
        self.dev.write(self.x, self._f4(x))
        self.dev.write(self.nrm, self._f4(nrm))
        self.run(self.x, self.nrm, self.xo, c, gamma, m, dt)
        self.dev.read(self.xo, self._out)
        return self._out[:, :3].astype(np.float64)

    def args(self, x_buf, nrm_buf, out_buf, c: float, gamma: float, m: float, dt: float) -> tuple:
        """The kernel's arguments for one step on device buffers (float4
        positions and normals in, positions out)."""
        return (x_buf, self.v, nrm_buf, self.indptr, self.nbr, self.rest, self.line,
                np.float32(c), np.float32(gamma), np.float32(1.0 / m), np.float32(dt), np.int32(self.n), out_buf)

    def run(self, x_buf, nrm_buf, out_buf, c: float, gamma: float, m: float, dt: float) -> None:
        """One step on device buffers."""
        self.dev.run(self.kernel, "spring_step", self.items, *self.args(x_buf, nrm_buf, out_buf, c, gamma, m, dt))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of ``(..., 3)`` arrays by components, bit for bit the
    same: its axis handling cost more than the products on the local
    passes' small arrays (17 x 3: 26 -> 10 us)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _face_normals(x: np.ndarray, f: np.ndarray) -> np.ndarray:
    p = np.take(x, f, axis=0)
    return _cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def _against(fn: np.ndarray, f: np.ndarray, onrm: np.ndarray) -> np.ndarray:
    """Faces ``(T,) bool`` whose normal ``fn (T, 3)`` points against the mean
    oriented surface normal of their nodes."""
    return (fn * (onrm[f[:, 0]] + onrm[f[:, 1]] + onrm[f[:, 2]])).sum(axis=1) <= 0


def _folded(x: np.ndarray, f: np.ndarray, onrm: np.ndarray) -> np.ndarray:
    """:func:`_against` for positions ``x (V, 3)``."""
    return _against(_face_normals(x, f), f, onrm)


#: A region of the data's oriented normals gives its nodes their side where
#: its nodes' mesh normals agree with it, weighted, by at least this margin
#: (a wrong join of two regions, a sparse thin plate's top and bottom, splits
#: its vote; measured on the four data files at K = 100-1,000 and on the
#: synthetic shapes: 0.94 to 1.0) ...
REGION_VOTE = 0.5
#: ... and where the node's fitted normal is within about 60 degrees of
#: the sample's (on a thin plate's rim the two can stand at right angles)
NODE_AGREE = 0.5


def _data_side(surface, hint: np.ndarray, nrm: np.ndarray, vn: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Each node's side ``(V, 1)`` (+-1 on its surface normal ``nrm``) from
    the data's oriented normals at its nearest sample ``hint (V,)``: a
    region's sign as a whole by the vote of its nodes' mesh normals ``vn
    (V, 3)`` summed over two rings, so that a fold of the mesh, however
    wide, does not turn it (the mesh's own side follows a fold wider than
    two rings: on the bunny's ears at K = 100-400, faces turned over
    against the true normals went unseen).  Nodes of a region without a
    clear vote (:data:`REGION_VOTE`), or whose normal stands across the
    sample's (:data:`NODE_AGREE`), keep ``side``."""
    on, region = surface.oriented_normals()
    o, rg = np.take(on, hint, axis=0), np.take(region, hint)
    sign = _region_signs(vn, o, rg, int(region.max()) + 1)[rg]
    dot = np.einsum("ij,ij->i", nrm, o)
    data = np.where(dot * sign < 0, -1.0, 1.0)[:, None]
    return np.where(((sign != 0) & (np.abs(dot) > NODE_AGREE))[:, None], data, side)


def _region_signs(vn: np.ndarray, o: np.ndarray, rg: np.ndarray, n_regions: int) -> np.ndarray:
    """Each data region's sign ``(n_regions,)`` (+-1; 0 without a clear
    vote, :data:`REGION_VOTE`): the vote of its nodes' mesh normals ``vn
    (V, 3)`` against the oriented normals ``o (V, 3)`` of their nearest
    samples, in regions ``rg (V,)``."""
    agree = np.einsum("ij,ij->i", vn, o) / np.maximum(np.linalg.norm(vn, axis=1), 1e-300)
    vote = np.bincount(rg, weights=agree, minlength=n_regions)
    weight = np.bincount(rg, weights=np.abs(agree), minlength=n_regions)
    return np.where(np.abs(vote) >= REGION_VOTE * np.maximum(weight, 1e-300), np.sign(vote), 0.0)


#: At most this many rounds of :func:`_side_repair`.
SIDE_ROUNDS = 4
#: The far side of a thin part lies within about 45 degrees of the normal.
ACROSS = 0.7


def _side_repair(x, f, indptr, nbr, surface, hint, rounds: int = SIDE_ROUNDS, k: int = 2048) -> tuple[np.ndarray, int]:
    """Nodes ``x (V, 3)`` put on the side of a thin part that the mesh says
    they are on: where a node's mesh normal (its faces and its neighbours'
    summed) points against the data's normal at its nearest sample ``hint
    (V,)`` (oriented along the data, each region's sign by the vote of its
    nodes, as :func:`_data_side`), by over 120 degrees, the node moves to
    the nearest sample within its mean edge whose normal agrees with the
    mesh's by under 60 degrees, straight across the part (within about 45
    degrees of the data's normal, :data:`ACROSS`) and more than two sample
    spacings away; only where most of its neighbours are on that side (not
    a fold of the mesh on one side).  Such a node is a vertex of the far side
    projected onto the near one: on a 100 x 100 x 1 plate patches wrap the
    rim, and their centroids and junctions lie inside the plate, as near to
    one side as to the other.  Returns positions (on the samples, for the
    caller to project) and the number of nodes moved."""
    on, region = surface.oriented_normals()
    deg = np.diff(indptr)
    own = np.repeat(np.arange(len(x)), deg)
    moved = 0
    for _ in range(rounds):
        vn = _ring_normals(_face_normals(x, f), f, indptr, nbr, rings=1)
        vu = vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
        rg = np.take(region, hint)
        vote = np.bincount(rg, weights=np.einsum("ij,ij->i", vu, np.take(on, hint, axis=0)), minlength=int(region.max()) + 1)
        sign = np.sign(vote)  # each region's outward sign, by its nodes
        out = lambda idx: np.take(on, idx, axis=0) * sign[np.take(region, idx)][..., None]
        wrong = np.flatnonzero(np.einsum("ij,ij->i", vu, out(hint)) < -0.5)
        if wrong.size:
            # and most of its neighbours are on the side its faces face (a
            # fold of the mesh on one side, an ear's at K = 200, has them
            # all on the node's side: moving it would take the fold across)
            cnt = deg[wrong]
            slot = np.repeat(indptr[wrong] - np.r_[0, np.cumsum(cnt)[:-1]], cnt) + np.arange(cnt.sum())
            nb_out = out(np.take(hint, nbr[slot]))
            agree = np.einsum("ij,ij->i", nb_out, np.repeat(vu[wrong], cnt, axis=0)) > 0.5
            share = np.bincount(np.repeat(np.arange(wrong.size), cnt), weights=agree, minlength=wrong.size) / np.maximum(cnt, 1)
            wrong = wrong[share >= 0.5]
        if wrong.size == 0:
            break
        mean_edge = np.bincount(own, weights=np.linalg.norm(x[nbr] - x[own], axis=1), minlength=len(x)) / np.maximum(deg, 1)
        # the far side lies a thickness away, beyond the near side's samples
        # round the node: many neighbours, only those within its mean edge
        dist, idx = surface.tree.query(x[wrong], k=min(k, len(surface.points)), distance_upper_bound=float(mean_edge[wrong].max()))
        found = np.isfinite(dist)
        idx = np.where(found, idx, 0)
        ok = (np.einsum("ijk,ik->ij", out(idx), vu[wrong]) > 0.5) & found & (dist < mean_edge[wrong, None])
        # straight across the part (along the node's data normal), and more
        # than two sample spacings away: a sample just beside the node whose
        # normal turns (a crease, a fold of the mesh) is no other side
        across = np.abs(np.einsum("ijk,ik->ij", surface.points[idx] - x[wrong, None, :], np.take(on, hint[wrong], axis=0)))
        ok &= (across > ACROSS * np.maximum(dist, 1e-300)) & (dist > 2.0 * surface.spacing[hint[wrong], None])
        has = ok.any(axis=1)
        if not has.any():
            break
        to = idx[np.flatnonzero(has), np.argmax(ok[has], axis=1)]
        x = x.copy()
        hint = hint.copy()
        x[wrong[has]] = surface.points[to]
        hint[wrong[has]] = to
        moved += int(has.sum())
    return x, moved


def _side_repairable(surface) -> bool:
    """A point-cloud surface with oriented normals and a KD-tree (what
    :func:`_side_repair` reads)."""
    return not getattr(surface, "is_mesh", False) and hasattr(surface, "oriented_normals") and hasattr(surface, "tree")


def side_repair(vertices: np.ndarray, faces: np.ndarray, surface) -> tuple[np.ndarray, int]:
    """:func:`_side_repair` on a mesh (vertices ``(V, 3)``, faces ``(T, 3)``)
    on a point-cloud ``surface``: the vertices put on their side of thin
    parts (on samples) and how many moved; 0 on any other surface."""
    x = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if not _side_repairable(surface) or len(f) == 0:
        return x, 0
    e, _, _ = edges_of(f)
    indptr, nbr, _ = csr_adjacency(len(x), e, np.zeros(len(e)))
    return _side_repair(x, f, indptr, nbr, surface, surface.nearest(x), rounds=SIDE_ROUNDS)


def _ring_normals(fn: np.ndarray, f: np.ndarray, indptr: np.ndarray, nbr: np.ndarray, rings: int = 2) -> np.ndarray:
    """Per node ``(V, 3)``: the sum of the face normals ``fn (T, 3)`` around
    it, then summed over ``rings`` rings of neighbours (CSR ``indptr``, ``nbr``)."""
    n = len(indptr) - 1
    vn = np.zeros((n, 3))
    for j in range(3):
        for d in range(3):
            vn[:, d] += np.bincount(f[:, j], weights=fn[:, d], minlength=n)
    own = np.repeat(np.arange(n), np.diff(indptr))
    for _ in range(rings):
        acc = vn.copy()
        for d in range(3):
            acc[:, d] += np.bincount(own, weights=vn[nbr, d], minlength=n)
        vn = acc
    return vn


def _tangent_step(x: np.ndarray, onrm: np.ndarray, ids: np.ndarray, indptr: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """Moves ``(len(ids), 3)`` of nodes ``ids`` to the mean of their mesh
    neighbours (CSR ``indptr``, ``nbr``), within their tangent planes."""
    cnt = np.diff(indptr)[ids]
    slot = np.repeat(indptr[ids] - np.r_[0, np.cumsum(cnt)[:-1]], cnt) + np.arange(cnt.sum())
    owner = np.repeat(np.arange(ids.size), cnt)
    mean = np.stack([np.bincount(owner, weights=x[nbr[slot], d], minlength=ids.size) for d in range(3)], 1)
    dx = mean / np.maximum(cnt, 1)[:, None] - x[ids]
    return dx - (dx * onrm[ids]).sum(axis=1, keepdims=True) * onrm[ids]


def _untangle(x, f, onrm, indptr, nbr, on_border, project, fold=None, rounds: int = 30):
    """Unfold faces that the topology stage left against the surface: nodes
    of folded faces (not on the border) move to the mean of their neighbours
    in their tangent plane and back onto the surface (after a third of the
    ``rounds``, their neighbours too; none further than half its mean edge
    from where it started), until no face is folded (or six rounds bring
    no gain: the best state is kept); a move that would shrink an
    unfolded face below 1 % of its area is not made (repeated means can
    pull a whole region into one point).  Returns positions, oriented normals and the
    number of faces turned over (unfolded); ``fold``: the folded faces at
    the start, if already at hand."""
    fold = _folded(x, f, onrm) if fold is None else fold
    if not fold.any():
        return x, onrm, 0
    fn0 = _face_normals(x, f)
    a0 = np.linalg.norm(fn0, axis=1)
    deg = np.diff(indptr)
    own = np.repeat(np.arange(len(x)), deg)
    # no node travels more than half its mean edge: repeated means would
    # otherwise pull a thin part (an ear at K = 100) down into the body
    x_start = x.copy()
    cap = 0.5 * np.bincount(own, weights=np.linalg.norm(x[nbr] - x[own], axis=1), minlength=len(x)) / np.maximum(deg, 1)
    grow = np.zeros(len(x), bool)
    best, since = (int(fold.sum()), x, onrm), 0  # the state with the fewest folds
    for r in range(rounds):
        move = np.zeros(len(x), bool)
        move[f[fold].reshape(-1)] = True
        if r == rounds // 3:
            since = 0  # the rings get their own rounds
        if r >= rounds // 3:  # stubborn folds: take the neighbours along
            grow |= move
            nb = np.zeros(len(x), bool)
            nb[nbr[grow[own]]] = True
            move |= nb
        move &= ~on_border
        if not move.any():
            break
        dx = _tangent_step(x, onrm, np.flatnonzero(move), indptr, nbr)
        off = x[move] + dx - x_start[move]
        lo = np.linalg.norm(off, axis=1)
        over = lo > cap[move]
        dx[over] = (x_start[move][over] + off[over] * (cap[move][over] / lo[over])[:, None]) - x[move][over]
        p, n = project(x[move] + dx)
        xn, on = x.copy(), onrm.copy()
        xn[move] = p
        on[move] = n * np.where((n * onrm[move]).sum(axis=1) < 0, -1.0, 1.0)[:, None]
        small = (np.linalg.norm(_face_normals(xn, f), axis=1) < 0.01 * a0) & ~fold
        if small.any():
            back = np.zeros(len(x), bool)
            back[f[small].reshape(-1)] = True
            xn[back], on[back] = x[back], onrm[back]
        x, onrm = xn, on
        fold = _folded(x, f, onrm)
        left = int(fold.sum())
        if left < best[0]:
            best, since = (left, x, onrm), 0
        else:
            since += 1
        if left == 0 or since >= 6:  # measured: no gain after 6 rounds without one
            break
    _, x, onrm = best
    return x, onrm, int(((_face_normals(x, f) * fn0).sum(axis=1) <= 0).sum())


def _undo_folds(x, nrm, xn, nn, f, ref, was):
    """Undo the moves of one step that fold a face (see :func:`adapt`):
    returns positions, normals, the next step's ``was`` and the nodes
    stopped ``(V,) bool``."""
    stopped = np.zeros(len(x), bool)
    for _ in range(8):  # undoing a node can fold a neighbouring face: repeat
        fold, against = fold_check_reference(xn, nn, f, ref, was, x)
        if not fold.any():
            return xn, nn, against, stopped
        bad = unique1d(f[fold])
        xn, nn = xn.copy(), nn.copy()
        xn[bad], nn[bad] = x[bad], nrm[bad]
        stopped[bad] = True
    stopped[:] = True  # still folding: this step is undone as a whole
    return x.copy(), nrm.copy(), was, stopped


def project_nodes_reference(q, fit, x_prev, n_prev, fixed):
    """NumPy reference of ``project_nodes``: positions and normals ``(V, 3)``
    and each node's move ``(V,)``; ``fit (V, 19)`` per node, see
    :meth:`surface.PointSurface.fit_rows`."""
    from .surface import PointSurface

    p, n = PointSurface._evaluate(q, fit[:, 0:3], fit[:, 3:6], fit[:, 6:9], fit[:, 9:12], fit[:, 12:18], fit[:, 18])
    n = n * np.where((n * n_prev).sum(axis=1) < 0, -1.0, 1.0)[:, None]
    fx = fixed.astype(bool)
    p[fx], n[fx] = x_prev[fx], n_prev[fx]
    return p, n, np.linalg.norm(p - x_prev, axis=1)


def project_mesh_reference(q, hint, mv, mf, mfn, vf_ptr, vf_idx, x_prev, n_prev, fixed):
    """NumPy reference of ``project_mesh_nodes``: positions and normals
    ``(V, 3)``, each node's move ``(V,)`` and its new hint vertex ``(V,)``:
    the closest point to ``q (V, 3)`` on the input triangles (``mv``, ``mf``,
    unit normals ``mfn``) around vertex ``hint (V,)`` (``vf_ptr``,
    ``vf_idx``: the input's vertex -> face CSR), the first closest in the
    kernel's order; the new hint is the winner's corner nearest that point."""
    from .surface import closest_on_triangles

    hint = np.asarray(hint, np.int64)
    cnt = vf_ptr[hint + 1] - vf_ptr[hint]
    node = np.repeat(np.arange(len(q)), cnt)
    cand = vf_idx[np.repeat(vf_ptr[hint], cnt) + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
    tri_c = mf[cand]
    p = closest_on_triangles(q[node], mv[tri_c[:, 0]], mv[tri_c[:, 1]], mv[tri_c[:, 2]])
    d2 = ((p - q[node]) ** 2).sum(axis=1)
    # the first minimum of each node's run: sort by (node, distance, position)
    order = np.lexsort((np.arange(len(d2)), d2, node))
    first = order[np.r_[0, np.flatnonzero(np.diff(node[order])) + 1]]
    x, best = p[first], cand[first]
    corners = mf[best]
    nv = corners[np.arange(len(q)), ((mv[corners] - x[:, None, :]) ** 2).sum(axis=2).argmin(axis=1)]
    n = mfn[best].copy()
    fx = fixed.astype(bool)
    x[fx], n[fx], nv[fx] = x_prev[fx], n_prev[fx], hint[fx]
    return x, n, np.linalg.norm(x - x_prev, axis=1), nv


#: A step that leaves a triangle's Q (4 sqrt(3) A / sum l^2) below this,
#: and lower than before the step, is undone like a fold (about a 3 degree
#: angle; measured: the rocker arm mesh at K = 1000, seed 1, had a face
#: squeezed to 178 degrees on a crease).
Q_MIN = 0.1

#: The nearest samples are found once more this many steps before the end.
FINAL_REFRESH = 5


def fold_check_reference(x, nrm, f, ref, was, x_prev=None, q_min: float = Q_MIN):
    """NumPy reference of ``fold_check``: ``fold`` and ``against`` ``(T,) bool``;
    ``x_prev``: positions before the step (None: no collapse test)."""
    fn = _face_normals(x, f)
    against = _against(fn, f, nrm)
    fold = ((fn * ref).sum(axis=1) <= 0) | (against & ~was.astype(bool))
    if x_prev is not None:
        q = triangle_quality(x, f)
        fold |= (q < q_min) & (q < triangle_quality(x_prev, f))
    return fold, against


class _DeviceSteps:
    """The adaptation loop kept on the device (point-cloud surfaces): spring
    step, re-projection (``kernels/project.cl``), fold check and undo
    (``kernels/folds.cl``) run as kernels back to back.  Steps run in
    batches between the host's reads (:meth:`step_batched`: two undo rounds
    and a fold flag per check, the last read at the batch's end; an undo
    round and its re-check do nothing where the check before found no fold,
    and re-check only the triangles of stopped nodes), so the device never waits
    for the host within a batch; a batch with a fold left over runs again
    step by step (:meth:`step`: the host reads one byte per face per step,
    undoes until clean and, if a fold survives 8 undo rounds, undoes the
    rest itself).  Bunny points, K = 1,500: the device idle 23 ms of a 49 ms
    loop, against 39 of 65 ms with every step read.  Each step's node moves
    and stops are kept on the device until the end."""

    #: undo rounds run before the first read of the fold flags (a round with
    #: no fold changes nothing; bunny K = 1500: the same result with 0, 1 or
    #: 2, and 1 the fastest by a few ms, one launch pair saved per step)
    blind_rounds = 1

    def __init__(self, dev, spring: SpringKernel, f, ref, fixed, x, nrm, was, iterations: int, mesh=None, slot_faces=None, vf=None):
        """``mesh``: for an input mesh, its vertices ``(M, 3)`` (centred like
        ``x``), faces, oriented unit face normals and vertex -> face CSR
        (``ptr``, ``idx``); then nodes are projected onto it
        (``kernels/project_mesh.cl``) instead of onto quadric fits.
        ``slot_faces``: the faces on each CSR slot's edge ``(slots, 2)``
        (:func:`edge_faces`), for :meth:`update_rest`; ``vf``:
        :func:`vertex_faces` of ``f``, if already at hand."""
        self.dev, self.spring = dev, spring
        self.n, self.t = x.shape[0], f.shape[0]
        self.mesh = mesh is not None
        if self.mesh:
            mv, mf, mfn, ptr, idx = mesh
            self.mesh_bufs = [dev.to_device(SpringKernel._f4(mv)), dev.to_device(np.asarray(mf, np.int32).reshape(-1)),
                              dev.to_device(SpringKernel._f4(mfn)), dev.to_device(np.asarray(ptr, np.int32)),
                              dev.to_device(np.asarray(idx, np.int32))]
            self.hint = dev.empty(4 * self.n)
        self._proj_name = "project_mesh_nodes" if self.mesh else "project_nodes"
        ls_p, ls_f, ls_r = (dev.local_size(k) for k in (self._proj_name, "fold_check", "revert_nodes"))
        self.items_p = -(-self.n // ls_p) * ls_p
        self.items_f = -(-self.t // ls_f) * ls_f
        self.items_r = -(-self.n // ls_r) * ls_r
        self.faces = dev.to_device(f.astype(np.int32))
        self.ref = dev.to_device(SpringKernel._f4(ref))
        self.fixed = dev.to_device(fixed.astype(np.int32))
        self._fixed_host, self._n_fixed = fixed.copy(), nrm[fixed].copy()
        # node -> triangles (CSR) for the undo gather
        order, vf_ptr = vf if vf is not None else vertex_faces(f, self.n)
        self.vf_ptr = dev.to_device(vf_ptr.astype(np.int32))
        self.vf_idx = dev.to_device((order // 3).astype(np.int32))
        self.iterations = int(iterations)
        self.fit = dev.empty(76 * self.n)
        self.xs = dev.empty(16 * self.n)
        self.xb = [dev.empty(16 * self.n), dev.empty(16 * self.n)]
        self.nb = [dev.empty(16 * self.n), dev.empty(16 * self.n)]
        self.wb = [dev.empty(self.t), dev.empty(self.t)]
        self.foldb = dev.empty(self.t)
        self.dispb = dev.empty(4 * self.n * self.iterations)
        self.stopb = dev.empty(self.n * self.iterations)
        dev.write(self.stopb, np.zeros(self.n * self.iterations, np.uint8))
        self.cur = 0
        dev.write(self.xb[0], SpringKernel._f4(x))
        dev.write(self.nb[0], SpringKernel._f4(nrm))
        dev.write(self.wb[0], was.astype(np.uint8))
        self._f4buf = np.empty((self.n, 4), np.float32)
        self._fold = np.empty(self.t, np.uint8)
        # kernels with their arguments set once per buffer parity (a = the
        # accepted positions, b = the new ones); only the step's offset
        # into the displacement log changes, the last argument of those
        # that take it
        self._bound: dict[tuple[str, int], object] = {}
        self._spring_params: tuple | None = None
        self.slots = 0 if slot_faces is None else len(slot_faces)
        if self.slots:
            self.slot_faces = dev.to_device(np.asarray(slot_faces, np.int32))
            ls_s, ls_fs = dev.local_size("rest_lengths"), dev.local_size("face_sides")
            self.items_s = -(-self.slots // ls_s) * ls_s
            self.items_fs = -(-self.t // ls_fs) * ls_fs
            self.sides = dev.empty(4 * self.t)
        # fold flags: one per check of a batched step (its first check and
        # the re-check after each undo round), then one always set (the undo
        # rounds of unbatched steps, whose checks the host reads) and one the
        # unbatched checks write
        self._per_step = self.batch_rounds + 1
        self._scratch = self._per_step * self.iterations
        flags = np.zeros(self._scratch + 2, np.int32)
        flags[self._scratch] = 1
        self.anyb = dev.to_device(flags)
        self._snap: list | None = None
        self._snap_cur = 0

    def _spec(self, which: str, a: int) -> tuple:
        """Kernel file, kernel and arguments of launch ``which`` from parity ``a``."""
        b = 1 - a
        if which == "spring":
            return "springs", "spring_step", self.spring.args(self.xb[a], self.nb[a], self.xs, *self._spring_params)
        if which == "proj" and self.mesh:
            return "project_mesh", "project_mesh_nodes", (self.xs, self.hint, *self.mesh_bufs, self.xb[a], self.nb[a],
                                                          self.fixed, np.int32(self.n), self.xb[b], self.nb[b], self.dispb, np.int32(0))
        if which == "proj":
            return "project", "project_nodes", (self.xs, self.fit, self.xb[a], self.nb[a], self.fixed,
                                                np.int32(self.n), self.xb[b], self.nb[b], self.dispb, np.int32(0))
        if which in ("fold", "recheck"):
            # (the first check: no flag before it; the last argument, its
            # own flag, is set per launch)
            slot_in = np.int32(-1 if which == "fold" else 0)
            return "folds", "fold_check", (self.xb[b], self.xb[a], np.float32(Q_MIN), self.nb[b], self.faces, self.ref, self.wb[a],
                                           np.int32(self.t), self.foldb, self.wb[b], self.anyb, self.stopb, np.int32(0), slot_in, np.int32(self._scratch + 1))
        if which == "undo":
            # (the last three, offset, slot and rounds, are set per launch)
            return "folds", "undo_rounds", (self.vf_ptr, self.vf_idx, self.foldb, self.xb[a], self.nb[a], np.int32(self.n), self.xb[b],
                                            self.nb[b], self.spring.v, self.stopb, self.dispb, np.float32(Q_MIN), self.faces, self.ref,
                                            self.wb[a], np.int32(self.t), self.wb[b], self.anyb, np.int32(0), np.int32(0), np.int32(0))
        if which == "sides":
            return "rest", "face_sides", (self.xb[a], self.faces, np.int32(self.t), self.sides)
        if which == "rest":
            return "rest", "rest_lengths", (self.sides, self.slot_faces, np.int32(self.slots), self.spring.rest)
        return "folds", "revert_nodes", (self.vf_ptr, self.vf_idx, self.foldb, self.xb[a], self.nb[a], np.int32(self.n), self.xb[b],
                                         self.nb[b], self.spring.v, self.stopb, self.dispb, self.anyb, np.int32(self._scratch), np.int32(0))

    def _kernel(self, which: str, a: int):
        got = self._bound.get((which, a))
        if got is None:
            source, name, args = self._spec(which, a)
            got = self._bound[(which, a)] = (self.dev.bound(source, name, *args), source, name)
        return got[0]

    def _release(self, which: str | None = None) -> None:
        """Hand the bound kernels (of launch ``which``; None: all) back to the device."""
        for key in [key for key in self._bound if which is None or key[0] == which]:
            k, source, name = self._bound.pop(key)
            self.dev.release(source, name, k)

    def spring_step(self, c: float, gamma: float, m: float, dt: float) -> None:
        """The spring step from the accepted positions into ``xs``."""
        params = (c, gamma, m, dt)
        if self._spring_params != params:
            self._spring_params = params
            self._release("spring")
        self.dev.launch(self._kernel("spring", self.cur), "spring_step", self.spring.items)

    def _get(self, buf) -> np.ndarray:
        return self.dev.read(buf, self._f4buf)[:, :3].astype(np.float64)

    def positions(self) -> np.ndarray:
        return self._get(self.xb[self.cur])

    def normals(self) -> np.ndarray:
        return self._get(self.nb[self.cur])

    def spring_out(self) -> np.ndarray:
        return self._get(self.xs)

    def set_fits(self, fit: np.ndarray) -> None:
        self.dev.write(self.fit, np.ascontiguousarray(fit, np.float32))

    def set_hints(self, hint: np.ndarray) -> None:
        """Each node's input vertex ``(V,)`` (mesh input), where its search starts."""
        self.dev.write(self.hint, np.ascontiguousarray(hint, np.int32))

    def _check_and_undo(self, a: int, b: int, off: int, read: bool) -> bool:
        dev = self.dev
        fk = self._kernel("fold", a)
        fk.set_arg(fk.num_args - 1, np.int32(self._scratch + 1))
        dev.launch(fk, "fold_check", self.items_f)
        if read and not dev.read(self.foldb, self._fold).any():
            return False
        self._revert(a, self._scratch, off)
        return True

    def _revert(self, a: int, slot: int, off: int) -> None:
        rk = self._kernel("revert", a)
        rk.set_arg(rk.num_args - 2, np.int32(slot))
        rk.set_arg(rk.num_args - 1, np.int32(off))
        self.dev.launch(rk, "revert_nodes", self.items_r)

    #: undo rounds per step in a batch, run without a read (bunny points,
    #: K = 100: with 1 a fold was left after it in 48 of 50 steps, with 2 in
    #: 2; none at K = 400 or 1,500, nor on the rocker arm)
    batch_rounds = 2

    def _state(self, cur: int) -> list:
        return [self.xb[cur], self.nb[cur], self.wb[cur], self.spring.v, self.spring.rest] + ([self.hint] if self.mesh else [])

    def update_rest(self) -> None:
        """Rest lengths (eqs. 11-12) from the accepted positions, on the device
        (``kernels/rest.cl``)."""
        self.dev.launch(self._kernel("sides", self.cur), "face_sides", self.items_fs)
        self.dev.launch(self._kernel("rest", self.cur), "rest_lengths", self.items_s)

    def snapshot(self) -> None:
        """Keep the accepted state on the device for :meth:`restore`."""
        import pyopencl as cl

        live = self._state(self.cur)
        if self._snap is None:
            self._snap = [self.dev.empty(b.size) for b in live]
        for src, dst in zip(live, self._snap):
            cl.enqueue_copy(self.dev.queue, dst, src)
        self._snap_cur = self.cur

    def restore(self, it0: int, it1: int) -> None:
        """Back to the :meth:`snapshot` state, steps ``it0 .. it1 - 1`` forgotten."""
        import pyopencl as cl

        self.cur = self._snap_cur
        for src, dst in zip(self._snap, self._state(self.cur)):
            cl.enqueue_copy(self.dev.queue, dst, src)
        span = (it1 - it0) * self.n
        cl.enqueue_copy(self.dev.queue, self.stopb, np.zeros(span, np.uint8), dst_offset=it0 * self.n)

    def leftover(self, it0: int, it1: int) -> bool:
        """Whether a fold was left after any batched step ``it0 .. it1 - 1``."""
        flags = self.dev.read(self.anyb, np.empty(self._scratch + 2, np.int32))
        return bool(flags[self._per_step * it0 + self.batch_rounds:self._per_step * it1:self._per_step].any())

    def step_batched(self, it: int) -> None:
        """As :meth:`step` on the device, with :attr:`batch_rounds` undo rounds
        and no read: whether a fold is left is logged for :meth:`leftover`."""
        a, b = self.cur, 1 - self.cur
        off = it * self.n
        pk = self._kernel("proj", a)
        pk.set_arg(pk.num_args - 1, np.int32(off))
        self.dev.launch(pk, self._proj_name, self.items_p)
        # the check, an undo round and its re-check (the first check finds a
        # fold in nearly every step: bunny points, K = 101-1,500), then the
        # other rounds in one launch of one work-group, which does nothing
        # where the re-check before found no fold (most steps from K = 400)
        slot = self._per_step * it
        fk = self._kernel("fold", a)
        fk.set_arg(fk.num_args - 1, np.int32(slot))
        self.dev.launch(fk, "fold_check", self.items_f)
        if self.batch_rounds:
            self._revert(a, slot, off)
            rc = self._kernel("recheck", a)
            for j, val in enumerate((off, slot, slot + 1)):
                rc.set_arg(rc.num_args - 3 + j, np.int32(val))
            self.dev.launch(rc, "fold_check", self.items_f)
        if self.batch_rounds > 1:
            uk = self._kernel("undo", a)
            for j, val in enumerate((off, slot + 1, self.batch_rounds - 1)):
                uk.set_arg(uk.num_args - 3 + j, np.int32(val))
            self.dev.launch(uk, "undo_rounds", self.dev.local_size("undo_rounds"))
        self.cur = b

    def step(self, it: int, f, ref, host_projection=None) -> None:
        """After the spring step into ``xs``: re-project (on the device, or by
        ``host_projection(q) -> (points, oriented normals)``), undo folds, accept."""
        import pyopencl as cl

        a, b = self.cur, 1 - self.cur
        off = it * self.n
        if host_projection is None:
            pk = self._kernel("proj", a)
            pk.set_arg(pk.num_args - 1, np.int32(off))
            self.dev.launch(pk, self._proj_name, self.items_p)
        else:
            x_prev, q = self._get(self.xb[a]), self.spring_out()
            xn, nn = host_projection(q)
            xn[self._fixed_host], nn[self._fixed_host] = x_prev[self._fixed_host], self._n_fixed
            self.dev.write(self.xb[b], SpringKernel._f4(xn))
            self.dev.write(self.nb[b], SpringKernel._f4(nn))
            cl.enqueue_copy(self.dev.queue, self.dispb, np.linalg.norm(xn - x_prev, axis=1).astype(np.float32), dst_offset=4 * off)
        # undo rounds without waiting, then check and read until clean
        for _ in range(self.blind_rounds):
            self._check_and_undo(a, b, off, read=False)
        for _ in range(8 - self.blind_rounds):
            if not self._check_and_undo(a, b, off, read=True):
                break
        else:
            # still folding: the host undoes what is left (rare)
            q = self.dev.queue
            x, nrm = self._get(self.xb[a]), self._get(self.nb[a])
            xn, nn = self._get(self.xb[b]), self._get(self.nb[b])
            was = self.dev.read(self.wb[a], np.empty(self.t, np.uint8)).astype(bool)
            xn, nn, was, stop = _undo_folds(x, nrm, xn, nn, f, ref, was)
            self.dev.write(self.xb[b], SpringKernel._f4(xn))
            self.dev.write(self.nb[b], SpringKernel._f4(nn))
            self.dev.write(self.wb[b], was.astype(np.uint8))
            vv = self.spring.velocity()
            vv[stop] = 0.0
            self.spring.set_velocity(vv)
            cl.enqueue_copy(q, self.dispb, np.linalg.norm(xn - x, axis=1).astype(np.float32), dst_offset=4 * off)
            st = np.empty(self.n, np.uint8)
            cl.enqueue_copy(q, st, self.stopb, src_offset=off)
            cl.enqueue_copy(q, self.stopb, (st | stop).astype(np.uint8), dst_offset=off)
        self.cur = b

    def finish(self) -> tuple[np.ndarray, np.ndarray, int]:
        """Positions ``(V, 3)``, largest move per step and the node stops in all."""
        disp = np.empty(self.n * self.iterations, np.float32)
        stop = np.empty(self.n * self.iterations, np.uint8)
        self.dev.read(self.dispb, disp)
        self.dev.read(self.stopb, stop)
        self._release()
        return self.positions(), disp.reshape(self.iterations, self.n).max(axis=1).astype(np.float64), int(stop.sum())


def _corner_angles(p: np.ndarray) -> list[np.ndarray]:
    """Interior angles (degrees) at the three corners of triangles ``p (..., 3, 3)``, each ``(...)``."""
    e = [p[..., (i + 1) % 3, :] - p[..., i, :] for i in range(3)]
    # |u x w| is twice the area at every corner: one cross product, not three
    cr = _cross(e[0], e[2])
    area2 = np.sqrt(np.einsum("...j,...j->...", cr, cr))
    # the corner between e[i] and -e[i - 1]; 0 - x: a zero-length edge gives +0
    return [np.degrees(np.arctan2(area2, 0.0 - np.einsum("...j,...j->...", e[i], e[i - 1]))) for i in range(3)]


def _min_angles(p: np.ndarray) -> np.ndarray:
    """Smallest interior angle (degrees) of triangles ``p (..., 3, 3)``: the
    one opposite the shortest edge, by the law of cosines (one arccos
    instead of three cross products and arctan2s: 0.75 -> 0.24 ms on the
    sliver pass's 27 x 120 candidates, the same to 1e-11 degrees); 0 where
    an edge has no length."""
    e = [p[..., (i + 1) % 3, :] - p[..., i, :] for i in range(3)]
    l0, l1, l2 = (np.einsum("...j,...j->...", x, x) for x in e)
    a = np.minimum(np.minimum(l0, l1), l2)
    total = l0 + l1 + l2
    # the other two squared lengths' product, from the symmetric sums
    bc = np.maximum(l0 * l1 + l1 * l2 + l2 * l0 - a * (total - a), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (total - 2.0 * a) / (2.0 * np.sqrt(bc))
    return np.degrees(np.arccos(np.clip(np.nan_to_num(cos, nan=1.0, posinf=1.0), -1.0, 1.0)))


#: The sliver pass finds a face's smallest angle exactly (arctan2) where
#: the law of cosines puts it less than this over the target (degrees)
SLIVER_EXACT_MARGIN = 0.01

#: Candidate moves of the sliver pass: fractions of the step to the
#: neighbours' mean, and rings of tangent directions (fractions of the
#: node's mean edge length).
SLIVER_MEAN_STEPS = (1.0, 0.5, 0.25)
SLIVER_RADII = (0.1, 0.2, 0.35)
SLIVER_DIRECTIONS = 8
#: Where slivers are left, their nodes (border ones too) may go these
#: fractions of the way back to where the springs found them
#: (:func:`_relax_slivers` with ``home``; bun000, K = 400, seed 4: a border
#: node the springs took 1.6 mm along the border left a face of 3.8
#: degrees, 12.5 in the fan mesh).
SLIVER_HOME_STEPS = (1.0, 0.5)


# the ring's directions' cosines and sines, (SLIVER_DIRECTIONS, 2)
_RING = np.array([[np.cos(t), np.sin(t)] for t in np.linspace(0.0, 2.0 * np.pi, SLIVER_DIRECTIONS, endpoint=False)])


def _candidate_moves(x: np.ndarray, nrm: np.ndarray, ids: np.ndarray, indptr: np.ndarray, nbr: np.ndarray, h: np.ndarray, project) -> tuple[np.ndarray, np.ndarray]:
    """The local passes' candidate places for nodes ``ids`` ``(N,)``:
    fractions (:data:`SLIVER_MEAN_STEPS`) of the tangent step to their
    neighbours' mean and rings (:data:`SLIVER_RADII` of each node's mean
    edge ``h (N,)``, :data:`SLIVER_DIRECTIONS` directions) in the tangent
    plane of ``nrm (V, 3)``, projected by ``project`` -> positions and
    normals ``(C, N, 3)``, the normals on the side of the node's."""
    nn = nrm[ids]
    t1 = _cross(nn, np.where(np.abs(nn[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = _cross(nn, t1)
    step = _tangent_step(x, nrm, ids, indptr, nbr)
    cos, sin = _RING[:, 0, None, None], _RING[:, 1, None, None]
    ring = (np.asarray(SLIVER_RADII)[:, None, None, None] * h[None, None, :, None]) * (cos * t1[None] + sin * t2[None])[None]
    q = x[ids][None] + np.concatenate([np.asarray(SLIVER_MEAN_STEPS)[:, None, None] * step[None], ring.reshape(-1, *step.shape)])
    pq, nq = project(q.reshape(-1, 3))
    pq, nq = pq.reshape(q.shape), nq.reshape(q.shape)
    nq *= np.where((nq * nn[None]).sum(axis=2) < 0, -1.0, 1.0)[..., None]
    return pq, nq


def _home_moves(x: np.ndarray, nrm: np.ndarray, ids: np.ndarray, home: np.ndarray, project) -> tuple[np.ndarray, np.ndarray]:
    """The sliver pass's moves back home: nodes ``ids`` ``(N,)`` the
    fractions :data:`SLIVER_HOME_STEPS` of the way to ``home (V, 3)``,
    projected -> positions and normals ``(C, N, 3)`` as
    :func:`_candidate_moves`."""
    q = np.stack([x[ids] + t * (home[ids] - x[ids]) for t in SLIVER_HOME_STEPS])
    pq, nq = project(q.reshape(-1, 3))
    pq, nq = pq.reshape(q.shape), nq.reshape(q.shape)
    nq *= np.where((nq * nrm[ids][None]).sum(axis=2) < 0, -1.0, 1.0)[..., None]
    return pq, nq


def _border_neighbours(border_edges: np.ndarray, n: int) -> np.ndarray:
    """Each node's two neighbours along the border ``(n, 2)`` (-1: fewer)."""
    out = np.full((n, 2), -1, np.int64)
    if border_edges.size == 0:
        return out
    a = np.r_[border_edges[:, 0], border_edges[:, 1]]
    b = np.r_[border_edges[:, 1], border_edges[:, 0]]
    order = np.argsort(a, kind="stable")
    a, b = a[order], b[order]
    first = np.r_[True, a[1:] != a[:-1]]
    out[a[first], 0] = b[first]
    second = np.r_[False, ~first[1:]]
    out[a[second], 1] = b[second]
    return out


def _data_border_nodes(x: np.ndarray, movable: np.ndarray, surface, centre: np.ndarray, tol: float) -> np.ndarray:
    """``(V,) bool``: the ``movable`` border nodes that lie on the data's
    own border (within ``tol`` of :meth:`Surface.border_project`; the band
    vertices of :func:`triangulation.border_band`), not half a patch in."""
    out = np.zeros(len(x), bool)
    idx = np.flatnonzero(movable)
    if idx.size == 0 or not hasattr(surface, "border_project"):
        return out
    try:
        p = surface.border_project(x[idx] + centre) - centre
    except NotImplementedError:
        return out
    out[idx] = np.linalg.norm(p - x[idx], axis=1) <= tol
    return out


def _snap_to_border(x: np.ndarray, nrm: np.ndarray, f: np.ndarray, ref: np.ndarray, nodes: np.ndarray, surface, centre: np.ndarray, project,
                    rounds: int = 4) -> tuple[np.ndarray, np.ndarray, int]:
    """Border ``nodes`` back onto the data's border line after sliding along
    their neighbours' chord (on a convex border that takes them out past
    the data by a few per cent of an edge; a disk at K = 200: 0.6 % of its
    radius), then onto the surface (``project``), each where no face of it
    turns against ``ref``.  Returns the positions, their normals and the
    number of nodes moved."""
    idx = np.flatnonzero(nodes)
    if idx.size == 0:
        return x, nrm, 0
    p = surface.border_project(x[idx] + centre) - centre
    ok = ~np.isnan(p).any(axis=1)
    idx, p = idx[ok], p[ok]
    if idx.size == 0:
        return x, nrm, 0
    p, pn = project(p)
    move = np.ones(idx.size, bool)
    # only the faces round the nodes can stop them
    near = np.zeros(len(x), bool)
    near[idx] = True
    fs = np.flatnonzero(near[f].any(axis=1))
    for _ in range(rounds):
        xn = x.copy()
        xn[idx[move]] = p[move]
        turned = (_face_normals(xn, f[fs]) * ref[fs]).sum(axis=1) <= 0
        bad = np.zeros(len(x), bool)
        bad[f[fs[turned]].reshape(-1)] = True
        if not (bad[idx] & move).any():
            nn = nrm.copy()
            sign = np.where((pn[move] * nrm[idx[move]]).sum(axis=1) < 0, -1.0, 1.0)[:, None]
            nn[idx[move]] = pn[move] * sign
            return xn, nn, int(move.sum())
        move &= ~bad[idx]
    return x, nrm, 0


def sliver_scores_reference(pq: np.ndarray, nq: np.ndarray, corners: np.ndarray, corner_normals: np.ndarray, ref: np.ndarray,
                            moving: np.ndarray, free: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The sliver pass's score of each candidate move ``(C, N)``: candidates
    ``pq``, their normals ``nq`` ``(C, N, 3)`` for N nodes, whose triangles
    come as (node, triangle) pairs grouped by node (node j's from
    ``start[j]``), each with its corners ``(P, 3, 3)``, their oriented
    normals ``(P, 3, 3)``, its reference normal ``ref (P, 3)``, the node's
    corner ``moving (P,)`` and ``free (P,) bool`` where the reference
    holds.  A node's score is the smallest angle (degrees) of its
    triangles with the corner moved, -1 where one turns against its
    reference (if free) or against its corners' summed normals.
    ``kernels/slivers.cl`` computes the same."""
    rows = np.arange(moving.size)
    owner = np.repeat(np.arange(len(start)), np.diff(np.r_[start, moving.size]))
    tri = np.broadcast_to(corners, (len(pq),) + corners.shape).copy()
    tri[:, rows, moving] = pq[:, owner]
    nsum = np.broadcast_to(corner_normals, tri.shape).copy()
    nsum[:, rows, moving] = nq[:, owner]
    u, w = tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :]
    fn = _cross(u, w)
    score = _min_angles(tri)
    score[(((fn * ref[None]).sum(axis=2) <= 0) & free) | ((fn * nsum.sum(axis=2)).sum(axis=2) <= 0)] = -1.0
    return np.minimum.reduceat(score, start, axis=1)


class SliverScores:
    """:func:`sliver_scores_reference` on a device with float64
    (``kernels/slivers.cl``): three writes that do not wait, a launch and a
    read a round, in place of some 40 NumPy calls (bunny points, K = 1,500:
    13 rounds a call).  :meth:`release` hands the bound kernel back."""

    def __init__(self, dev: "_device.Device"):
        self.dev = dev
        self._cap = (0, 0, 0)
        self._kernel = None

    def release(self) -> None:
        if self._kernel is not None:
            self.dev.release("slivers", "sliver_scores", self._kernel)
            self._kernel, self._cap = None, (0, 0, 0)

    def __call__(self, pq, nq, corners, corner_normals, ref, moving, free, start) -> np.ndarray:
        dev = self.dev
        c, n = pq.shape[:2]
        p = moving.size
        cand = np.concatenate([pq, nq], axis=2)
        tri = np.concatenate([corners.reshape(p, 9), corner_normals.reshape(p, 9), ref], axis=1)
        ints = np.concatenate([moving, free, start, [p]]).astype(np.int32)
        need = (c * n, p, ints.size)
        if any(a > b for a, b in zip(need, self._cap)):
            cap = tuple(max(2 * b, a, 64) for a, b in zip(need, self._cap))
            self.release()
            self._cap = cap
            self._cb, self._tb, self._ib, self._sb = (dev.empty(8 * 6 * self._cap[0]), dev.empty(8 * 21 * self._cap[1]), dev.empty(4 * self._cap[2]),
                                                      dev.empty(8 * self._cap[0]))
            self._kernel = dev.bound("slivers", "sliver_scores", self._cb, self._tb, self._ib, np.int32(0), np.int32(0), np.int32(0), self._sb)
        k = self._kernel
        # (writes that do not wait: the arrays live until the read, which waits for them)
        for buf, a in ((self._cb, cand), (self._tb, tri), (self._ib, ints)):
            dev.write(buf, a, wait=False)
        for i, v in ((3, p), (4, n), (5, c)):
            k.set_arg(i, np.int32(v))
        ls = dev.local_size("sliver_scores")
        dev.launch(k, "sliver_scores", -(-(c * n) // ls) * ls)
        return dev.read(self._sb, np.empty((c, n)))


def _relax_slivers(x, f, onrm, ref, indptr, nbr, on_border, project, target: float, stuck=None, rounds: int = 20, slide=None, scorer=None,
                   vf=None, home=None):
    """Nodes of triangles with an angle below ``target`` degrees (left by the
    springs: a node stopped by the fold guard, two junctions close together
    on a sharp bend) each try a few moves in their tangent plane (towards
    their neighbours' mean, and small steps in 8 directions), projected
    back onto the surface, and take the one that makes the smallest angle
    around them largest; a move is made only where that angle grows and no
    triangle turns over, and per round only by nodes no two of which share
    a triangle.  Faces ``stuck`` ``(T,) bool`` against the surface (the
    unfolding could not turn them) count as the worst slivers, so a move
    that turns them is taken.  Only the triangles around such nodes are evaluated.
    ``slide``: border nodes ``(V,) bool`` that may move along the border
    too, and the function that puts their candidates back onto it
    (positions ``(V, 3)``, node ids ``(m,)``, candidates ``(C, m, 3)`` ->
    ``(C, m, 3)``, NaN where none): where the border band meets the old
    border the springs leave thin faces (bunny points, K = 800, seed 4:
    17.8 degrees without).  ``scorer``: the candidates' scores on a device
    (:class:`SliverScores`; None: :func:`sliver_scores_reference`).
    ``vf``: :func:`vertex_faces` of ``f``, if already at hand.  ``home``
    ``(V, 3)``: where slivers are left after those rounds, their nodes
    (border ones too) try going back towards these places, where the
    springs found them (:data:`SLIVER_HOME_STEPS`), by the same rule.
    Returns positions, the number of nodes moved and of faces turned over."""
    x, onrm = x.copy(), onrm.copy()
    n = len(x)
    moved_any = np.zeros(n, bool)
    # faces still against the surface (the unfolding could not turn them)
    # count as the worst slivers; the orientation reference holds for the others
    fn = _face_normals(x, f)
    folded0 = _against(fn, f, onrm) & (stuck if stuck is not None else True)
    if folded0.any():
        # only a face turned against most of its neighbours: on a thin
        # plate's rim the node normals can point to both sides, and turning
        # a face that agrees with its neighbours to them would fold it
        _, _, fa, fb, _ = face_adjacency(f)
        opp = (fn[fa] * fn[fb]).sum(axis=1) < 0
        folded0 &= np.bincount(np.r_[fa[opp], fb[opp]], minlength=len(f)) >= 2
    # each face's smallest angle, exact (arctan2) where it is near the
    # target or under it: only the faces under it are ever compared by
    # value (a node's worst face is one of them), so the law of cosines'
    # value, within 1e-5 degrees, serves the others (bunny points, K =
    # 1,500: 2.9 -> 0.6 ms)
    ang = _min_angles(np.take(x, f, axis=0))
    near = np.flatnonzero(~(ang >= target + SLIVER_EXACT_MARGIN))
    ang[near] = triangle_angles(x, f[near]).min(axis=1)
    ang[folded0] = -1.0
    order, vf_ptr = vf if vf is not None else vertex_faces(f, n)
    deg = np.diff(indptr)
    own = np.repeat(np.arange(n), deg)
    de = np.take(x, nbr, axis=0) - np.take(x, own, axis=0)
    mean_edge = np.bincount(own, weights=np.sqrt(np.einsum("ij,ij->i", de, de)), minlength=n) / np.maximum(deg, 1)
    # first the moves around each node; then, where slivers are left, the
    # moves back towards ``home``
    for back in (False, True)[: 2 if home is not None else 1]:
        for _ in range(rounds):
            bad = ang < target
            if not bad.any():
                break
            move = np.zeros(n, bool)
            move[f[bad].reshape(-1)] = True
            if back:
                move &= (home != x).any(axis=1)
            else:
                move &= ~on_border | (slide[0] if slide is not None else False)
            ids = np.flatnonzero(move)
            if ids.size == 0:
                break
            # (node, triangle around it) pairs, grouped by node
            cnt = vf_ptr[ids + 1] - vf_ptr[ids]
            start = np.r_[0, np.cumsum(cnt)[:-1]]
            slot = np.repeat(vf_ptr[ids] - start, cnt) + np.arange(cnt.sum())
            owner = np.repeat(np.arange(ids.size), cnt)
            pf, pc = order[slot] // 3, order[slot] % 3
            w0 = np.minimum.reduceat(ang[pf], start)
            if back:
                pq, nq = _home_moves(x, onrm, ids, home, project)
            else:
                pq, nq = _candidate_moves(x, onrm, ids, indptr, nbr, mean_edge[ids], project)
            lost = np.zeros(pq.shape[:2], bool)
            if slide is not None and not back and on_border[ids].any():
                # a border node's candidates go back onto the data's border
                sb = np.flatnonzero(on_border[ids])
                qb = slide[1](x, ids[sb], pq[:, sb]).reshape(-1, 3)
                lost[:, sb] = np.isnan(qb).any(axis=1).reshape(len(pq), -1)
                pb, nb_ = project(np.where(np.isnan(qb), 0.0, qb))
                nb_ *= np.where((nb_ * np.repeat(onrm[ids[sb]][None], len(pq), axis=0).reshape(-1, 3)).sum(axis=1) < 0, -1.0, 1.0)[:, None]
                pq[:, sb], nq[:, sb] = pb.reshape(len(pq), -1, 3), nb_.reshape(len(pq), -1, 3)
            score = (scorer or sliver_scores_reference)(pq, nq, x[f[pf]], onrm[f[pf]], ref[pf], pc, ~folded0[pf], start)
            score[lost] = -1.0
            best = score.argmax(axis=0)
            keep = score[best, np.arange(ids.size)] > w0
            p, nn = pq[best, np.arange(ids.size)], nq[best, np.arange(ids.size)]
            # an independent set of the improving nodes moves (no triangle has
            # two of them, so each one's score is exact): the lowest angle first
            prio = np.where(keep, 360.0 - w0 + 1e-9 * np.arange(ids.size), -1.0)
            pn = np.full(n, -1.0)
            pn[ids] = prio
            nb_max = np.full(ids.size, -1.0)
            cnt_n = deg[ids]
            slot_n = np.repeat(indptr[ids] - np.r_[0, np.cumsum(cnt_n)[:-1]], cnt_n) + np.arange(cnt_n.sum())
            np.maximum.at(nb_max, np.repeat(np.arange(ids.size), cnt_n), pn[nbr[slot_n]])
            keep &= prio > nb_max
            if not keep.any():
                break
            sel = ids[keep]
            x[sel], onrm[sel] = p[keep], nn[keep]
            loc = np.unique(pf[keep[owner]])
            ang[loc] = np.where(_against(_face_normals(x, f[loc]), f[loc], onrm), -1.0, triangle_angles(x, f[loc]).min(axis=1))
            moved_any[sel] = True
    # turned against their reference (for stuck faces: the fan mesh's normal)
    t0 = np.flatnonzero(folded0)
    turned = int(((_face_normals(x, f[t0]) * ref[t0]).sum(axis=1) <= 0).sum())
    return x, int(moved_any.sum()), turned


#: A face stands steeply on the data where the cosine of its normal with the
#: data's oriented normal is under this at three of its four probes (its
#: centroid and corners): nearly edge-on, or turned over.  Measured on 17
#: random K and seeds (of 1,112) that kept a face against the input mesh's
#: normals after adaptation: the pass clears 9; on the data files at K =
#: 100-800 (seed 0) it moves 0-8 nodes a mesh, on thin rims and creases.
STEEP_COS = 0.1


def _data_normals(surface, x: np.ndarray, f: np.ndarray, indptr: np.ndarray, nbr: np.ndarray, centre: np.ndarray,
                  mesh_side: float | None, nrm: np.ndarray):
    """The data's unit normals on the mesh's side: ``normal_at(q (Q, 3)) ->
    (Q, 3)`` at centred points, the same at the nodes ``x`` ``(V, 3)``, the
    nodes' nearest samples ``(V,)`` and their mesh normals over two rings
    ``(V, 3)`` (both None on a mesh).  An input mesh's
    normal is the closest point's (at the nodes the adaptation's own,
    ``nrm``, which its projection found there); a point cloud's is the oriented normal
    (:func:`normals.orient_normals`) of the nearest sample, each region
    turned by its nodes' vote (as in :func:`_data_side`), zero where a
    region has no clear vote.  None where the surface has neither."""
    if getattr(surface, "is_mesh", False) and mesh_side is not None:
        def at_mesh(q: np.ndarray) -> np.ndarray:
            return surface.project_with_normals(q + centre)[1] * mesh_side

        return at_mesh, nrm.copy(), None, None
    if not hasattr(surface, "oriented_normals") or not hasattr(surface, "nearest"):
        return None
    on, region = surface.oriented_normals()
    vn = _ring_normals(_face_normals(x, f), f, indptr, nbr)
    h = surface.nearest(x + centre)
    sign = _region_signs(vn, np.take(on, h, axis=0), np.take(region, h), int(region.max()) + 1)

    def at_samples(hh: np.ndarray) -> np.ndarray:
        return np.take(on, hh, axis=0) * np.take(sign, np.take(region, hh))[:, None]

    return (lambda q: at_samples(surface.nearest(q + centre))), at_samples(h), h, vn


def _cosines(fn: np.ndarray, dn: np.ndarray) -> np.ndarray:
    """Cosines of unit normals ``fn`` with data normals ``dn`` (``(..., 3)``
    each); 1 where the data's normal is unknown (zero)."""
    return np.where(np.einsum("...j,...j->...", dn, dn) > 0, np.einsum("...j,...j->...", fn, dn), 1.0)


def _unit_normals(tri: np.ndarray) -> np.ndarray:
    """Unit normals ``(..., 3)`` of triangles ``tri (..., 3, 3)``."""
    fn = _cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :])
    return fn / np.maximum(np.sqrt((fn * fn).sum(axis=-1, keepdims=True)), 1e-300)


def _steepness(tri: np.ndarray, corner_normals: np.ndarray, centroid_normals: np.ndarray) -> np.ndarray:
    """Triangles ``tri (..., 3, 3)`` -> ``(...)``: the second largest of the
    cosines between the unit face normal and the data's normals at the
    centroid ``(..., 3)`` and at the three corners ``(..., 3, 3)``
    (:func:`_cosines`), so that a value under a bound puts three of the
    four under it."""
    fn = _unit_normals(tri)
    cos = [_cosines(fn, centroid_normals)] + [_cosines(fn, corner_normals[..., j, :]) for j in range(3)]
    return np.sort(np.stack(cos), axis=0)[2]


def _steep_below(tri: np.ndarray, corner_normals: np.ndarray, normal_at, steep_cos: float) -> np.ndarray:
    """``(...) bool``: :func:`_steepness` of triangles ``tri (..., 3, 3)``
    under ``steep_cos``, the corners' data normals given ``(..., 3, 3)``.
    The centroid's normal (``normal_at``, a search) is looked up only where
    two corners are under it: elsewhere the second largest of the four
    cosines is not (bunny points, K = 101: the steep pass 64 -> 38 ms)."""
    fn = _unit_normals(tri)
    corner = np.stack([_cosines(fn, corner_normals[..., j, :]) for j in range(3)])
    out = np.zeros(tri.shape[:-2], bool)
    cand = (corner < steep_cos).sum(axis=0) >= 2
    if cand.any():
        cen = _cosines(fn[cand], normal_at(tri[cand].mean(axis=1)))
        out[cand] = np.sort(np.vstack([corner[:, cand], cen[None]]), axis=0)[2] < steep_cos
    return out


def _mesh_steepness(x: np.ndarray, f: np.ndarray, node_normals: np.ndarray, normal_at, steep_cos: float) -> np.ndarray:
    """:func:`_steepness` of faces ``f`` ``(T,)``, the corners' normals given
    (``node_normals (V, 3)``); the centroid is looked up only where two
    corners are under ``steep_cos`` (elsewhere the value is 1)."""
    tri = np.take(x, f, axis=0)
    fn = _unit_normals(tri)
    corner = np.stack([_cosines(fn, np.take(node_normals, f[:, j], axis=0)) for j in range(3)])
    out = np.ones(len(f))
    cand = np.flatnonzero((corner < steep_cos).sum(axis=0) >= 2)
    if cand.size:
        cen = _cosines(fn[cand], normal_at(tri[cand].mean(axis=1)))
        out[cand] = np.sort(np.vstack([corner[:, cand], cen[None]]), axis=0)[2]
    return out


def _angle_counts(tri: np.ndarray, lo: float = 45.0, hi: float = 75.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangles ``tri (..., 3, 3)`` -> smallest angle (degrees) and the
    number of angles in [lo, hi], each ``(...)``."""
    a, b, c = _corner_angles(tri)
    good = sum(((x >= lo) & (x <= hi)).astype(np.int64) for x in (a, b, c))
    return np.minimum(np.minimum(a, b), c), good


def _against_corners(nf: np.ndarray, fn: np.ndarray) -> np.ndarray:
    """Faces turned over against the data: normals ``fn (..., 3)`` against
    the data's normal at each corner (``nf (..., 3, 3)``), or at two and
    their mean where no two of them stand over 120 degrees apart."""
    dots = np.einsum("...kj,...j->...k", nf, fn)
    apart = np.minimum.reduce([np.einsum("...j,...j->...", nf[..., a, :], nf[..., b, :]) for a, b in ((0, 1), (1, 2), (0, 2))])
    below = dots <= 0
    return below.all(axis=-1) | ((below.sum(axis=-1) >= 2) & (dots.sum(axis=-1) <= 0) & (apart > -0.5))


def _flatten_steep(x, f, nrm, ref, indptr, nbr, on_border, project, normal_at, node_normals, steep_cos: float, min_angle: float,
                   exact_normals: bool = False, rounds: int = 10):
    """Nodes of faces standing steeply on the data (:func:`_steepness`
    under ``steep_cos``: edge-on across a rim or a crease, or turned over
    where the nodes' own normals, carried along the mesh, no longer tell)
    each try the sliver pass's moves in their tangent plane, projected onto
    the surface; a move is taken where it leaves fewer such faces around the
    node, turns no other face over (against its orientation reference
    ``ref (T, 3)``, the adaptation's, or its normal before the pass), and keeps the smallest
    angle around it at least ``min_angle`` (or where it was); of those the
    one with most angles in [45, 75] degrees.  Per round an independent
    set of nodes moves.  ``normal_at``, ``node_normals``: the data's normals
    (:func:`_data_normals`); ``exact_normals``: ``project``'s normals are
    the data's (an input mesh).  Returns positions, their normals (``nrm``
    updated, on the same side), the nodes moved ``(V,) bool`` and the
    number of such faces turned over (unfolded)."""
    x_in = x
    x, nrm, node_normals = x.copy(), nrm.copy(), node_normals.copy()
    n = len(x)
    moved = np.zeros(n, bool)
    # the faces standing steeply (only whether they do is ever asked)
    steep = _mesh_steepness(x, f, node_normals, normal_at, steep_cos) < steep_cos
    flagged0 = steep.copy()
    if not flagged0.any():
        return x, nrm, moved, 0
    # everything below is local to the few nodes of such faces: the faces'
    # normals before the pass and whether they stand against the data are
    # found for the faces a round looks at (a face with a node moved was
    # looked at in that round), not for the whole mesh
    start_n = np.zeros((len(f), 3))
    against_now = np.zeros(len(f), bool)
    seen = np.zeros(len(f), bool)
    deg = np.diff(indptr)
    for _ in range(rounds):
        move = np.zeros(n, bool)
        move[f[steep].reshape(-1)] = True
        move &= ~on_border
        ids = np.flatnonzero(move)
        if ids.size == 0:
            break
        # (node, triangle around it) pairs, grouped by node
        pf, pc = np.nonzero(move[f])
        o = np.argsort(f[pf, pc], kind="stable")
        pf, pc = pf[o], pc[o]
        new = np.unique(pf[~seen[pf]])
        if new.size:
            start_n[new] = _face_normals(x_in, f[new])
            against_now[new] = _against_corners(np.take(node_normals, f[new], axis=0), start_n[new])
            seen[new] = True
        cnt = np.bincount(f[pf, pc], minlength=n)[ids]
        start = np.r_[0, np.cumsum(cnt)[:-1]]
        owner = np.repeat(np.arange(ids.size), cnt)
        cur = np.take(x, f[pf], axis=0)
        n_bad0 = np.add.reduceat(steep[pf].astype(np.int64), start)
        a0 = np.minimum.reduceat(_angle_counts(cur)[0], start)
        cnt_n = deg[ids]
        slot_n = np.repeat(indptr[ids] - np.r_[0, np.cumsum(cnt_n)[:-1]], cnt_n) + np.arange(cnt_n.sum())
        own_n = np.repeat(np.arange(ids.size), cnt_n)
        h = np.bincount(own_n, weights=np.linalg.norm(x[nbr[slot_n]] - x[ids][own_n], axis=1), minlength=ids.size) / np.maximum(cnt_n, 1)
        pq, nq = _candidate_moves(x, nrm, ids, indptr, nbr, h, project)
        rows = np.arange(pf.size)
        tri = np.broadcast_to(cur, (len(pq),) + cur.shape).copy()
        tri[:, rows, pc] = pq[:, owner]
        # the data's normals at the moved corners (on an input mesh the
        # projection's own)
        dq = nq if exact_normals else normal_at(pq.reshape(-1, 3)).reshape(pq.shape)
        corner_n = np.broadcast_to(np.take(node_normals, f[pf], axis=0), tri.shape).copy()
        corner_n[:, rows, pc] = dq[:, owner]
        st_bad = _steep_below(tri, corner_n, normal_at, steep_cos)
        fn = _cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :])
        turned = ((np.minimum((fn * ref[pf][None]).sum(axis=2), (fn * start_n[pf][None]).sum(axis=2)) <= 0)) & ~flagged0[pf][None]
        # nor may a move turn a face against the data that was not (the
        # fandisk mesh at K = 91, seed 24271: a steep face at a crease, laid
        # over by its corner's move, the only one left against)
        # (where the data's normal is known at every corner)
        turned |= _against_corners(corner_n, fn) & ~against_now[pf][None] & (np.abs(corner_n).sum(axis=-1) > 0).all(axis=-1)
        sm, good = _angle_counts(tri)
        n_bad = np.add.reduceat(st_bad.astype(np.int64), start, axis=1)  # (C, N)
        ok = (n_bad < n_bad0[None]) & (np.minimum.reduceat(sm, start, axis=1) >= np.minimum(a0, min_angle)[None])
        ok &= ~np.logical_or.reduceat(turned, start, axis=1)
        score = np.where(ok, -n_bad + 0.5 * np.add.reduceat(good.astype(np.float64), start, axis=1) / (3 * cnt[None]), -np.inf)
        best = score.argmax(axis=0)
        keep = ok[best, np.arange(ids.size)]
        # an independent set moves (no triangle has two of them): the nodes
        # with most steep faces first
        prio = np.where(keep, n_bad0 + 1e-9 * np.arange(ids.size), -1.0)
        pn = np.full(n, -1.0)
        pn[ids] = prio
        nb_max = np.full(ids.size, -1.0)
        np.maximum.at(nb_max, own_n, pn[nbr[slot_n]])
        keep &= prio > nb_max
        if not keep.any():
            break
        sel, k = ids[keep], np.flatnonzero(keep)
        x[sel], nrm[sel], node_normals[sel] = pq[best[k], k], nq[best[k], k], dq[best[k], k]
        loc = np.unique(pf[keep[owner]])
        tl = np.take(x, f[loc], axis=0)
        steep[loc] = _steep_below(tl, np.take(node_normals, f[loc], axis=0), normal_at, steep_cos)
        against_now[loc] = _against_corners(np.take(node_normals, f[loc], axis=0), _unit_normals(tl))
        moved[sel] = True
    t0 = np.flatnonzero(flagged0)
    turned = int(((_face_normals(x, f[t0]) * ref[t0]).sum(axis=1) <= 0).sum()) if moved.any() else 0
    return x, nrm, moved, turned


#: Neighbouring faces whose normals stand more than this far apart (cosine)
#: are creased onto each other: a fold the per-face checks do not see (each
#: face turned less than 90 degrees from its start). bun000, K = 200, seed
#: 0: two such pairs after 30-50 steps, none in the fan mesh.
CREASE_COS = -0.5
#: ... where the surface is smooth there: the nodes' normals of the two
#: faces at most this far apart (cosine).  At a sharp edge or across a thin
#: part they stand opposed and a crease is the shape (measured: the rocker
#: arm points at K = 50, 11 creases, node normals -0.89 to -1.00; bun000's
#: two at K = 200, -0.01 and 0.29; the bunny points at K = 800, one of two,
#: 0.84).
CREASE_SMOOTH_COS = -0.5
#: Rounds of :func:`_uncrease` at most.
CREASE_ROUNDS = 8


def _creased(x: np.ndarray, f: np.ndarray, fa: np.ndarray, fb: np.ndarray, nrm: np.ndarray | None = None) -> np.ndarray:
    """``(P,) bool``: face pairs ``fa``, ``fb`` (:func:`topology.face_adjacency`)
    creased onto each other (:data:`CREASE_COS`) at positions ``x (V, 3)``;
    with the nodes' unit normals ``nrm (V, 3)``, only where those of the two
    faces' nodes agree (:data:`CREASE_SMOOTH_COS`)."""
    fn = _face_normals(x, f)
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    out = (fn[fa] * fn[fb]).sum(axis=1) < CREASE_COS
    if nrm is not None and out.any():
        i = np.flatnonzero(out)
        q = nrm[np.c_[f[fa[i]], f[fb[i]]]]  # (p, 6, 3)
        out[i] = np.einsum("pij,pkj->pik", q, q).min(axis=(1, 2)) >= CREASE_SMOOTH_COS
    return out


def _uncrease(x, nrm, f, ref, indptr, nbr, on_border, project, fan_x) -> tuple[np.ndarray, np.ndarray, int]:
    """Creases the adaptation made on a smooth stretch of surface
    (:func:`_creased`, none in the fan mesh ``fan_x``) smoothed out: the
    inner nodes of the creased faces go to the mean of their neighbours in
    their tangent planes and back onto the surface, a ring wider each round
    it is not enough, at most :data:`CREASE_ROUNDS` rounds.  A round is not
    kept that turns a face against its reference ``ref (T, 3)`` or makes a
    sliver: a smallest angle round the nodes moved below both the one before
    and the sliver pass's 20 degrees (the bunny points, K = 800, seed 0:
    2.1 degrees, before this guard).  Returns positions, normals and the
    nodes moved."""
    _, _, fa, fb, _ = face_adjacency(f)
    fan = _creased(fan_x, f, fa, fb)
    bad = _creased(x, f, fa, fb, nrm) & ~fan
    if not bad.any():
        return x, nrm, 0
    moved = np.zeros(len(x), bool)
    nodes = np.zeros(len(x), bool)
    nodes[f[np.r_[fa[bad], fb[bad]]].reshape(-1)] = True

    def ring(ids: np.ndarray) -> np.ndarray:
        return nbr[np.concatenate([np.arange(indptr[i], indptr[i + 1]) for i in ids])]

    for _ in range(CREASE_ROUNDS):
        ids = np.flatnonzero(nodes & ~on_border)
        if ids.size == 0:
            break
        xn, nn = x.copy(), nrm.copy()
        for _ in range(3):
            xn[ids] += _tangent_step(xn, nn, ids, indptr, nbr)
            p, n = project(xn[ids])
            n *= np.where((n * nn[ids]).sum(axis=1) < 0, -1.0, 1.0)[:, None]
            xn[ids], nn[ids] = p, n
        near = np.flatnonzero(np.isin(f, ids).any(axis=1))
        worse = _min_angles(xn[f[near]]).min() < min(_min_angles(x[f[near]]).min(), 20.0)
        if worse or ((_face_normals(xn, f) * ref).sum(axis=1) <= 0).sum() > ((_face_normals(x, f) * ref).sum(axis=1) <= 0).sum():
            # a wider ring next time, from where it was
            nodes[ring(ids)] = True
            continue
        x, nrm = xn, nn
        moved[ids] = True
        bad = _creased(x, f, fa, fb, nrm) & ~fan
        if not bad.any():
            break
        nodes[ring(ids)] = True
        nodes[f[np.r_[fa[bad], fb[bad]]].reshape(-1)] = True
    return x, nrm, int(moved.sum())


def adapt(
    vertices: np.ndarray,
    faces: np.ndarray,
    surface,
    *,
    iterations: int = 50,
    m: float = 0.01,
    gamma: float = 0.2,
    c: float = 1.0,
    dt: float = 0.05,
    device: "_device.Device | str | None" = None,
    use_kernel: bool = True,
    refresh_every: int = 25,
    sliver_deg: float = 20.0,
    rest_every: int = 10,
    side_repair: bool = False,
    steep_cos: float | None = STEEP_COS,
) -> AdaptResult:
    """Adapt a triangle mesh (vertices ``(V, 3)``, faces ``(T, 3)``) on
    ``surface`` (a :mod:`surface` object: ``project_with_normals``) for
    ``iterations`` steps; ``use_kernel=False`` runs the NumPy reference.
    ``rest_every``: rest lengths are recomputed (eqs. 11-12) from the
    current mesh every so many steps; 0 keeps the initial ones.
    ``refresh_every``: each node's nearest input sample (whose fit it is
    projected onto) and the border's directions are found again every so
    many steps.  ``side_repair``: first put nodes on the side of a thin
    part their faces face (:func:`_side_repair`; point clouds only).
    ``steep_cos``: the last pass moves the nodes of faces standing steeply
    on the data (:func:`_flatten_steep`; None turns it off)."""
    for name, val in (("m", m), ("gamma", gamma), ("c", c), ("dt", dt)):
        if not np.isfinite(val) or val < 0 or (name in ("m", "dt") and val == 0):
            raise ValueError(f"{name} must be a positive number, got {val}")
    for name, val, low in (("iterations", iterations, 0), ("rest_every", rest_every, 0), ("refresh_every", refresh_every, 1)):
        if isinstance(val, bool) or int(val) != val or val < low:
            raise ValueError(f"{name} must be a {'positive' if low else 'non-negative'} integer, got {val}")
    t0 = time.perf_counter()
    f = np.asarray(faces, np.int64)
    x0 = np.asarray(vertices, np.float64)
    # float32 kernel on coordinates centred on the mesh
    centre = x0.mean(axis=0)
    x = x0 - centre
    eof = edges_of(f)
    e, rest = rest_lengths(x, f, eof)
    ec = eof[1]
    border_edges = e[ec == 1]
    line = border_lines(x, border_edges)
    fixed = (line[:, 3] > 0.5) & ~line[:, :3].any(axis=1)  # border corners
    on_border = line[:, 3] > 0.5
    # border nodes on the data's own border go back onto it at the end
    on_data_border = _data_border_nodes(x, on_border & ~fixed, surface, centre, 1e-6 * float(rest.mean()) if rest.size else 0.0)
    indptr, nbr, slot_edge = csr_adjacency(len(x), e, np.arange(len(e), dtype=np.float64))
    slot_edge = slot_edge.astype(np.int64)
    rest_slot = rest[slot_edge]
    vf = vertex_faces(f, len(x))

    hint = None

    def project(q, refresh):
        nonlocal hint
        p, n, h = surface.project_with_normals(q + centre, None if refresh else hint)
        hint = h
        return p - centre, n

    _, nrm = project(x, True)
    is_mesh = getattr(surface, "is_mesh", False)
    side_moved = side_turned = 0
    if side_repair and _side_repairable(surface) and iterations:
        x_fan = x
        # (x is centred here, the samples are not)
        xs, side_moved = _side_repair(x + centre, f, indptr, nbr, surface, hint, rounds=SIDE_ROUNDS)
        x = xs - centre
        if side_moved:
            x, nrm = project(x, True)
            # the faces it turned over count as unfolded
            side_turned = int(((_face_normals(x_fan, f) * _face_normals(x, f)).sum(axis=1) <= 0).sum())
    # surface normals turned to the mesh's side (point normals are unoriented)
    fn0 = _face_normals(x, f)
    vn = _ring_normals(fn0, f, indptr, nbr)
    if is_mesh:
        # an input mesh's normals are oriented: one sign for the whole mesh
        # (per node it would follow a fold instead of exposing it)
        side = np.full((len(x), 1), -1.0 if (vn * nrm).sum() < 0 else 1.0)
    else:
        # per node, from the mesh normal summed over two rings: a fold of a
        # few faces does not turn it (the data's own orientation, which a
        # wider fold does not turn either, only tells at the end which faces
        # are left turned over: with it here a 100 x 100 x 1 plate's rim came
        # out with 4 faces turned over, 0 with the mesh's)
        side = np.where((vn * nrm).sum(axis=1) < 0, -1.0, 1.0)[:, None]
    onrm = nrm * side
    def project_once(q):
        p, n, _ = surface.project_with_normals(q + centre)
        return p - centre, n

    fan_folded = _against(fn0, f, onrm)
    x_setup = x
    x, nrm, unfolded = _untangle(x, f, onrm, indptr, nbr, on_border, project_once, fan_folded)
    x_home = x.copy()  # where the springs start: the sliver pass may send a node back
    unfolded += side_turned
    # the samples nearest the nodes, already found, serve the first step
    # unless the unfolding moved nodes (one search of two, of three, saved)
    first_hint = hint if x is x_setup else None
    # orientation reference: a fold turns a face against it (its normal at
    # the start, or after unfolding for the faces the unfolding turned over)
    ref = fn0 if x is x_setup else _face_normals(x, f)
    ref = np.where(((ref * fn0).sum(axis=1) > 0)[:, None], fn0, ref)
    # still folded after the unfolding: no step's doing
    was = fan_folded if x is x_setup else _folded(x, f, nrm)
    # folded in the fan mesh and left as they were by the unfolding: the
    # sliver pass may still turn them
    stuck = was & fan_folded & ((ref * fn0).sum(axis=1) > 0)
    timings = {"setup": time.perf_counter() - t0}
    kern = SpringKernel(_device.get_device(device), indptr, nbr, rest_slot, line) if use_kernel and iterations else None
    # the loop runs on the device for the package's surfaces (the projection
    # too on a point cloud); any other surface object takes the host loop
    on_device = hasattr(surface, "fit_rows")
    # an input mesh: projected onto it on the device where it gives its triangles
    on_mesh = hasattr(surface, "triangle_table")
    device_loop = kern is not None and (on_device or getattr(surface, "is_mesh", False))
    mesh_side = float(side[0, 0]) if getattr(surface, "is_mesh", False) else None
    mesh = None
    if device_loop and on_mesh:
        fnm, ptr, idx, mf = surface.triangle_table()
        mesh = (surface.points - centre, mf, fnm * mesh_side, ptr, idx)
    steps = None
    if device_loop:
        steps = _DeviceSteps(kern.dev, kern, f, ref, fixed, x, nrm, was, int(iterations), mesh=mesh,
                             slot_faces=edge_faces(eof[2], len(e))[slot_edge] if rest_every else None, vf=vf)

    def host_projection(q):
        # an input mesh: the closest point there, its normal turned once for all
        p, n, _ = surface.project_with_normals(q + centre)
        return p - centre, n * mesh_side
    v = np.zeros_like(x)
    disp = np.zeros(int(iterations))
    reverted = 0
    # the data's oriented normals (found once per surface, for the last
    # checks) are found while the device runs the steps and the host waits
    # for it (bunny points, K = 800 and 1,500, on a surface just made: the
    # call 6-9 % shorter, medians)
    orienting = None
    if steps is not None and not is_mesh and hasattr(surface, "oriented_normals") and not getattr(surface, "has_oriented_normals", True):
        orienting = threading.Thread(target=surface.oriented_normals, daemon=True)
        orienting.start()
    t0 = time.perf_counter()
    pb = progress.bar(int(iterations), "adaptation")

    def one_step(it: int, batched: bool) -> None:
        nonlocal x, nrm, v, was, reverted
        # the nearest-sample search is refreshed every few steps: nodes move
        # little per step (bunny, K = 800 and 1,500: the same angles, Q and
        # mean distance to 0.1 % with a refresh every 1, 5 or 10 steps; at
        # 25, angles in [45, 75] 0.1 % fewer, mean input distance 1-1.5 %
        # lower, 13 ms less at K = 1,500, of 93)
        # and once more a few steps before the end, so that the nodes end on
        # the fits of the samples nearest them (rocker arm points, K = 200:
        # mean vertex distance to its mesh 0.083 % of the diagonal with the
        # last refresh at step 25 of 50)
        refresh = it % refresh_every == 0 or it == iterations - FINAL_REFRESH
        if steps is not None:
            steps.spring_step(c, gamma, m, dt)
            if on_device and refresh:
                near = first_hint if it == 0 and first_hint is not None else surface.nearest(steps.spring_out() + centre)
                fit = surface.fit_rows(near)
                fit[:, 0:3] -= centre
                steps.set_fits(fit)
            elif mesh is not None and refresh:
                # the search starts again at a corner of the exact closest triangle
                steps.set_hints(surface.closest_vertices(steps.spring_out() + centre))
            if batched:
                steps.step_batched(it)
            else:
                steps.step(it, f, ref, None if (on_device or mesh is not None) else host_projection)
            if rest_every and (it + 1) % rest_every == 0 and it + 1 < iterations:
                steps.update_rest()
        else:
            if kern is not None:
                xn = kern.step(x, nrm, c, gamma, m, dt)
            else:
                v, xn = spring_step_reference(x, v, nrm, indptr, nbr, rest_slot, line, c, gamma, m, dt)
            xn, nn = project(xn, refresh)
            nn *= np.where((nn * nrm).sum(axis=1) < 0, -1.0, 1.0)[:, None]
            xn[fixed], nn[fixed] = x[fixed], nrm[fixed]
            xn, nn, was, stopped = _undo_folds(x, nrm, xn, nn, f, ref, was)
            if stopped.any():
                reverted += int(stopped.sum())
                if kern is not None:
                    vv = kern.velocity()
                    vv[stopped] = 0.0
                    kern.set_velocity(vv)
                else:
                    v[stopped] = 0.0
            disp[it] = float(np.sqrt(((xn - x) ** 2).sum(axis=1)).max())
            x, nrm = xn, nn

    def after_step(it: int) -> None:
        nonlocal x, line, rest_slot
        if on_border.any() and (it + 1) % refresh_every == 0 and it + 1 < iterations:
            # the border's direction follows its nodes; corners stay corners
            if steps is not None:
                x = steps.positions()
            line = border_lines(x, border_edges)
            line[fixed, :3] = 0.0
            if kern is not None:
                kern.set_lines(line)
        if rest_every and (it + 1) % rest_every == 0 and it + 1 < iterations and steps is None:
            rest_slot = rest_lengths(x, f, eof)[1][slot_edge]
            if kern is not None:
                kern.set_rest(rest_slot)

    # steps run in batches between the host's reads (refreshes, border and
    # rest-length updates) without waiting for the device in between: each
    # step's fold flags are only read at the batch's end, and a batch with a
    # fold left over runs again step by step from its start (the same result:
    # undo rounds with nothing to undo change nothing)
    batched = steps is not None and (on_device or mesh is not None)
    n_it = int(iterations)
    # (the host loop renews the rest lengths itself: a cut at every step)
    cuts = {j for j in range(1, n_it) if j % refresh_every == 0 or j == n_it - FINAL_REFRESH or not batched}
    bounds = [0, *sorted(cuts), n_it] if n_it else [0]
    for it0, it1 in zip(bounds[:-1], bounds[1:]):
        if batched:
            steps.snapshot()
            for it in range(it0, it1):
                one_step(it, True)
            if steps.leftover(it0, it1):
                steps.restore(it0, it1)
                for it in range(it0, it1):
                    one_step(it, False)
        else:
            for it in range(it0, it1):
                one_step(it, False)
        after_step(it1 - 1)
        pb.update(it1 - it0)
    if steps is not None:
        x, disp, reverted = steps.finish()
        nrm = steps.normals()
    pb.close()
    if orienting is not None:
        orienting.join()
    timings["iterations"] = time.perf_counter() - t0
    if on_data_border.any() and iterations:
        x, nrm, _ = _snap_to_border(x, nrm, f, ref, on_data_border, surface, centre, project_once)
    if iterations and sliver_deg > 0:
        t0 = time.perf_counter()
        slide = None
        if on_data_border.any():
            bn = _border_neighbours(border_edges, len(x))
            # each node's line, kept while the node stays where it was found
            # (a node asks every round it is a candidate: bunny points, K =
            # 1,500: 13 searches a call, 8 with the cache, of 1-7 nodes)
            line_at = np.full((len(x), 3), np.nan)
            line_p0, line_d = np.zeros((len(x), 3)), np.zeros((len(x), 3))

            def onto_border(xc: np.ndarray, ids: np.ndarray, q: np.ndarray) -> np.ndarray:
                # onto the data's border line, found once at the node (a
                # search per candidate cost 30-50 ms at the bunny's K = 1,500),
                # never past half-way to a border neighbour (the order along
                # the border stays)
                new = ids[~(line_at[ids] == xc[ids]).all(axis=1)]
                if new.size:
                    line_p0[new], line_d[new] = surface.border_line(xc[new] + centre)
                    line_at[new] = xc[new]
                p0, d = line_p0[ids], line_d[ids]
                rel = q - (p0 - centre)[None]
                out = (p0 - centre)[None] + np.einsum("cmj,mj->cm", rel, d)[..., None] * d[None]
                for side in (0, 1):
                    to = xc[bn[ids, side]] - xc[ids]
                    past = np.einsum("cmj,mj->cm", out - xc[ids][None], to) > 0.5 * np.einsum("mj,mj->m", to, to)[None]
                    out[past] = np.nan
                return out

            # (the band's nodes only: sliding the others along their
            # neighbours' chord too cost the bunny points at K = 1,500 65 ms
            # more and left a 14.1 degree face instead of 19.7)
            slide = (on_data_border & (bn[:, 1] >= 0), onto_border)
        dev = _device.get_device(device) if use_kernel else None
        scorer = SliverScores(dev) if dev is not None and dev.has_fp64 else None
        try:
            x, slivers, turned = _relax_slivers(x, f, nrm, ref, indptr, nbr, on_border, project_once, sliver_deg, stuck, slide=slide, scorer=scorer, vf=vf,
                                                home=x_home)
        finally:
            if scorer is not None:
                scorer.release()
        unfolded += turned
        timings["slivers"] = time.perf_counter() - t0
    else:
        slivers = 0
    def turned_over(x: np.ndarray, nrm: np.ndarray, near: np.ndarray | None, vn: np.ndarray | None = None) -> np.ndarray:
        # against the normal at each of its nodes, or at two and their mean
        # where no two of them stand over 120 degrees apart (at a crease one
        # node's normal can stand across: the fandisk points, K = 400, seed
        # 3).  A face across both sides of a thin part (a 100 x 100 x 1
        # plate's rim, which patches wrap at any K here) agrees with one
        # side, and finer patches do not undo it
        if not is_mesh and hasattr(surface, "oriented_normals"):
            # each node's side again, from the data at its last place
            if vn is None:
                vn = _ring_normals(_face_normals(x, f), f, indptr, nbr)
            nrm = nrm * _data_side(surface, surface.nearest(x + centre) if near is None else near, nrm, vn, np.ones((len(x), 1)))
        return _against_corners(np.take(nrm, f, axis=0), _face_normals(x, f))

    steep_moved = 0
    near = vn = None
    against_springs = None
    if iterations and steep_cos is not None:
        t0 = time.perf_counter()
        data = _data_normals(surface, x, f, indptr, nbr, centre, mesh_side, nrm)
        if data is not None:
            normal_at, node_normals, near, vn = data
            xs, ns, moved, turned = _flatten_steep(x, f, nrm, ref, indptr, nbr, on_border, project_once, normal_at, node_normals, float(steep_cos), sliver_deg,
                                                  exact_normals=mesh_side is not None)
            steep_moved = int(moved.sum())
            if steep_moved:
                unfolded += turned
                against_springs = turned_over(x, nrm, near, vn)
                x, nrm, vn = xs, ns, None
                if near is not None:
                    near = near.copy()
                    near[moved] = surface.nearest(x[moved] + centre)
        timings["steep"] = time.perf_counter() - t0
    crease_moved = 0
    if iterations:
        x_c = x
        x, nrm, crease_moved = _uncrease(x, nrm, f, ref, indptr, nbr, on_border, project_once, x_setup)
        if crease_moved:
            vn = None
            if near is not None:
                near = near.copy()
                m = (x != x_c).any(axis=1)
                near[m] = surface.nearest(x[m] + centre)
    # (the ring normals found for the pass serve where it moved nothing)
    against = turned_over(x, nrm, near, vn)
    out = x + centre
    out[fixed] = x0[fixed]  # exactly, not up to the centring round-off
    return AdaptResult(
        vertices=out, max_displacement=disp, timings=timings, reverted=reverted, unfolded=unfolded, slivers_relaxed=slivers, against=against,
        side_moved=side_moved, steep_moved=steep_moved, crease_moved=crease_moved, against_springs=against if against_springs is None else against_springs,
    )
