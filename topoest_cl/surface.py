"""The sampled surface: a neighbourhood graph of the input and the
perpendicular projection onto it.

* :class:`PointSurface` (unorganised points): symmetric k-nearest-neighbour
  graph whose edges are cut where they run along the normals at both ends
  (across a thin part) or are much longer than the local spacing; projection
  onto a local quadric fit of the nearest input points.
* :class:`MeshSurface` (dense mesh): the mesh's own edges and the closest
  point on the mesh (open3d ``RaycastingScene``).
"""

from __future__ import annotations

import functools
import threading
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

from .topology import graph_components, unique1d

if TYPE_CHECKING:
    from . import device as _device


class Surface:
    """Common interface: ``points (n, 3)``, ``normals (n, 3)``, ``edges (m, 2)``
    and :meth:`project`."""

    points: np.ndarray
    normals: np.ndarray
    edges: np.ndarray
    is_mesh: bool = False

    def project(self, queries: np.ndarray, allowed: np.ndarray | None = None, labels: np.ndarray | None = None) -> np.ndarray:
        raise NotImplementedError

    def components(self) -> tuple[int, np.ndarray]:
        """Connected pieces of the graph: their number and each point's ``(n,)``
        (found once: the outlier test and each meshing round ask)."""
        if getattr(self, "_components", None) is None:
            n = self.points.shape[0]
            self._components = graph_components(self.edges[:, 0], self.edges[:, 1], n)
        return self._components

    def restrict(self, keep: np.ndarray) -> "Surface":
        raise NotImplementedError

    @property
    def has_oriented_normals(self) -> bool:
        """Whether :meth:`oriented_normals` has been found already."""
        return getattr(self, "_oriented", None) is not None

    def oriented_normals(self) -> tuple[np.ndarray, np.ndarray]:
        """The normals oriented along the graph (:func:`normals.orient_normals`,
        found once): ``(n, 3)`` and each point's region ``(n,)``, within which
        the orientation is consistent."""
        if getattr(self, "_oriented", None) is None:
            from .normals import orient_normals

            sign, region = orient_normals(self.normals, self.edges)
            self._oriented = (self.normals * sign[:, None], region)
        return self._oriented

    def border(self, idx: np.ndarray) -> np.ndarray:
        """``(m,) bool``: is each point ``idx (m,)`` on a border of the data?"""
        raise NotImplementedError

    def border_project(self, queries: np.ndarray) -> np.ndarray:
        """The nearest point of the data's border line to each query ``(Q, 3)``
        (NaN where no border is near)."""
        raise NotImplementedError


#: A neighbourhood whose smallest PCA eigenvalue is over this share of their
#: sum (surface variation) is not one sheet: a thin part's two sides, a
#: crease, a corner.  Flat and smoothly curved data sit near 0 (a
#: 100 x 100 x 1 plate at 160,000 points: median 0, 99th percentile 0.12;
#: points whose 16 neighbours reach both of its sides: median 0.19).
SHEET_VARIATION = 0.1
#: ... and such a point takes the normal of its own few nearest neighbours.
SHEET_K = 8


def sheet_variation(points: np.ndarray, nb: np.ndarray, device: "_device.Device | str | None" = None) -> np.ndarray:
    """:func:`sheet_variation_reference` on OpenCL (``kernels/sheet.cl``,
    float32, centred): ``(n,)``.  Bunny, 36,000 points: about 30 ms in
    NumPy, a few on the device."""
    from . import device as _device

    dev = _device.get_device(device)
    n, k = nb.shape
    if n == 0 or k == 0:
        return np.zeros(n)
    f4 = np.zeros((n, 4), np.float32)
    f4[:, :3] = points - points.mean(axis=0)
    ls = dev.local_size("sheet_variation")
    out = dev.empty(4 * n)
    dev.run(dev.kernel("sheet", "sheet_variation"), "sheet_variation", -(-n // ls) * ls, dev.to_device(f4),
            dev.to_device(np.ascontiguousarray(nb, np.int32)), np.int32(n), np.int32(k), out)
    return dev.read(out, np.empty(n, np.float32)).astype(np.float64)


def sheet_variation_reference(p: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """Per row of ``nb (r, m)``: the smallest eigenvalue of the neighbours'
    covariance over the sum of all three ``(r,)`` (closed form for a
    symmetric 3 x 3: bunny, 36,000 points, 3x faster than eigvalsh)."""
    x, y, z = (p[:, d][nb] for d in range(3))
    x = x - x.mean(axis=1, keepdims=True)
    y = y - y.mean(axis=1, keepdims=True)
    z = z - z.mean(axis=1, keepdims=True)
    a00, a11, a22 = (x * x).sum(1), (y * y).sum(1), (z * z).sum(1)
    a01, a02, a12 = (x * y).sum(1), (x * z).sum(1), (y * z).sum(1)
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)
    pp = np.sqrt(p2 / 6.0)
    safe = np.maximum(pp, 1e-300)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)) / safe**3
    phi = np.arccos(np.clip(0.5 * det, -1.0, 1.0)) / 3.0
    smallest = np.where(pp > 0, q + 2.0 * pp * np.cos(phi + 2.0 * np.pi / 3.0), q)
    return np.maximum(smallest, 0.0) / np.maximum(3.0 * q, 1e-300)


def local_normals(points: np.ndarray, normals: np.ndarray, nb: np.ndarray, variation: float = SHEET_VARIATION, k: int = SHEET_K,
                  device: "_device.Device | str | None" = None) -> np.ndarray:
    """Unit normals ``(n, 3)``: where the ``nb (n, m)`` neighbours (sorted by
    distance) of a point are not one sheet (surface variation over
    ``variation``), the PCA normal of the point and its ``k`` nearest
    instead.  Where the sampling is not much finer than a thin part, the
    16 nearest reach its other side and the PCA normal tilts, up to lying in
    the part's plane; then the graph keeps edges across it (a 100 x 100 x 1
    plate at 160,000 points: 240 normals over 30 degrees off, away from the
    rim, 13 after this; 3 of 12 random K and seeds came out of a wrong
    genus, none after; at 120,000 points 12 of 12, 1 after)."""
    p = np.asarray(points, np.float64)
    out = np.asarray(normals, np.float64)
    hi = np.flatnonzero(sheet_variation(p, nb, device) > variation)
    if hi.size == 0:
        return out
    near = np.concatenate([hi[:, None], nb[hi, : min(k, nb.shape[1])]], axis=1)
    q = p[near]
    q -= q.mean(axis=1, keepdims=True)
    new = np.linalg.eigh(np.einsum("nki,nkj->nij", q, q))[1][:, :, 0]
    # kept where it agrees with the neighbours' normals better than the old
    # one: beside a thin part's other side they are one sheet's (the old
    # normal tilts away from them all), at a crease two sheets' (the old
    # normal, halfway, sits 45 degrees from both; the new one, one side's,
    # would stand across the other: fandisk, 14 normals oriented wrong)
    nn = out[nb[hi]]
    better = np.abs(np.einsum("nkj,nj->nk", nn, new)).mean(axis=1) > np.abs(np.einsum("nkj,nj->nk", nn, out[hi])).mean(axis=1) + 0.1
    out = out.copy()
    out[hi[better]] = new[better]
    return out


def repair_normals(normals: np.ndarray, nb: np.ndarray, agree: float = 0.7, share: float = 0.75, consistent: float = 0.9) -> np.ndarray:
    """Unit normals ``(n, 3)`` with the outliers replaced: a normal more than
    45 degrees (``|cos| < agree``) from ``share`` of its neighbours' ``nb (n,
    k)`` takes their principal direction (unoriented).  A PCA normal whose
    neighbours reach the other side of a thin part tilts by up to 70
    degrees; then the graph keeps edges across the part (a 100 x 100 x 1
    plate: 10 edges between its faces, a region of the top sheet glued to
    the bottom and 41 faces upside down at K = 200).  A 90-degree crease
    keeps its normals: they sit 45 degrees from both sides."""
    # per coordinate on row blocks: the (n, k, 3) gather of all neighbour
    # normals at once took 1.7 s at 10^6 points here
    bad_parts = []
    for a in range(0, normals.shape[0], 32768):
        b = min(normals.shape[0], a + 32768)
        nbb = nb[a:b]
        dots = normals[a:b, 0][:, None] * normals[:, 0][nbb]
        for c in (1, 2):
            dots += normals[a:b, c][:, None] * normals[:, c][nbb]
        bad_parts.append(a + np.flatnonzero((np.abs(dots) < agree).mean(axis=1) >= share))
    bad = np.concatenate(bad_parts) if bad_parts else np.zeros(0, np.int64)
    if bad.size == 0:
        return normals
    nn = normals[nb[bad]]
    vals, vecs = np.linalg.eigh(nn.transpose(0, 2, 1) @ nn)
    # only where the neighbours agree among themselves (a flat sheet), not
    # beside a crease: a fandisk point on a strip face two samples wide has
    # the right normal and neighbours on both faces
    sure = vals[:, 2] >= consistent * nb.shape[1]
    out = normals.copy()
    out[bad[sure]] = vecs[sure, :, 2]
    return out


#: An edge offset by more than this share of its length along both end
#: normals, and by more than a chord over a right-angled crease
#: (squared offsets summing to over 1), crosses a gap in the material
#: (see ``kernels/graph_edges.cl``; cuts 29 of the fandisk's 103,120
#: edges, 2-4 on the rocker arm and the bunny, none on bun000).
STEEP_MIN = 0.35


#: Neighbours a point may list for :func:`graph_edge_list`'s kernel (``EDGE_LIST_MAX_K`` in kernels/edge_list.cl).
EDGE_LIST_MAX_K = 64


def edge_list_reference(nb: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """NumPy reference of :func:`graph_edge_list`'s ``kernels/edge_list.cl``
    and its host part: the distinct undirected edges
    ``(E, 2)``, lower index first, sorted, of the directed edges from each
    point to its neighbours ``nb (n, k)`` where ``ok (n, k)``."""
    n = nb.shape[0]
    r, col = np.nonzero(ok)
    ii, jj = r, nb[r, col]
    lo, hi = np.minimum(ii, jj), np.maximum(ii, jj)
    key = unique1d((lo.astype(np.int64) * n + hi)[lo != hi])
    return np.stack([key // n, key % n], 1)


def graph_edges_reference(points: np.ndarray, normals: np.ndarray, nb: np.ndarray, dist: np.ndarray, spacing: np.ndarray,
                          tangent_cut: float = 0.5, length_cut: float = 3.0) -> np.ndarray:
    """NumPy float64 reference of ``kernels/graph_edges.cl``: ``(n, k) bool``,
    is the edge from each point to each of its neighbours ``nb (n, k)`` (at
    ``dist (n, k)``) neither across a thin part (offsets along both normals
    over ``tangent_cut``, or over :data:`STEEP_MIN` and steeper than a chord
    over a right-angled crease) nor over a gap."""
    n = points.shape[0]
    out = np.empty(nb.shape, bool)
    # per coordinate on (rows, k) blocks that stay in cache (10^6 points: 2.3 -> 0.8 s here)
    for a in range(0, n, 32768):
        b = min(n, a + 32768)
        nbb, ln = nb[a:b], np.maximum(dist[a:b], 1e-300)
        dp = np.zeros(nbb.shape)
        dq = np.zeros(nbb.shape)
        for c in range(3):
            x = points[:, c]
            dc = x[nbb] - x[a:b, None]
            dp += dc * normals[a:b, c][:, None]
            dq += dc * normals[:, c][nbb]
        lo = np.minimum(np.abs(dp), np.abs(dq)) / ln
        hi = np.maximum(np.abs(dp), np.abs(dq)) / ln
        ok = ~((lo > tangent_cut) | ((lo > STEEP_MIN) & (lo * lo + hi * hi > 1.0)))
        ok &= ln <= length_cut * np.minimum(spacing[a:b, None], spacing[nbb])
        out[a:b] = ok
    return out


def _graph_edges_on_device(dev, points: np.ndarray, normals: np.ndarray, nb: np.ndarray, dist: np.ndarray, spacing: np.ndarray,
                           tangent_cut: float, length_cut: float) -> tuple:
    """Run ``kernels/graph_edges.cl``; its neighbour, distance and flag buffers."""
    n, k = nb.shape
    f4 = np.zeros((n, 4), np.float32)
    f4[:, :3] = points - points.mean(axis=0)
    n4 = np.zeros((n, 4), np.float32)
    n4[:, :3] = normals
    kern = dev.kernel("graph_edges", "graph_edges")
    ls = dev.local_size("graph_edges")
    out = dev.empty(n * k)
    nb_buf, d_buf = dev.to_device(nb.astype(np.int32)), dev.to_device(dist.astype(np.float32))
    dev.run(kern, "graph_edges", -(-n // ls) * ls, dev.to_device(f4), dev.to_device(n4), nb_buf, d_buf, dev.to_device(spacing.astype(np.float32)),
            np.int32(n), np.int32(k), np.float32(tangent_cut), np.float32(length_cut), np.float32(STEEP_MIN), out)
    return nb_buf, d_buf, out


def graph_edges(points: np.ndarray, normals: np.ndarray, nb: np.ndarray, dist: np.ndarray, spacing: np.ndarray,
                tangent_cut: float = 0.5, length_cut: float = 3.0, device: "_device.Device | str | None" = None) -> np.ndarray:
    """:func:`graph_edges_reference` on OpenCL (float32, centred): ``(n, k) bool``.
    About 20x faster than the NumPy blocks (10^6 points, 16 neighbours: 0.9 s)."""
    from . import device as _device

    dev = _device.get_device(device)
    n, k = nb.shape
    if n == 0 or k == 0:
        return np.zeros(nb.shape, bool)
    out = _graph_edges_on_device(dev, points, normals, nb, dist, spacing, tangent_cut, length_cut)[2]
    return dev.read(out, np.empty((n, k), np.uint8)).astype(bool)


def graph_edge_list(points: np.ndarray, normals: np.ndarray, nb: np.ndarray, dist: np.ndarray, spacing: np.ndarray,
                    tangent_cut: float = 0.5, length_cut: float = 3.0, device: "_device.Device | str | None" = None) -> np.ndarray:
    """The graph's undirected edges ``(E, 2)`` (lower index first, sorted):
    :func:`edge_list_reference` of :func:`graph_edges`, both kernels on the
    device (``kernels/edge_list.cl``).  ``nb (n, k)`` are the exact nearest
    neighbours at ``dist (n, k)``, ascending per row.  Each point ranks the
    edges it owns, so only those listed by their larger end alone (2 % of the
    bunny's) are sorted here (with the flags: the bunny 27 -> 15 ms, 10^6
    points 1.5 -> 0.9 s, the old sort of every directed edge alternated)."""
    from . import device as _device

    n, k = nb.shape
    if n == 0 or k == 0:
        return np.zeros((0, 2), np.int64)
    dev = _device.get_device(device)
    if k > EDGE_LIST_MAX_K:
        return edge_list_reference(nb, graph_edges(points, normals, nb, dist, spacing, tangent_cut, length_cut, dev))
    nb_buf, d_buf, ok_buf = _graph_edges_on_device(dev, points, normals, nb, dist, spacing, tangent_cut, length_cut)
    kern = dev.kernel("edge_list", "edge_list")
    ls = dev.local_size("edge_list")
    fwd, back = dev.empty(4 * n * k), dev.empty(4 * n * k)
    dev.run(kern, "edge_list", -(-n // ls) * ls, nb_buf, ok_buf, d_buf, dev.to_device(np.ascontiguousarray(dist[:, -1], np.float32)),
            np.int32(n), np.int32(k), fwd, back)
    fw = dev.read(fwd, np.empty(n * k, np.int32))
    bk = dev.read(back, np.empty(n * k, np.int32))
    # the owned edges come in row order, each row's ascending: sorted keys
    at = np.flatnonzero(fw < n)
    key = (at // k) * n + fw[at]
    at = np.flatnonzero(bk < n)
    if at.size:
        # (a merge of two sorted runs: the stable sort finds them)
        key = np.sort(np.concatenate([key, np.sort(bk[at].astype(np.int64) * n + at // k)]), kind="stable")
    return np.stack(np.divmod(key, n), 1)


def fit_quadrics(points: np.ndarray, normals: np.ndarray, queries: np.ndarray, nb: np.ndarray, valid: np.ndarray, m: int = 16,
                 tangent_cut: float = 0.5, device: "_device.Device | str | None" = None, resident: dict | None = None) -> np.ndarray:
    """The fits of :meth:`PointSurface._fit` on OpenCL (``kernels/fit.cl``,
    float32, centred): ``(Q, 19)`` rows of centre, e1, e2, normal, the six
    coefficients and the radius, for ``queries (Q, 3)`` over their candidate
    neighbours ``nb (Q, C)`` (nearest first) where ``valid (Q, C)``.
    ``resident``: a dict that keeps the points on the device between calls."""
    from . import device as _device

    dev = _device.get_device(device)
    nq, cols = nb.shape
    if nq == 0:
        return np.zeros((0, 19))
    if not 1 <= m <= 32:
        raise ValueError(f"fit_quadrics: m={m} neighbours per fit is outside 1..32")
    key = ("fit", id(dev))
    held = resident.get(key) if resident is not None else None
    if held is None:
        centre = points.mean(axis=0)
        f4 = np.zeros((points.shape[0], 4), np.float32)
        f4[:, :3] = points - centre
        n4 = np.zeros((points.shape[0], 4), np.float32)
        n4[:, :3] = normals
        held = (centre, dev.to_device(f4), dev.to_device(n4))
        if resident is not None:
            resident[key] = held
    centre, xb, nrmb = held
    q4 = np.zeros((nq, 4), np.float32)
    q4[:, :3] = queries - centre
    idx = np.where(valid, nb, -1).astype(np.int32)
    kern = dev.kernel("fit", "fit_quadrics")
    ls = dev.local_size("fit_quadrics")
    out = dev.empty(nq * 19 * 4)
    dev.run(kern, "fit_quadrics", -(-nq // ls) * ls, xb, nrmb, dev.to_device(q4), dev.to_device(idx), np.int32(nq), np.int32(cols),
            np.int32(m), np.float32(tangent_cut), out)
    fit = dev.read(out, np.empty((nq, 19), np.float32)).astype(np.float64)
    fit[:, 0:3] += centre
    return fit


#: Queries from which :meth:`PointSurface.nearest` asks the device grid
#: (measured here on the bunny, 36k samples: 100 queries 90 against 81 us
#: from the KD-tree, 460 133 against 329 us, 4,500 1.3 against 3.3 ms).
NEAREST_DEVICE_MIN = 128

#: Grid cells per sample at most (the cell grows where the samples' box
#: would need more: a single range view's).  Bunny, 460 and 4,500 queries
#: near the surface: at most 4 a sample, 387 us and 1.5 ms; 16, 196 us and
#: 0.9 ms; 64, 189 us and 0.8 ms, but twice the time to build.
GRID_CELLS_PER_SAMPLE = 16


class SampleGrid:
    """The samples ``points (n, 3)`` in a uniform grid on the device, for the
    exact nearest sample of many queries (``kernels/nearest.cl``; float64,
    so only on a device with it).  Cells are ``cell`` across (about three
    nearest-neighbour distances serve best), or larger where the box would
    hold over :data:`GRID_CELLS_PER_SAMPLE` cells a sample."""

    def __init__(self, points: np.ndarray, cell: float, device: "_device.Device | str | None" = None):
        from . import device as _device

        self.dev = _device.get_device(device)
        p = np.asarray(points, np.float64)
        n = p.shape[0]
        self.origin = p.min(axis=0)
        extent = np.maximum(p.max(axis=0) - self.origin, 0.0)
        # at least the cell that fills the cap over the box's extended sides
        # (a flat sample has one or two), and the box's largest side / 2^20
        # (cell coordinates stay ints)
        wide = extent[extent > 0]
        fill = float((np.prod(wide) / (GRID_CELLS_PER_SAMPLE * n)) ** (1.0 / wide.size)) if wide.size else 0.0
        cell = max(float(cell), fill, float(extent.max()) / 2.0 ** 20, 1e-300)
        while True:
            self.inv_cell = 1.0 / cell
            ci = np.floor((p - self.origin) * self.inv_cell).astype(np.int64)
            self.shape = ci.max(axis=0) + 1
            if int(np.prod(self.shape)) <= GRID_CELLS_PER_SAMPLE * n + 27:
                break
            cell *= 1.25
        self.cell = cell
        gx, gy, gz = (int(g) for g in self.shape)
        lin = (ci[:, 0] * gy + ci[:, 1]) * gz + ci[:, 2]
        order = np.argsort(lin, kind="stable")
        start = np.zeros(gx * gy * gz + 1, np.int64)
        np.cumsum(np.bincount(lin, minlength=gx * gy * gz), out=start[1:])
        ps = p[order]
        dev = self.dev
        self._bufs = [dev.to_device(np.ascontiguousarray(ps[:, j])) for j in range(3)] + [
            dev.to_device(order.astype(np.int32)), dev.to_device(start.astype(np.int32))]
        self._cap = 0
        self._kernel = None
        self._lock = threading.Lock()

    def query(self, queries: np.ndarray) -> np.ndarray:
        """Index ``(Q,)`` of the sample nearest each query ``(Q, 3)``, -1 where
        the grid cannot tell for sure (farther from the samples than a cell
        or so: ask a KD-tree there)."""
        q = np.ascontiguousarray(queries, np.float64)
        nq = q.shape[0]
        out = np.empty(nq, np.int32)
        if nq == 0:
            return out.astype(np.int64)
        dev = self.dev
        with self._lock:
            if nq > self._cap:
                # the query and answer buffers grow by doubling, with one
                # bound kernel for all calls (setting its 16 arguments each
                # call cost more than the search at a few hundred queries)
                if self._kernel is not None:
                    dev.release("nearest", "nearest_sample", self._kernel)
                self._cap = max(2 * self._cap, nq, 1024)
                self._qb, self._ob = dev.empty(24 * self._cap), dev.empty(4 * self._cap)
                gx, gy, gz = (np.int32(g) for g in self.shape)
                self._kernel = dev.bound("nearest", "nearest_sample", *self._bufs, gx, gy, gz, *(np.float64(o) for o in self.origin),
                                         np.float64(self.cell), np.float64(self.inv_cell), self._qb, np.int32(0), self._ob)
            k = self._kernel
            # (a write that does not wait: q lives until the read, which waits for it)
            dev.write(self._qb, q, wait=False)
            k.set_arg(k.num_args - 2, np.int32(nq))
            ls = dev.local_size("nearest_sample")
            dev.launch(k, "nearest_sample", -(-nq // ls) * ls)
            dev.read(self._ob, out)
        return out.astype(np.int64)


def _workers(queries: int, k: int) -> int:
    """Threads for a KD-tree query of ``queries`` points, ``k`` neighbours
    each: they pay from about 2,000 neighbours in all (measured here on the
    bunny: 4,000 nearest points 3.0 -> 2.4 ms, 2,000 x 16 5.9 -> 3.4 ms,
    but 500 nearest points 0.2 -> 0.9 ms)."""
    return -1 if queries * k >= 2000 else 1


class PointSurface(Surface):
    """The surface sampled by an unorganised point cloud."""

    def __init__(self, points: np.ndarray, normals: np.ndarray, k: int = 16, tangent_cut: float = 0.5, length_cut: float = 3.0,
                 device: "_device.Device | str | None" = None):
        self.tangent_cut = tangent_cut  # the fits' one-sheet test uses the graph's cut
        self.device = device
        self.points = np.asarray(points, np.float64)
        self.normals = np.asarray(normals, np.float64)
        self.tree = cKDTree(self.points)
        n = self.points.shape[0]
        kk = min(k + 1, n)
        dist, nb = self.tree.query(self.points, kk, workers=-1)
        # each sample with its nearest (itself first): the neighbours of the
        # fits at samples (:meth:`fit_rows`), which the KD-tree would find again
        self._knn = nb.astype(np.int32)
        dist, nb = dist[:, 1:], nb[:, 1:]
        # local sample spacing (n,): the rows come sorted, so the median is the middle
        m = dist.shape[1]
        self.spacing = dist[:, m // 2] if m % 2 else 0.5 * (dist[:, m // 2 - 1] + dist[:, m // 2])
        self.normals = repair_normals(local_normals(self.points, self.normals, nb, SHEET_VARIATION, SHEET_K, device=device), nb)
        # an edge that runs along both normals crosses a thin part; one much
        # longer than both ends' spacing bridges a gap (kernels/graph_edges.cl)
        self.edges = graph_edge_list(self.points, self.normals, nb, dist, self.spacing, tangent_cut, length_cut, device)
        self._fits: np.ndarray | None = None
        self._fitted: np.ndarray | None = None
        #: fits on the device (``kernels/fit.cl``); False: the NumPy reference
        self.fit_kernel = True
        self._resident: dict = {}
        #: nearest samples from the device (``kernels/nearest.cl``); False: the KD-tree
        self.nearest_kernel = True
        self._grid: "SampleGrid | bool | None" = None

    def restrict(self, keep: np.ndarray) -> "PointSurface":
        return PointSurface(self.points[keep], self.normals[keep], tangent_cut=self.tangent_cut, device=self.device)

    def border(self, idx: np.ndarray, k: int = 32, gap_deg: float = 120.0) -> np.ndarray:
        """:meth:`border_test`, its answers kept per point (the meshing
        rounds, the dual's hole rules and the border band ask again)."""
        idx = np.asarray(idx, np.int64)
        if (k, gap_deg) != (32, 120.0):
            return self.border_test(idx, k, gap_deg)
        known = getattr(self, "_border_known", None)
        if known is None:
            known = self._border_known = np.full(self.points.shape[0], -1, np.int8)
        ask = np.unique(idx[known[idx] < 0])
        if ask.size:
            known[ask] = self.border_test(ask)
        return known[idx] == 1

    def border_test(self, idx: np.ndarray, k: int = 32, gap_deg: float = 120.0) -> np.ndarray:
        """``(m,) bool``: points ``idx (m,)`` whose ``k`` nearest neighbours,
        seen in the point's tangent plane, leave an angular gap wider than
        ``gap_deg`` (the usual border test for point clouds: inside the data
        the neighbours surround the point).  32 neighbours and 120 degrees:
        the rocker arm's vertices come in dense rows, and with 16 and 90
        degrees 24 % of them looked like border points (1.2 % now)."""
        idx = np.asarray(idx, np.int64)
        kk = min(k + 1, self.points.shape[0])
        if idx.size == 0 or kk < 3:
            return np.zeros(idx.size, bool)
        _, nb = self.tree.query(self.points[idx], kk, workers=_workers(idx.size, kk))
        d = self.points[nb[:, 1:]] - self.points[idx, None, :]
        nrm = self.normals[idx]
        ref = np.where(np.abs(nrm[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
        e1 = np.cross(nrm, ref)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(nrm, e1)
        ang = np.sort(np.arctan2(np.einsum("mkj,mj->mk", d, e2), np.einsum("mkj,mj->mk", d, e1)), axis=1)
        gaps = np.diff(np.concatenate([ang, ang[:, :1] + 2.0 * np.pi], axis=1), axis=1)
        return gaps.max(axis=1) > np.radians(gap_deg)

    def border_line(self, queries: np.ndarray, k: int = 48) -> tuple[np.ndarray, np.ndarray]:
        """The data's border line by each query ``(Q, 3)``: a point on it and
        its unit direction, through the two border points (:meth:`border`)
        of the query's ``k`` nearest input points that lie nearest it; NaN
        where fewer than two are border points."""
        q = np.asarray(queries, np.float64)
        p0, d = np.full(q.shape, np.nan), np.full(q.shape, np.nan)
        kk = min(k, self.points.shape[0])
        if q.shape[0] == 0 or kk < 2:
            return p0, d
        _, nb = self.tree.query(q, kk, workers=_workers(len(q), kk))
        nb = nb.reshape(len(q), -1)
        on = self.border(nb.reshape(-1)).reshape(nb.shape)
        # the rows come nearest first: the first two border points of each
        first = np.argmax(on, axis=1)
        on2 = on.copy()
        on2[np.arange(len(q)), first] = False
        second = np.argmax(on2, axis=1)
        ok = on.sum(axis=1) >= 2
        p1, p2 = self.points[nb[ok, first[ok]]], self.points[nb[ok, second[ok]]]
        p0[ok] = p1
        d[ok] = (p2 - p1) / np.maximum(np.linalg.norm(p2 - p1, axis=1, keepdims=True), 1e-300)
        return p0, d

    def border_project(self, queries: np.ndarray, k: int = 48) -> np.ndarray:
        """Onto the line of :meth:`border_line` ``(Q, 3)``; NaN where none."""
        q = np.asarray(queries, np.float64)
        p0, d = self.border_line(q, k)
        return p0 + np.einsum("ij,ij->i", q - p0, d)[:, None] * d

    def _fit(self, q: np.ndarray, allowed: np.ndarray | None, labels: np.ndarray | None, m: int) -> tuple[np.ndarray, ...]:
        """Weighted local quadric fits at ``q (Q, 3)``: centre, frame (e1, e2,
        normal), coefficients of z = a u^2 + b uv + c v^2 + d u + e v + f
        and the fit's radius ``(Q, 1)`` (its farthest point from the centre
        in the plane), within which the quadric is trusted."""
        n = self.points.shape[0]
        restricted = allowed is not None and labels is not None
        # with allowed patches: the 2m nearest first, 4m where fewer than m of
        # them are allowed (the same m nearest allowed ones; 1.5x faster)
        kq = min(2 * m if restricted else m, n)
        dist, nb = self.tree.query(q, kq, workers=_workers(len(q), kq))
        dist, nb = dist.reshape(len(q), -1), nb.reshape(len(q), -1)
        valid = np.ones(nb.shape, bool)
        if restricted:
            valid = (labels[nb][:, :, None] == allowed[:, None, :]).any(axis=2)
            short = np.flatnonzero(valid.sum(axis=1) < m)
            m4 = min(4 * m, n)
            if short.size and m4 > nb.shape[1]:
                d4, n4 = self.tree.query(q[short], m4, workers=_workers(len(short), m4))
                d4, n4 = d4.reshape(len(short), -1), n4.reshape(len(short), -1)
                v4 = (labels[n4][:, :, None] == allowed[short][:, None, :]).any(axis=2)
                pad = m4 - nb.shape[1]
                dist = np.concatenate([dist, np.full((len(q), pad), np.inf)], axis=1)
                nb = np.concatenate([nb, np.zeros((len(q), pad), nb.dtype)], axis=1)
                valid = np.concatenate([valid, np.zeros((len(q), pad), bool)], axis=1)
                dist[short], nb[short], valid[short] = d4, n4, v4
            few = valid.sum(axis=1) < 6
            valid[few] = np.isfinite(dist[few])
        if self.fit_kernel:
            t = fit_quadrics(self.points, self.normals, q, nb, valid, m, self.tangent_cut, self.device, self._resident)
            return t[:, 0:3], t[:, 3:6], t[:, 6:9], t[:, 9:12], t[:, 12:18], t[:, 18:19]
        valid = self._one_sheet(nb, valid)
        # keep the m nearest valid neighbours (a stable sort keeps distance order)
        if nb.shape[1] > m:
            pick = np.argsort(~valid, axis=1, kind="stable")[:, :m]
            nb, dist, valid = (np.take_along_axis(a, pick, 1) for a in (nb, dist, valid))
        if valid.all():
            h = np.median(dist, axis=1) + 1e-300
        else:
            h = np.nanmedian(np.where(valid, dist, np.nan), axis=1) + 1e-300
        w = valid * np.exp(-((dist / (1.5 * h[:, None])) ** 2))
        w /= w.sum(axis=1, keepdims=True)
        # np.take: 4x faster than fancy indexing with a 2-D index here
        P = np.take(self.points, nb, axis=0)
        # batched matmuls: about 2x faster here than the equivalent einsums
        mu = (w[:, None, :] @ P)[:, 0, :]
        D = P - mu[:, None, :]
        Dw = D * w[:, :, None]
        C = Dw.transpose(0, 2, 1) @ D
        _, vecs = np.linalg.eigh(C)
        e1, e2, nrm = vecs[:, :, 2], vecs[:, :, 1], vecs[:, :, 0]
        uvz = D @ vecs  # columns: along nrm, e2, e1
        u, v, z = uvz[:, :, 2], uvz[:, :, 1], uvz[:, :, 0]
        A = np.stack([u * u, u * v, v * v, u, v, np.ones_like(u)], axis=2)
        AtW = (A * w[:, :, None]).transpose(0, 2, 1)
        M = AtW @ A
        scale = np.trace(M, axis1=1, axis2=2)[:, None, None] / 6.0
        M += 1e-6 * scale * np.eye(6)[None]
        rhs = AtW @ z[:, :, None]
        coef = np.linalg.solve(M, rhs)[..., 0]
        rho = np.sqrt(np.where(valid, u * u + v * v, 0.0).max(axis=1, keepdims=True))
        # a quadric that leaves its own disc by more than the disc's radius
        # is a fit to points in a line or across a sharp edge (a thin
        # plate's rim: coefficients of 100 on a radius of 0.7, a patch
        # centre put 25 units off a plate 1 thick): the fit plane is used
        r = rho[:, 0]
        reach = (np.abs(coef[:, :3]).sum(axis=1) * r + np.abs(coef[:, 3:5]).sum(axis=1)) * r + np.abs(coef[:, 5])
        coef[reach > r] = 0.0
        return mu, e1, e2, nrm, coef, rho

    def _one_sheet(self, nb: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Drop from ``valid (Q, m)`` the neighbours ``nb (Q, m)`` (nearest
        valid one first) that lie across a thin part from the nearest: the
        graph's edge cut, offset along both normals by more than
        ``tangent_cut`` of the distance.  A fit through both sides of a thin
        plate is its mid-plane: the fan mesh of a 100 x 100 x 1 plate had
        182 vertices half the thickness inside (K = 400; none now), where
        patches wrap its rim.  Queries left with fewer than 6 neighbours
        keep them all."""
        P = np.take(self.points, nb, axis=0)
        N = np.take(self.normals, nb, axis=0)
        ref = np.argmax(valid, axis=1)[:, None, None]
        D = P - np.take_along_axis(P, ref, 1)
        ln = np.sqrt(np.einsum("qmk,qmk->qm", D, D))
        off_p = np.abs(np.einsum("qmk,qk->qm", D, np.take_along_axis(N, ref, 1)[:, 0, :]))
        off_j = np.abs(np.einsum("qmk,qmk->qm", D, N))
        cut = self.tangent_cut
        keep = valid & ~((off_p > cut * ln) & (off_j > cut * ln))
        few = keep.sum(axis=1) < 6
        keep[few] = valid[few]
        return keep

    @staticmethod
    def _evaluate(q: np.ndarray, mu, e1, e2, nrm, coef, rho) -> tuple[np.ndarray, np.ndarray]:
        """Perpendicular-to-the-plane projection of ``q`` onto fitted quadrics,
        and the unit quadric normal there.  Beyond the fit's radius ``rho``
        the quadric is held at its value on that circle (the surface goes
        on level): extrapolated, a quadric fitted across a sharp edge
        (a thin plate's rim) put junctions 25 units off a plate 1 thick."""
        dq = q - mu
        uq = np.einsum("qk,qk->q", dq, e1)
        vq = np.einsum("qk,qk->q", dq, e2)
        s = np.hypot(uq, vq)
        r = np.asarray(rho, np.float64).reshape(-1)
        shrink = np.where(s > r, r / np.maximum(s, 1e-300), 1.0)
        uc, vc = uq * shrink, vq * shrink
        a, b, c, d, e, f = coef.T
        zq = a * uc * uc + b * uc * vc + c * vc * vc + d * uc + e * vc + f
        gu, gv = 2 * a * uc + b * vc + d, b * uc + 2 * c * vc + e
        # level beyond the circle: no slope along the way out
        out = s > r
        if out.any():
            radial_u, radial_v = uc / np.maximum(r, 1e-300), vc / np.maximum(r, 1e-300)
            g_rad = gu * radial_u + gv * radial_v
            gu = np.where(out, gu - g_rad * radial_u, gu)
            gv = np.where(out, gv - g_rad * radial_v, gv)
        n = nrm - gu[:, None] * e1 - gv[:, None] * e2
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        return mu + uq[:, None] * e1 + vq[:, None] * e2 + zq[:, None] * nrm, n

    def project(self, queries: np.ndarray, allowed: np.ndarray | None = None, labels: np.ndarray | None = None, m: int = 16) -> np.ndarray:
        """Project ``queries (Q, 3)`` onto a weighted local quadric fit of their
        nearest input points; with ``allowed (Q, A)`` patch ids (-1 padded) and
        the point ``labels``, only points of those patches take part (so a
        thin part's other side is never used)."""
        q = np.asarray(queries, np.float64)
        if q.shape[0] == 0:
            return q.copy()
        return self._evaluate(q, *self._fit(q, allowed, labels, m))[0]

    def project_with_normals(self, queries: np.ndarray, hint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fast projection for many repeated calls (mesh adaptation): onto the
        quadric fitted once at the input point nearest each query.  Returns
        points ``(Q, 3)``, unit normals ``(Q, 3)`` and the input point used
        ``(Q,)``; pass that back as ``hint`` to skip the nearest-point search
        while the queries move by much less than the sample spacing."""
        q = np.asarray(queries, np.float64)
        idx = self.nearest(q) if hint is None else hint
        t = self.fit_rows(idx)
        return (*self._evaluate(q, t[:, 0:3], t[:, 3:6], t[:, 6:9], t[:, 9:12], t[:, 12:18], t[:, 18]), idx)

    def nearest(self, queries: np.ndarray) -> np.ndarray:
        """Index ``(Q,)`` of the input point nearest each query ``(Q, 3)``:
        from :class:`SampleGrid` on the device for :data:`NEAREST_DEVICE_MIN`
        queries or more (where the device has float64), else, and where the
        grid cannot tell, from the KD-tree."""
        q = np.asarray(queries, np.float64)
        grid = self._sample_grid() if len(q) >= NEAREST_DEVICE_MIN else None
        if grid is None:
            return self.tree.query(q, workers=_workers(len(q), 1))[1]
        out = grid.query(q)
        ask = np.flatnonzero(out < 0)
        if ask.size:
            out[ask] = self.tree.query(q[ask], workers=_workers(ask.size, 1))[1]
        return out

    def _sample_grid(self) -> "SampleGrid | None":
        """The samples' :class:`SampleGrid`, built on first use (None: the
        KD-tree alone, ``nearest_kernel`` off or no float64 on the device)."""
        if self._grid is None:
            from . import device as _device

            dev = _device.get_device(self.device)
            # (spacing: the median distance of the 16 nearest, about 3 nearest-neighbour distances)
            self._grid = SampleGrid(self.points, 0.5 * float(np.median(self.spacing)), dev) if dev.has_fp64 else False
        return self._grid if self.nearest_kernel and self._grid is not False else None

    def fit_rows(self, idx: np.ndarray) -> np.ndarray:
        """Quadric fits ``(Q, 19)`` at input points ``idx``: centre, e1, e2,
        normal, the six coefficients and the radius of :meth:`_fit` (fitted on first use)."""
        if self._fits is None:
            # rows are fitted on first use: the nodes visit only a fraction of the samples
            self._fits = np.zeros((self.points.shape[0], 19))
            self._fitted = np.zeros(self.points.shape[0], bool)
        missing = unique1d(idx[~self._fitted[idx]])
        if missing.size and self.fit_kernel:
            # (bunny points, K = 800: the 5,365 fits of an adaptation, in its 34
            # calls, 27-35 -> 13-18 ms here)
            nb = self._knn[missing, : min(16, self._knn.shape[1])]
            self._fits[missing] = fit_quadrics(self.points, self.normals, self.points[missing], nb, np.ones(nb.shape, bool), 16, self.tangent_cut,
                                               self.device, self._resident)
        elif missing.size:
            self._fits[missing] = np.concatenate(self._fit(self.points[missing], None, None, 16), axis=1)
        # (a row's fit is its own work-item's: the same fit in any batch)
        self._fitted[missing] = True
        return self._fits[idx]


def subdivide_midpoints(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat 1-to-4 subdivision: vertices ``(V + E, 3)`` (the input's first,
    then one at each edge's mid-point) and faces ``(4F, 3)`` with the input's
    winding; the surface is unchanged."""
    from .topology import edges_of

    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    e, _, fe = edges_of(f)
    mid = v.shape[0] + fe  # (F, 3): the new vertex on edge (corner t, corner t + 1)
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
    out = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return np.concatenate([v, 0.5 * (v[e[:, 0]] + v[e[:, 1]])]), out


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points ``(M, 3)`` to ``p (M, 3)`` on triangles ``(a, b, c)``
    (each ``(M, 3)``): Ericson's region test (Real-Time Collision Detection,
    5.1.5), as ``kernels/project_mesh.cl`` does it; a degenerate triangle
    that no region catches gives ``a``."""
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    dot = lambda u, w: np.einsum("ij,ij->i", u, w)
    d1, d2, d3, d4, d5, d6 = dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    s = va + vb + vc
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab, t_ac, t_bc = d1 / (d1 - d3), d2 / (d2 - d6), (d4 - d3) / ((d4 - d3) + (d5 - d6))
        v_in, w_in = vb / s, vc / s
        out = a + v_in[:, None] * ab + w_in[:, None] * ac
    conds = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
        ~(s > 0),
    ]
    region = np.select(conds, np.arange(len(conds)), default=len(conds))
    picks = [a, b, a + t_ab[:, None] * ab, c, a + t_ac[:, None] * ac, b + t_bc[:, None] * (c - b), a]
    for r, val in enumerate(picks):
        m = region == r
        out[m] = val[m]
    return out


class MeshSurface(Surface):
    """The surface of a dense input mesh."""

    is_mesh = True

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, _edges: tuple | None = None):
        from .topology import edges_of

        self.points = np.asarray(vertices, np.float64)
        self.faces = np.asarray(faces, np.int64)
        self.normals = np.asarray(normals, np.float64)
        # (_edges: edges_of(faces) already known, from restrict)
        e, c, self._corner_edges = edges_of(self.faces) if _edges is None else _edges
        self.edges = e
        self._on_border = np.zeros(self.points.shape[0], bool)
        self._on_border[e[c == 1].reshape(-1)] = True
        self._edge_faces = c
        self._scene = None
        self._triangles: tuple | None = None

    @functools.cached_property
    def shape(self) -> tuple[int, int, int] | None:
        """Genus, boundary loops and components of the input mesh (None where
        an edge has more than two faces), counted once."""
        from .topology import surface_shape

        return surface_shape(self.faces, (self.edges, self._edge_faces))

    @functools.cached_property
    def tree(self) -> cKDTree:
        """A KD-tree of the vertices, built on first use and kept: the dual's
        hole tests ask one in every topology round (bunny mesh, K = 61: 8
        rounds an estimate, 9 ms each to build)."""
        return cKDTree(self.points)

    def border(self, idx: np.ndarray) -> np.ndarray:
        """``(m,) bool``: points ``idx (m,)`` on a border edge of the input mesh."""
        return self._on_border[np.asarray(idx, np.int64)]

    def border_line(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The line of the border edge closest to each query (at the border
        vertex nearest it): a point on it and its unit direction ``(Q, 3)``
        each; NaN where the mesh has no border."""
        c, edge = self._closest_on_border(queries)
        d = np.full(c.shape, np.nan)
        ok = edge >= 0
        if ok.any():
            be = self._border_tree[3]
            a, b = self.points[be[edge[ok], 0]], self.points[be[edge[ok], 1]]
            d[ok] = (b - a) / np.maximum(np.linalg.norm(b - a, axis=1, keepdims=True), 1e-300)
        return c, d

    def border_project(self, queries: np.ndarray) -> np.ndarray:
        """Closest points ``(Q, 3)`` on the border edges at the border vertex
        nearest each query (NaN where the mesh has no border)."""
        return self._closest_on_border(queries)[0]

    def _closest_on_border(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`border_project`'s points ``(Q, 3)`` and the border edge
        (a row of the border edges) each lies on ``(Q,)`` (-1: none)."""
        q = np.asarray(queries, np.float64)
        out = np.full(q.shape, np.nan)
        edge = np.full(len(q), -1, np.int64)
        be = self.edges[self._edge_faces == 1]
        if q.shape[0] == 0 or be.size == 0:
            return out, edge
        if getattr(self, "_border_tree", None) is None:
            from scipy.spatial import cKDTree

            bv = np.unique(be)
            # each border vertex's (at most two) border edges
            two = np.full((self.points.shape[0], 2), -1, np.int64)
            ends = be.reshape(-1)
            order = np.argsort(ends, kind="stable")
            se = ends[order]
            first = np.r_[True, se[1:] != se[:-1]]
            two[se[first], 0] = order[first] // 2
            rank = np.arange(se.size) - np.maximum.accumulate(np.where(first, np.arange(se.size), 0))
            two[se[rank == 1], 1] = order[rank == 1] // 2
            self._border_tree = (cKDTree(self.points[bv]), bv, two, be)
        tree, bv, two, be = self._border_tree
        v = bv[tree.query(q)[1]]
        best = np.full(len(q), np.inf)
        for col in (0, 1):
            ed = two[v, col]
            ok = ed >= 0
            a, b = self.points[be[ed[ok], 0]], self.points[be[ed[ok], 1]]
            d = b - a
            t = np.clip(np.einsum("ij,ij->i", q[ok] - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
            c = a + t[:, None] * d
            dist = np.linalg.norm(c - q[ok], axis=1)
            rows = np.flatnonzero(ok)
            better = dist < best[rows]
            out[rows[better]] = c[better]
            best[rows[better]] = dist[better]
            edge[rows[better]] = ed[ok][better]
        return out, edge

    def restrict(self, keep: np.ndarray) -> "MeshSurface":
        remap = np.full(self.points.shape[0], -1, np.int64)
        remap[keep] = np.arange(int(keep.sum()))
        f = remap[self.faces]
        whole = (f >= 0).all(axis=1)
        # the kept faces' edges, from this mesh's: the renumbering keeps the
        # vertices' order, so the pairs stay sorted, as edges_of(f) gives
        # them (bunny mesh, 1,113 vertices dropped: 27 -> 9 ms)
        ce = self._corner_edges[whole]
        present = np.zeros(self.edges.shape[0], bool)
        present[ce.reshape(-1)] = True
        inv = (np.cumsum(present) - 1)[ce]
        used = np.flatnonzero(present)
        edges = (remap[self.edges[used]], np.bincount(inv.reshape(-1), minlength=used.size), inv)
        return MeshSurface(self.points[keep], f[whole], self.normals[keep], _edges=edges)

    def project(self, queries: np.ndarray, allowed: np.ndarray | None = None, labels: np.ndarray | None = None) -> np.ndarray:
        """Closest points on the input mesh to ``queries (Q, 3)``."""
        q = np.asarray(queries, np.float64)
        if q.shape[0] == 0:
            return q.copy()
        return self.project_with_normals(q)[0]

    def _closest(self, q: np.ndarray) -> dict:
        import open3d as o3d

        if self._scene is None:
            self._scene = o3d.t.geometry.RaycastingScene()
            self._scene.add_triangles(
                o3d.core.Tensor(self.points.astype(np.float32)), o3d.core.Tensor(self.faces.astype(np.uint32))
            )
        return self._scene.compute_closest_points(o3d.core.Tensor(np.asarray(q, np.float32)))

    def project_with_normals(self, queries: np.ndarray, hint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, None]:
        """Closest points on the input mesh ``(Q, 3)`` and the normals of the
        triangles they lie on ``(Q, 3)`` (``hint`` is not needed here)."""
        res = self._closest(np.asarray(queries, np.float64))
        return res["points"].numpy().astype(np.float64), res["primitive_normals"].numpy().astype(np.float64), None

    def closest_vertices(self, queries: np.ndarray) -> np.ndarray:
        """Index ``(Q,)`` of the corner nearest each query ``(Q, 3)`` of the
        input triangle closest to it."""
        q = np.asarray(queries, np.float64)
        res = self._closest(q)
        corners = self.faces[res["primitive_ids"].numpy().astype(np.int64)]
        p = res["points"].numpy().astype(np.float64)
        return corners[np.arange(len(q)), ((self.points[corners] - p[:, None, :]) ** 2).sum(axis=2).argmin(axis=1)]

    def triangle_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Unit face normals ``(T, 3)`` (by the faces' winding; a degenerate
        face takes its corners' mean vertex normal), the vertex -> face CSR
        (``ptr (V + 1,)``, ``idx``) in face order and the faces ``(T, 3)``,
        for the device projection; computed once per surface."""
        if self._triangles is not None:
            return self._triangles
        v, f = self.points, self.faces
        p = np.take(v, f, axis=0)
        fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        ln = np.sqrt(np.einsum("ij,ij->i", fn, fn))
        flat = ln <= 1e-12 * max(float(ln.max(initial=0.0)), 1e-300)
        fn[flat] = self.normals[f[flat]].sum(axis=1)
        ln[flat] = np.sqrt(np.einsum("ij,ij->i", fn[flat], fn[flat]))
        fn /= np.maximum(ln, 1e-300)[:, None]
        corners = f.reshape(-1)
        # a sparse matrix's counting sort: the faces of each vertex in face
        # order, as a stable argsort gives them; the table of the bunny mesh
        # took 35 ms, 16 now
        nf = f.shape[0]
        csr = coo_matrix((np.repeat(np.arange(nf, dtype=np.int64), 3), (corners, np.arange(3 * nf))), shape=(v.shape[0], 3 * nf)).tocsr()
        idx = csr.data.astype(np.int64)
        ptr = csr.indptr.astype(np.int64)
        self._triangles = (fn, ptr, idx, f)
        return self._triangles
