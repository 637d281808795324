"""Stage 1: the LBG Voronoi partition (paper §III-A) with the OpenCL assignment kernel.

Splitting initialisation: from one centroid, the patches of largest squared
error are split in two and refined, until exactly ``k`` non-empty patches
exist.  Schedule (so the whole run costs a small multiple of one O(nK)
assignment pass instead of O(nK^2)):

* every round splits up to as many patches as exist (the number of patches
  at most doubles), the ones of largest error first;
* each split is refined locally by 2-means on the split patch's own points
  (O(n) per round, NumPy);
* one global Lloyd pass (OpenCL assignment + NumPy centroid update) closes
  each round;
* at ``k`` patches, global Lloyd passes run until the relative drop of the
  inertia is below ``tol`` (or ``max_iter`` passes).

Work is done in float32 on coordinates centred on the bounding box and
scaled into [-1, 1]; centroids, errors and the inertia are kept in float64.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field

import numpy as np

from . import device as _device
from . import progress
from .validate import MIN_POINTS_PER_PATCH, as_points, check_k

_FMAX = np.finfo(np.float32).max


@dataclass
class Partition:
    """Result of :func:`partition`.

    labels: ``(n,) int32`` patch of each point; centroids: ``(k, 3) float64``
    (input units); inertia: sum of squared point-centroid distances (input
    units squared); history: inertia after each final Lloyd pass; timings:
    seconds per phase.
    """

    labels: np.ndarray
    centroids: np.ndarray
    inertia: float
    history: list[float] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    device: str = ""

    @property
    def k(self) -> int:
        return int(self.centroids.shape[0])


#: The pruned pass (``assign_pruned``) runs from this many centroids, where a
#: full pass scores :data:`PRUNE_MIN_PAIRS` pairs; below, its fixed costs
#: outweigh the pairs it saves (bunny points: 0.75 against 0.88 ms at k =
#: 200, 1.2 against 2.0 at 800, 1.4 against 3.0 at 1,500; rocker arm, 10,044
#: points: no faster up to k = 600).
PRUNE_MIN_K = 256
PRUNE_MIN_PAIRS = 1e7


class Assigner:
    """Nearest-centroid assignment of a fixed point set on one device.

    The points are uploaded once, as -2x in float16-lane structure-of-arrays
    layout; :meth:`__call__` takes ``(k, 3)`` centroids in the same frame and
    returns ``(n,) int32`` labels.  Given ``hint`` labels (the last pass's)
    and from :data:`PRUNE_MIN_K` centroids, each work-item's points are
    scored against the centroids that can be the nearest of any of them
    only (from their bounding sphere and their hints' distances: points in
    a space-filling order, as the pipeline keeps them, make it small), with
    the labels of scoring all of them, bit for bit.
    """

    def __init__(self, points32: np.ndarray, device: "_device.Device"):
        self.dev = device
        self.n = int(points32.shape[0])
        lanes = _device.ASSIGN_LANES
        block = lanes * device.local_size("assign_nearest")
        self.n_pad = -(-self.n // block) * block
        soa = np.zeros((3, self.n_pad), np.float32)
        soa[:, : self.n] = -2.0 * points32.T
        # padded points are copies of point 0 so they stay finite; they are cut off
        soa[:, self.n :] = soa[:, :1]
        self._bufs = [device.to_device(soa[i]) for i in range(3)]
        self._labels = device.empty(4 * self.n_pad)
        self._scores = device.empty(4 * self.n_pad)
        self._kernel = device.kernel("assign", "assign_nearest", (f"-DLANES={lanes}",))
        self._cent_buf = None
        self._cent_cap = 0
        self._out = np.empty(self.n_pad, np.int32)
        self._points32 = points32
        self._spheres = None  # (made by the first pruned pass)
        self._x_max = 0.0
        self._soa_bufs: list = []
        self._soa_cap = 0
        self._hint_buf = None
        self._hint = np.zeros(self.n_pad, np.int32)
        #: whether the last call ran the pruned pass
        self.pruned = False

    def _make_spheres(self) -> None:
        """Each work-item's bounding sphere, of its real points (rounded up), on the device."""
        lanes = _device.ASSIGN_LANES
        x = self._points32.astype(np.float64)
        starts = np.arange(0, self.n, lanes)
        lo, hi = np.minimum.reduceat(x, starts, axis=0), np.maximum.reduceat(x, starts, axis=0)
        centre = (0.5 * (lo + hi)).astype(np.float32).astype(np.float64)
        item = np.arange(self.n) // lanes
        radius = np.sqrt(np.maximum.reduceat(((x - centre[item]) ** 2).sum(axis=1), starts))
        sph = np.zeros((self.n_pad // lanes, 4), np.float32)
        sph[:, :3] = x[0] if self.n else 0.0
        sph[: starts.size, :3] = centre
        sph[: starts.size, 3] = radius * (1.0 + 1e-6) + 1e-7
        self._spheres = self.dev.to_device(sph)
        self._x_max = float(np.sqrt((x * x).sum(axis=1).max())) if self.n else 0.0

    def __call__(self, centroids: np.ndarray, hint: np.ndarray | None = None) -> np.ndarray:
        """Labels ``(n,) int32`` of the nearest of ``centroids (k, 3)``;
        ``hint (n,)``: a centroid per point (any; the nearest, or near it, prunes most)."""
        k = centroids.shape[0]
        kp = -(-k // 4) * 4
        c4 = np.zeros((kp, 4), np.float32)
        c4[:, 3] = _FMAX
        c32 = centroids.astype(np.float32)
        c4[:k, :3] = c32
        c4[:k, 3] = (c32.astype(np.float64) ** 2).sum(axis=1)
        if kp > self._cent_cap:
            self._cent_buf = self.dev.empty(c4.nbytes)
            self._cent_cap = kp
        self.dev.write(self._cent_buf, c4)
        lanes = _device.ASSIGN_LANES
        self.pruned = hint is not None and k >= PRUNE_MIN_K and self.n * k >= PRUNE_MIN_PAIRS
        if not self.pruned:
            self.dev.run(self._kernel, "assign_nearest", self.n_pad // lanes, *self._bufs, self._cent_buf, np.int32(kp), self._labels, self._scores)
        else:
            chunks = -(-k // lanes)
            if chunks * lanes > self._soa_cap:
                self._soa_cap = chunks * lanes
                self._soa_bufs = [self.dev.empty(4 * self._soa_cap) for _ in range(3)]
            # (padding centroids far off: never within reach)
            cs = np.full((3, chunks * lanes), 1e18, np.float32)
            cs[:, :k] = c32.T
            for d in range(3):
                self.dev.write(self._soa_bufs[d], cs[d])
            if self._spheres is None:
                self._make_spheres()
            c_max = float(np.sqrt((c32.astype(np.float64) ** 2).sum(axis=1).max()))
            # a score's error: |c|^2 rounded and three FMAs, each within half an
            # ulp of at most |c|^2 + 2 |x| |c|, taken three times over; two
            # distances that close in square may come out in either order
            err = 3.0 * 4.0 * (c_max * c_max + 2.0 * self._x_max * c_max) * 2.0**-24
            self._hint[: self.n] = np.clip(hint, 0, k - 1)
            if self._hint_buf is None:
                self._hint_buf = self.dev.empty(self._hint.nbytes)
            self.dev.write(self._hint_buf, self._hint)
            kern = self.dev.kernel("assign", "assign_pruned", (f"-DLANES={lanes}",))
            self.dev.run(kern, "assign_pruned", self.n_pad // lanes, *self._bufs, self._spheres, self._cent_buf, *self._soa_bufs, np.int32(chunks),
                         np.float32(np.sqrt(2.0 * err) * 1.01), self._hint_buf, self._labels, self._scores)
        self.dev.read(self._labels, self._out)
        return self._out[: self.n].copy()


#: Candidates per point in a local Lloyd pass (``kernels/assign_local.cl``).
LOCAL_CANDIDATES = 16
#: Local passes are used where one full pass would score this many
#: point-centroid pairs (10^6 points and K = 500); below it the O(nK) kernel
#: is fast enough and the results stay those of the full assignment.
LOCAL_MIN_PAIRS = 5e8


class LocalAssigner:
    """Exact nearest-centroid assignment that scores each point against the
    :data:`LOCAL_CANDIDATES` centroids nearest its current one only (OpenCL),
    then re-assigns the points the kernel cannot prove right with a KD-tree
    over the centroids.  O(n C) instead of O(n K) per pass."""

    def __init__(self, points32: np.ndarray, device: "_device.Device", candidates: int = LOCAL_CANDIDATES):
        self.dev = device
        self.C = int(candidates)
        self.n = int(points32.shape[0])
        ls = device.local_size("assign_candidates")
        self.n_pad = -(-self.n // ls) * ls
        cols = np.empty((3, self.n_pad), np.float32)
        cols[:, : self.n] = points32.T
        cols[:, self.n :] = cols[:, :1]
        self._x64 = points32.astype(np.float64)
        self._bufs = [device.to_device(cols[i]) for i in range(3)]
        self._lab_in = device.empty(4 * self.n_pad)
        self._lab_out = device.empty(4 * self.n_pad)
        self._unsure = device.empty(4 * self.n_pad)
        self._kernel = device.kernel("assign_local", "assign_candidates")
        self._in = np.zeros(self.n_pad, np.int32)
        self._out = np.empty(self.n_pad, np.int32)
        self._flag = np.empty(self.n_pad, np.int32)
        #: points re-assigned on the host in the last call
        self.unsure = 0
        self._tree = None  # the KD-tree of the last call's centroids, for the re-assignment

    def __call__(self, centroids: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """centroids ``(k, 3)`` (scaled frame), current labels ``(n,)`` -> ``(n,) int32``."""
        out, flag = self.raw(centroids, labels)
        idx = np.flatnonzero(flag)
        self.unsure = int(idx.size)
        if idx.size:
            out[idx] = self._tree.query(self._x64[idx])[1]
        return out

    def raw(self, centroids: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's best candidate ``(n,) int32`` and unsure flags ``(n,) bool``."""
        self._tree, cand, radius = candidate_tables(centroids, self.C)
        c4 = np.empty((centroids.shape[0], 4), np.float32)
        c4[:, :3] = centroids
        c4[:, 3] = np.minimum(radius, np.finfo(np.float32).max)
        self._in[: self.n] = labels
        self._in[self.n :] = self._in[0]
        cand_buf = self.dev.to_device(cand.reshape(-1))
        cent_buf = self.dev.to_device(c4)
        self.dev.write(self._lab_in, self._in)
        self.dev.run(self._kernel, "assign_candidates", self.n_pad, *self._bufs, self._lab_in, cand_buf, np.int32(self.C), cent_buf, self._lab_out, self._unsure)
        self.dev.read(self._lab_out, self._out)
        self.dev.read(self._unsure, self._flag)
        return self._out[: self.n].copy(), self._flag[: self.n] != 0


def candidate_tables(centroids: np.ndarray, candidates: int = LOCAL_CANDIDATES) -> tuple[object, np.ndarray, np.ndarray]:
    """KD-tree of ``centroids (k, 3)``, the ``candidates`` nearest centroids of
    each ``(k, C) int32`` (itself first, -1 padded where k < C) and the
    distance from each to its nearest non-candidate ``(k,)`` (inf if none)."""
    from scipy.spatial import cKDTree

    k, C = centroids.shape[0], int(candidates)
    tree = cKDTree(centroids)
    q = min(C + 1, k)
    # (threads pay from a few thousand centroids: 10,000 x 17, 33 -> 19 ms)
    dd, nn = tree.query(centroids, q, workers=-1 if k * q >= 20000 else 1)
    dd, nn = dd.reshape(k, -1), nn.reshape(k, -1)
    cand = np.full((k, C), -1, np.int32)
    cand[:, : min(C, q)] = nn[:, :C]
    radius = dd[:, C] if k > C else np.full(k, np.inf)
    return tree, cand, radius


def assign_candidates_reference(points: np.ndarray, labels: np.ndarray, centroids: np.ndarray, candidates: int = LOCAL_CANDIDATES) -> tuple[np.ndarray, np.ndarray]:
    """NumPy float64 reference of ``kernels/assign_local.cl``: points ``(n, 3)``,
    current labels ``(n,)``, centroids ``(k, 3)`` -> best candidate ``(n,) int32``
    and the unsure flags ``(n,) bool`` (before the host's exact re-assignment)."""
    x = np.asarray(points, np.float64)
    c = np.asarray(centroids, np.float64)
    _, cand_k, radius = candidate_tables(c, candidates)
    cand = cand_k[labels]
    d = np.where(cand >= 0, ((x[:, None, :] - c[np.maximum(cand, 0)]) ** 2).sum(axis=2), np.inf)
    best = np.argmin(d, axis=1)
    da = np.linalg.norm(x - c[labels], axis=1)
    unsure = ~(np.sqrt(d[np.arange(len(x)), best]) <= radius[labels] - da - 1e-5)
    return cand[np.arange(len(x)), best].astype(np.int32), unsure


def assign_nearest(points: np.ndarray, centroids: np.ndarray, device: "_device.Device | str | None" = None) -> np.ndarray:
    """Index of the nearest centroid for each point, on OpenCL.

    points ``(n, 3)``, centroids ``(k, 3)`` (same units) -> ``(n,) int32``.
    Coordinates are centred and scaled before the float32 kernel runs.
    """
    pts = as_points(points)
    cents = as_points(centroids, "centroids")
    centre, scale = _frame(pts)
    dev = _device.get_device(device)
    return Assigner(((pts - centre) / scale).astype(np.float32), dev)((cents - centre) / scale)


def assign_nearest_reference(points: np.ndarray, centroids: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """NumPy float64 brute-force reference of :func:`assign_nearest`."""
    pts = np.asarray(points, np.float64)
    cents = np.asarray(centroids, np.float64)
    out = np.empty(pts.shape[0], np.int32)
    for s in range(0, pts.shape[0], chunk):
        d = ((pts[s : s + chunk, None, :] - cents[None, :, :]) ** 2).sum(axis=2)
        out[s : s + chunk] = np.argmin(d, axis=1)
    return out


def _frame(points: np.ndarray) -> tuple[np.ndarray, float]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    scale = float(np.max(hi - lo)) * 0.5
    return centre, (scale if scale > 0 else 1.0)


class _Cloud:
    """Scaled points with the per-point terms the O(n) NumPy steps reuse."""

    def __init__(self, x: np.ndarray):
        self.x = x
        self.cols = [np.ascontiguousarray(x[:, d]) for d in range(3)]
        self.sq = self.cols[0] ** 2 + self.cols[1] ** 2 + self.cols[2] ** 2


def _centroids(cl: _Cloud, labels: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Patch means ``(k, 3)``, point counts ``(k,)`` and squared errors ``(k,)``.

    The error uses sum|x|^2 - count |c|^2 (one bincount instead of a gather);
    in the [-1, 1] frame that loses about 3 of float64's 16 digits.
    """
    counts = np.bincount(labels, minlength=k).astype(np.float64)
    c = np.empty((k, 3))
    for d in range(3):
        c[:, d] = np.bincount(labels, weights=cl.cols[d], minlength=k)
    with np.errstate(invalid="ignore", divide="ignore"):
        c /= counts[:, None]
    ok = counts > 0
    sse = np.bincount(labels, weights=cl.sq, minlength=k)
    sse[ok] -= counts[ok] * (c[ok] ** 2).sum(axis=1)
    np.maximum(sse, 0.0, out=sse)
    return c, counts, sse


def _principal_axes(cl: _Cloud, labels: np.ndarray, c: np.ndarray, which: np.ndarray) -> np.ndarray:
    """Unit principal axis of each patch in ``which`` -> ``(len(which), 3)``."""
    k = c.shape[0]
    slot = np.full(k, -1, np.int64)
    slot[which] = np.arange(which.size)
    s = slot[labels]
    m = s >= 0
    ss = s[m]
    # (1-D gathers from contiguous columns: a third of the 2-D fancy index's time)
    cw = c[which]
    xl = [cl.cols[d][m] - np.take(np.ascontiguousarray(cw[:, d]), ss) for d in range(3)]
    cov = np.empty((which.size, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            v = np.bincount(ss, weights=xl[a] * xl[b], minlength=which.size)
            cov[:, a, b] = v
            cov[:, b, a] = v
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 2]


class _SplitKernels:
    """:func:`_split` on the device (``kernels/split.cl``): the points of the
    patches to split grouped by patch (a stable sort: each group in the
    points' order, that of np.bincount's sums), uploaded once for both
    kernels (10^6 points at K = 10,000: the 14 splits 3.5 -> 0.7 s; the
    bunny at K = 807: the partition 149 -> 107 ms)."""

    def __init__(self, dev: "_device.Device", cl: _Cloud, labels: np.ndarray, slot: np.ndarray, m: int):
        self.dev, self.m = dev, m
        s = slot[labels]
        idx = np.flatnonzero(s >= 0)
        ss = s[idx]
        # (a radix sort where the slots fit 16 bits: 10^6 points, 9 against 110 ms)
        order = np.argsort(ss.astype(np.uint16) if m <= 65536 else ss, kind="stable")
        self.at = idx[order]
        self.slot = ss[order]
        start = np.r_[0, np.cumsum(np.bincount(ss, minlength=m))].astype(np.int64)
        self.bufs = [dev.to_device(cl.cols[d][self.at]) for d in range(3)]
        self.start_buf = dev.to_device(start)
        self.items = -(-m // dev.local_size("two_means")) * dev.local_size("two_means")

    def axes(self, c: np.ndarray) -> np.ndarray:
        """Unit principal axis ``(m, 3)`` of each patch about its centroid ``c (m, 3)``."""
        out = self.dev.empty(8 * 6 * self.m)
        self.dev.run(self.dev.kernel("split", "patch_covariance"), "patch_covariance", self.items, *self.bufs, self.start_buf,
                     self.dev.to_device(np.ascontiguousarray(c, np.float64)), np.int32(self.m), out)
        v = self.dev.read(out, np.empty((self.m, 6)))
        cov = v[:, [0, 1, 2, 1, 3, 4, 2, 4, 5]].reshape(-1, 3, 3)
        _, vecs = np.linalg.eigh(cov)
        return vecs[:, :, 2]

    def two_means(self, labels: np.ndarray, c: np.ndarray, cand: np.ndarray, new_ids: np.ndarray, iters: int) -> np.ndarray:
        """The 2-means between ``c[cand]`` and ``c[new_ids]`` (updated in ``c``); the new labels."""
        if iters <= 0:
            return labels.copy()
        dev = self.dev
        ca = dev.to_device(np.ascontiguousarray(c[cand]))
        cb = dev.to_device(np.ascontiguousarray(c[new_ids]))
        to_b = dev.empty(max(1, self.at.size))
        dev.run(dev.kernel("split", "two_means"), "two_means", self.items, *self.bufs, self.start_buf, ca, cb, np.int32(self.m), np.int32(iters), to_b)
        c[cand] = dev.read(ca, np.empty((self.m, 3)))
        c[new_ids] = dev.read(cb, np.empty((self.m, 3)))
        flag = dev.read(to_b, np.empty(max(1, self.at.size), np.uint8))[: self.at.size]
        lab = labels.copy()
        lab[self.at] = np.where(flag != 0, new_ids[self.slot], cand[self.slot])
        return lab


def _split(
    cl: _Cloud,
    labels: np.ndarray,
    c: np.ndarray,
    counts: np.ndarray,
    sse: np.ndarray,
    n_new: int,
    rng: np.random.Generator,
    local_iters: int = 4,
    device: "_device.Device | None" = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Split the ``n_new`` patches of largest error and refine each split by
    local 2-means; returns labels, centroids ``(k + made, 3)`` and ``made``
    (fewer than ``n_new`` only when no patch with non-zero error is left).
    On a ``device`` with float64 the principal axes and the 2-means run
    there (``kernels/split.cl``), with the same result bit for bit."""
    k = c.shape[0]
    order = np.argsort(-sse, kind="stable")
    cand = order[sse[order] > 0][:n_new]
    if cand.size == 0:
        return labels, c, 0
    slot = np.full(k, -1, np.int64)
    slot[cand] = np.arange(cand.size)
    kern = _SplitKernels(device, cl, labels, slot, cand.size) if device is not None and device.has_fp64 else None
    axes = _principal_axes(cl, labels, c, cand) if kern is None else kern.axes(c[cand])
    spread = np.sqrt(sse[cand] / counts[cand])
    # the paper's random perturbation, biased towards the principal axis so
    # that the local 2-means starts from a split that separates the patch
    rand = rng.normal(size=(cand.size, 3))
    rand /= np.linalg.norm(rand, axis=1, keepdims=True)
    direction = axes + 0.6 * rand
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    delta = direction * (spread * rng.uniform(0.3, 0.7, size=cand.size))[:, None]
    kn = k + cand.size
    new_ids = np.arange(k, kn)
    c = np.concatenate([c, c[cand] + delta])
    c[cand] -= delta
    if kern is not None:
        return kern.two_means(labels, c, cand, new_ids, local_iters), c, int(cand.size)
    s = slot[labels]
    idx = np.flatnonzero(s >= 0)
    ss = s[idx]
    xs = [cl.cols[d][idx] for d in range(3)]
    a_ids, b_ids = cand[ss], new_ids[ss]
    lab = labels.copy()
    for _ in range(local_iters):
        ca, cb = c[cand], c[new_ids]
        # |x-a|^2 - |x-b|^2 = 2 x.(b-a) + |a|^2 - |b|^2, per split then gathered
        w = 2.0 * (cb - ca)
        const = (ca * ca).sum(axis=1) - (cb * cb).sum(axis=1)
        wc = [np.ascontiguousarray(w[:, d]) for d in range(3)]
        diff = xs[0] * np.take(wc[0], ss) + xs[1] * np.take(wc[1], ss) + xs[2] * np.take(wc[2], ss) + np.take(const, ss)
        sub = np.where(diff > 0, b_ids, a_ids)
        lab[idx] = sub
        cnt = np.bincount(sub, minlength=kn)
        ok = cnt > 0
        for d in range(3):
            wsum = np.bincount(sub, weights=xs[d], minlength=kn)
            c[ok, d] = wsum[ok] / cnt[ok]
    return lab, c, int(cand.size)


def partition(
    points: np.ndarray,
    k: int,
    *,
    seed: int = 0,
    device: "_device.Device | str | None" = None,
    max_iter: int = 40,
    tol: float = 1e-4,
    min_points_per_patch: int = MIN_POINTS_PER_PATCH,
    local: bool | None = None,
) -> Partition:
    """LBG K-means partition of ``points`` ``(n, 3)`` into exactly ``k`` non-empty patches.

    Deterministic for a given ``seed`` on a given device.  ``max_iter`` and
    ``tol`` bound the final global Lloyd passes (stop when the relative
    inertia drop of a pass is at most ``tol``).  ``local``: Lloyd passes by
    :class:`LocalAssigner` (exact, O(n C)) instead of the O(nK) kernel; by
    default where a pass would score :data:`LOCAL_MIN_PAIRS` pairs.
    """
    pts = as_points(points)
    k = check_k(k, pts.shape[0], min_points_per_patch)
    return _lbg(pts, [k], seed, device, max_iter, tol, local)[0]


def partition_multires(
    points: np.ndarray,
    ks: "list[int] | tuple[int, ...]",
    *,
    seed: int = 0,
    device: "_device.Device | str | None" = None,
    max_iter: int = 40,
    tol: float = 1e-4,
    min_points_per_patch: int = MIN_POINTS_PER_PATCH,
) -> list[Partition]:
    """One partition per ``k`` of ``ks`` (returned in the order given) from a
    single splitting run: the split sequence stops at every requested ``k``,
    that level is refined by its own Lloyd passes, and splitting goes on from
    the refined level.  Timings of a level include everything before it."""
    pts = as_points(points)
    ks = [check_k(k, pts.shape[0], min_points_per_patch) for k in ks]
    if not ks:
        raise ValueError("ks is empty: give at least one number of patches")
    if len(set(ks)) != len(ks):
        raise ValueError(f"ks has repeated values: {list(ks)}")
    order = sorted(ks)
    parts = dict(zip(order, _lbg(pts, order, seed, device, max_iter, tol, None)))
    return [parts[k] for k in ks]


def _lbg(
    pts: np.ndarray,
    ks: list[int],
    seed: int,
    device: "_device.Device | str | None",
    max_iter: int,
    tol: float,
    local: bool | None,
) -> list[Partition]:
    """Splitting run through the increasing ``ks``; a refined partition per level."""
    t_start = time.perf_counter()
    n = pts.shape[0]
    dev = _device.get_device(device)
    rng = np.random.default_rng(seed)
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    centre, scale = _frame(pts)
    x32 = ((pts - centre) / scale).astype(np.float32)
    cl = _Cloud(x32.astype(np.float64))
    assigner = Assigner(x32, dev)
    use_local = local if local is not None else n * ks[-1] >= LOCAL_MIN_PAIRS
    near = LocalAssigner(x32, dev) if use_local else None
    timings["upload"] = time.perf_counter() - t0
    timings["unsure_points"] = 0.0

    labels = np.zeros(n, np.int64)
    c, counts, sse = _centroids(cl, labels, 1)
    t_split = t_lloyd = 0.0

    def assign(c: np.ndarray, prev: np.ndarray) -> np.ndarray:
        # every label is the nearest centroid either way; the local pass needs
        # the current labels and pays off only beyond a few dozen centroids
        if near is None or c.shape[0] <= 4 * near.C:
            return assigner(c, prev)
        lab = near(c, prev)
        timings["unsure_points"] += near.unsure
        return lab

    def lloyd(c: np.ndarray, prev: np.ndarray):
        kk = c.shape[0]
        for _ in range(8):
            lab = assign(c, prev)
            c2, cnt, err = _centroids(cl, lab, kk)
            empty = cnt == 0
            if not empty.any():
                return lab, c2, cnt, err
            c2[empty] = c[empty]
            c = _relocate_empty(cl, lab, c2, empty)
        raise RuntimeError(f"K-means kept producing empty patches at k={kk}")

    out: list[Partition] = []
    pb = progress.bar(ks[-1], "splitting", unit="patch")
    pb.update(1)
    for k in ks:
        while c.shape[0] < k:
            t0 = time.perf_counter()
            kc = c.shape[0]
            labels, c, made = _split(cl, labels, c, counts, sse, min(kc, k - kc), rng, device=dev)
            if made == 0:
                raise ValueError(f"k={k} is larger than the number of distinct points ({kc})")
            t_split += time.perf_counter() - t0
            t0 = time.perf_counter()
            labels, c, counts, sse = lloyd(c, labels)
            t_lloyd += time.perf_counter() - t0
            pb.update(made)

        t0 = time.perf_counter()
        history = [float(sse.sum())]
        lb = progress.bar(max_iter, f"Lloyd k={k}", unit="pass")
        for _ in range(max_iter):
            labels, c, counts, sse = lloyd(c, labels)
            history.append(float(sse.sum()))
            lb.update(1)
            if history[-2] - history[-1] <= tol * history[-2]:
                break
        lb.close()
        # final assignment step, so that every label is the nearest final centroid
        labels = assign(c, labels)
        for _ in range(8):
            if np.bincount(labels, minlength=k).min() > 0:
                break
            labels, c, counts, sse = lloyd(c, labels)
            labels = assign(c, labels)
        else:
            raise RuntimeError(f"K-means kept producing empty patches at k={k}")
        t_lloyd += time.perf_counter() - t0
        tm = dict(timings, split=t_split, lloyd=t_lloyd, lloyd_passes=float(len(history) - 1))

        cents = c * scale + centre
        d = pts - cents[labels]
        inertia = float(np.einsum("ij,ij->", d, d))
        tm["total"] = time.perf_counter() - t_start
        out.append(
            Partition(
                labels=labels.astype(np.int32),
                centroids=cents,
                inertia=inertia,
                history=[h * scale * scale for h in history] + [inertia],
                timings=tm,
                device=dev.info.label,
            )
        )
        if k == ks[-1]:
            pb.close()
        else:
            # the next level splits the refined one; its patch errors must match its labels
            c, counts, sse = _centroids(cl, labels, k)
    return out


def _relocate_empty(cl: _Cloud, labels: np.ndarray, c: np.ndarray, empty: np.ndarray) -> np.ndarray:
    """Centroids ``c`` with each empty one moved onto a point far from its own
    centroid (distinct locations), the usual K-means repair of an empty cluster."""
    x = cl.x
    d2 = ((x - c[labels]) ** 2).sum(axis=1)
    need = int(empty.sum())
    order = np.argsort(-d2, kind="stable")
    order = order[d2[order] > 0][: max(4 * need, 64)]
    _, first = np.unique(x[order], axis=0, return_index=True)
    picks = order[np.sort(first)][:need]
    if picks.size < need:
        n_distinct = np.unique(x, axis=0).shape[0]
        raise ValueError(f"k={c.shape[0]} is larger than the number of distinct points ({n_distinct})")
    c = c.copy()
    c[np.flatnonzero(empty)] = x[picks]
    return c


def refine(
    points: np.ndarray,
    part: Partition,
    patches: np.ndarray,
    *,
    seed: int = 0,
    device: "_device.Device | str | None" = None,
    max_iter: int = 10,
    tol: float = 1e-4,
) -> Partition:
    """``part`` with each of ``patches`` split in two (local 2-means along its
    principal axis), then global Lloyd passes to convergence: the local
    re-clustering the topology stage asks for where patches are too coarse
    for the surface (a thin part narrower than a patch).  The rest of the
    partition is already converged, so a few passes (``max_iter``) suffice."""
    lo = _Local(points, part, device, seed + 7919 * (part.k + 1))
    c, counts, sse = _centroids(lo.cl, lo.labels, part.k)
    chosen = np.zeros(part.k, bool)
    chosen[np.asarray(patches, np.int64)] = True
    chosen &= counts >= 2 * MIN_POINTS_PER_PATCH
    if not chosen.any():
        return part
    labels, c, made = _split(lo.cl, lo.labels, c, counts, np.where(chosen, sse, 0.0), int(chosen.sum()), lo.rng, device=lo.dev)
    return lo.lloyd(labels, c, max_iter, tol)


def reseed(
    points: np.ndarray,
    part: Partition,
    patches: np.ndarray,
    *,
    seed: int = 0,
    device: "_device.Device | str | None" = None,
    max_iter: int = 10,
    tol: float = 1e-4,
) -> Partition:
    """``part`` with the centroid of each of ``patches`` moved onto one of its
    own points (drawn by ``seed``), then global Lloyd passes to convergence:
    the same number of patches, laid out anew round them.  The local
    re-clustering where patches are too small for :func:`refine` to split
    (under 2 x :data:`MIN_POINTS_PER_PATCH` points) and the mesh left a
    face turned over there (bun000 at K = 2,172: 18 points a patch, one
    face against the data, none after one round).  Returns ``part`` itself
    where the labels come out the same."""
    lo = _Local(points, part, device, seed + 104729 * (part.k + 1))
    c, counts, _ = _centroids(lo.cl, lo.labels, part.k)
    which = np.unique(np.asarray(patches, np.int64))
    which = which[counts[which] > 0]
    if which.size == 0:
        return part
    # one random member of each patch: grouped by patch, a uniform pick per group
    order = np.argsort(lo.labels, kind="stable")
    start = np.r_[0, np.cumsum(counts.astype(np.int64))[:-1]]
    pick = order[start[which] + (lo.rng.random(which.size) * counts[which]).astype(np.int64)]
    c[which] = lo.cl.x[pick]
    out = lo.lloyd(lo.labels, c, max_iter, tol)
    return part if out is part or np.array_equal(out.labels, part.labels) else out


class _Frame:
    """A point set in the ``[-1, 1]`` frame on one device: its frame, its
    :class:`_Cloud` and its :class:`Assigner` (and :class:`LocalAssigner`,
    made where first needed)."""

    def __init__(self, pts: np.ndarray, dev: "_device.Device"):
        self.pts = pts
        self.dev = dev
        self.centre, self.scale = _frame(pts)
        self.x32 = ((pts - self.centre) / self.scale).astype(np.float32)
        self.cl = _Cloud(self.x32.astype(np.float64))
        self.assigner = Assigner(self.x32, dev)
        self.near: LocalAssigner | None = None


#: The :class:`_Frame` of each point array that :func:`refine` and
#: :func:`reseed` ran on, while the array lives: the topology stage refines
#: one surface's points many times (the bunny mesh at K = 61: 7 calls, 8 ms
#: each for the frame, the cloud and the upload).
_FRAMES: dict[tuple[int, int], tuple] = {}


def _frame_of(points: np.ndarray, dev: "_device.Device") -> _Frame:
    """``points``' :class:`_Frame` on ``dev``, from :data:`_FRAMES` where the
    same array, unchanged, was seen before."""
    key = (id(points), id(dev))
    hit = _FRAMES.get(key)
    if hit is not None and hit[0]() is points and np.array_equal(hit[1].pts, points):
        return hit[1]
    pts = as_points(points)
    # (its own copy: a change to the caller's array in place is seen above)
    fr = _Frame(pts.copy() if pts is points else pts, dev)
    try:
        ref = weakref.ref(points, lambda _r, key=key: _FRAMES.pop(key, None))
    except TypeError:  # not an array (a list): nothing to keep it by
        return fr
    _FRAMES[key] = (ref, fr)
    return fr


class _Local:
    """What :func:`refine` and :func:`reseed` share: ``part``'s points in the
    ``[-1, 1]`` frame on the device (:func:`_frame_of`), its labels, an RNG
    from ``seed``, and the global Lloyd passes that follow the local change."""

    def __init__(self, points: np.ndarray, part: Partition, device, seed: int):
        self.t_start = time.perf_counter()
        self.part = part
        self.dev = _device.get_device(device)
        self._fr = _frame_of(points, self.dev)
        self.pts = self._fr.pts
        self.rng = np.random.default_rng(seed)
        self.centre, self.scale = self._fr.centre, self._fr.scale
        self.cl = self._fr.cl
        self.assigner = self._fr.assigner
        self.labels = part.labels.astype(np.int64)

    def assign(self, c: np.ndarray, prev: np.ndarray) -> np.ndarray:
        """Nearest centroid of each point: by :class:`LocalAssigner` (exact,
        O(n C)) where a full pass would score :data:`LOCAL_MIN_PAIRS` pairs,
        as the first partition's passes do (10^6 points at K = 10,000: the
        reference shape's passes at 40,000 patches took 20 s of a 41 s run)."""
        if self.pts.shape[0] * c.shape[0] < LOCAL_MIN_PAIRS or c.shape[0] <= 4 * LOCAL_CANDIDATES:
            return self.assigner(c, prev)
        if self._fr.near is None:
            self._fr.near = LocalAssigner(self._fr.x32, self.dev)
        return self._fr.near(c, prev)

    def lloyd(self, labels: np.ndarray, c: np.ndarray, max_iter: int, tol: float) -> Partition:
        """Global Lloyd passes from centroids ``c`` (in the frame) to
        convergence, as a new :class:`Partition` after ``part`` (``part``
        itself where a patch could not be kept non-empty)."""
        k = c.shape[0]
        history: list[float] = []
        for _ in range(max_iter + 1):
            lab = self.assign(c, labels)
            c2, cnt, err = _centroids(self.cl, lab, k)
            if (cnt == 0).any():
                c2[cnt == 0] = c[cnt == 0]
                c = _relocate_empty(self.cl, lab, c2, cnt == 0)
                continue
            labels, c = lab, c2
            history.append(float(err.sum()))
            if len(history) > 1 and history[-2] - history[-1] <= tol * history[-2]:
                break
        labels = self.assign(c, labels)
        if np.bincount(labels, minlength=k).min() == 0:
            return self.part  # could not keep every new patch non-empty: keep the coarser partition
        cents = c * self.scale + self.centre
        d = self.pts - cents[labels]
        inertia = float(np.einsum("ij,ij->", d, d))
        tm = dict(self.part.timings)
        tm["refine"] = tm.get("refine", 0.0) + time.perf_counter() - self.t_start
        # "total" stays the first partition's: the topology stage times its refinement rounds itself
        return Partition(labels=labels.astype(np.int32), centroids=cents, inertia=inertia, history=[h * self.scale * self.scale for h in history], timings=tm, device=self.dev.info.label)
