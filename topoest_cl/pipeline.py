"""The whole pipeline: points -> normals -> patches -> adjacency -> polyhedron -> triangle mesh."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import device as _device
from .adjacency import patch_adjacency
from .normals import mesh_normals, point_normals
from .partition import partition
from .polyhedron import border_shares, boundary_loops, build_dual
from .metrics import HAUSDORFF_SAMPLES
from .report import ANGLE_BINS, angle_histogram, quality
from .subcluster import subcluster
from .surface import MeshSurface, PointSurface, Surface, subdivide_midpoints
from .topology import analyse, edges_of, face_adjacency, graph_components, local_handles, orient_faces, surface_shape
from .triangulation import border_band, border_half_edges, border_points, fan_triangulate, patch_polygons, vertex_rings
from .validate import MIN_POINTS_PER_PATCH, as_points, check_k


@dataclass
class TopologyResult:
    """Output of :func:`estimate`.

    vertices ``(V, 3) float64`` and faces ``(T, 3) int64`` (consistently
    oriented, outward on closed surfaces); polygons: the polyhedral model, one
    array of vertex ids per patch (its junctions in cyclic order); labels
    ``(n,)`` patch of each input point (-1 for dropped outliers); centroids
    ``(K', 3)`` patch centroids projected onto the surface (vertex ``i`` of
    the mesh is patch i's node: the centroid before adaptation); timings: seconds per stage;
    stats: counts (V, E, T, genus, boundary loops, patches, junctions...;
    ``reference_genus`` and ``shape_rounds``: the shape check's, see
    :func:`_shape_rounds`; ``patches_refined``: patches split beyond k);
    initial_vertices: the fan mesh before adaptation (same faces);
    max_displacement ``(iterations,)``: largest node move per adaptation step;
    angle_histograms: ``bins`` (degrees) and counts ``before``/``after``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    polygons: list[np.ndarray]
    labels: np.ndarray
    centroids: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    stats: dict[str, int | float] = field(default_factory=dict)
    initial_vertices: np.ndarray | None = None
    max_displacement: np.ndarray | None = None
    angle_histograms: dict[str, np.ndarray] = field(default_factory=dict)
    k: int = 0
    seed: int = 0
    device: str = ""
    input_points: np.ndarray | None = field(default=None, repr=False)
    input_faces: np.ndarray | None = field(default=None, repr=False)

    def quality(self, before: bool = False) -> dict[str, float]:
        """Angle statistics of the mesh after (or before) adaptation; see :func:`report.quality`."""
        return quality(self.initial_vertices if before else self.vertices, self.faces)

    def report(self, samples: int = HAUSDORFF_SAMPLES) -> dict:
        """The error report (Table II) against the input: see
        :func:`metrics.error_report`; adds ``k``, ``seed``, ``device``,
        ``patches``, ``outliers_dropped``, the quality before adaptation
        (``before``) and ``timings`` (s)."""
        from .metrics import error_report

        if self.input_points is None:
            raise ValueError("this result carries no input to measure against")
        rep = error_report(self.input_points, self.vertices, self.faces, self.input_faces, samples=samples, seed=self.seed)
        rep.update(k=self.k, seed=self.seed, device=self.device)
        for key in ("patches", "outliers_dropped", "unmeshed_points", "junctions_3", "junctions_4"):
            if key in self.stats:
                rep[key] = self.stats[key]
        if self.initial_vertices is not None:
            rep["before"] = quality(self.initial_vertices, self.faces)
        rep["timings"] = dict(self.timings)
        return rep

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])


def load_input(data: object) -> tuple[np.ndarray, np.ndarray | None]:
    """Points ``(n, 3)`` and faces ``(F, 3)`` (or None) from an array, a
    ``(vertices, faces)`` pair, an open3d geometry or a file path."""
    if isinstance(data, (str, os.PathLike)):
        from . import io

        p = Path(data)
        if p.suffix.lower() in io.MESH_FORMATS:
            try:
                return io.read_mesh(p)
            except io.InputFileError as exc:
                if "has no faces" not in str(exc):
                    raise
        return io.read_points(p), None
    if isinstance(data, tuple) and len(data) == 2:
        v = as_points(data[0], "vertices")
        f = np.asarray(data[1])
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"faces must be an (m, 3) integer array, got shape {f.shape} dtype {f.dtype}")
        if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
            raise ValueError("faces refer to vertices that do not exist")
        return v, (f.astype(np.int64) if f.shape[0] else None)
    try:
        import open3d as o3d
    except ImportError:  # pragma: no cover
        o3d = None
    if o3d is not None:
        if isinstance(data, o3d.geometry.TriangleMesh):
            f = np.asarray(data.triangles, np.int64)
            return as_points(np.asarray(data.vertices)), (f if f.shape[0] else None)
        if isinstance(data, o3d.geometry.PointCloud):
            return as_points(np.asarray(data.points)), None
    return as_points(data), None


def _patch_geometry(points: np.ndarray, labels: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroids ``(k, 3)``, unit PCA normals ``(k, 3)`` and counts ``(k,)`` of the patches."""
    m = labels >= 0
    lab, x = labels[m], points[m]
    cnt = np.bincount(lab, minlength=k).astype(np.float64)
    c = np.stack([np.bincount(lab, weights=x[:, d], minlength=k) for d in range(3)], 1) / np.maximum(cnt, 1)[:, None]
    d = x - c[lab]
    cov = np.empty((k, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            v = np.bincount(lab, weights=d[:, a] * d[:, b], minlength=k)
            cov[:, a, b] = cov[:, b, a] = v
    _, vecs = np.linalg.eigh(cov)
    return c, vecs[:, :, 0], cnt


def _drop_outliers(surface: Surface, k: int) -> np.ndarray:
    """Points to keep ``(n,) bool``: isolated points (spacing far above the
    typical) and graph components too small to hold a patch are dropped."""
    n = surface.points.shape[0]
    keep = np.ones(n, bool)
    if not surface.is_mesh:
        sp = surface.spacing
        keep &= sp <= 8.0 * np.median(sp)
    ncomp, comp = surface.components()
    if ncomp > 1:
        size = np.bincount(comp)
        keep &= size[comp] >= max(MIN_POINTS_PER_PATCH, 0.5 * n / k)
    return keep


@dataclass
class _Prepared:
    """Everything before the partition, shared by all resolutions of one input."""

    pts_in: np.ndarray  # (n, 3) the input as given
    faces_in: np.ndarray | None  # (F, 3) on the input points, or None
    inverse: np.ndarray  # (n,) input row -> distinct point
    n_distinct: int
    surface: Surface  # on the distinct, kept points
    keep: np.ndarray  # (n_distinct,) bool: not an outlier
    n_out: int
    timings: dict[str, float]
    n_work: int  # points before merging duplicates (more than n where a mesh was subdivided)
    subdivisions: int  # midpoint subdivisions of an input mesh too coarse for k


def _check_params(adapt_iterations: object) -> None:
    if isinstance(adapt_iterations, bool) or not isinstance(adapt_iterations, (int, np.integer)) or adapt_iterations < 0:
        raise ValueError(f"adapt_iterations must be a non-negative integer, got {adapt_iterations!r}")


def _prepare(data: object, ks: list[int], device: "_device.Device | str | None" = None) -> _Prepared:
    """Load, merge duplicates, normals, surface model and outlier removal
    (outliers judged at the smallest ``k``, the strictest)."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    pts_in, faces_in = load_input(data)
    n = pts_in.shape[0]
    work, work_faces, subdivisions = pts_in, faces_in, 0
    if faces_in is not None:
        # a mesh with too few vertices for k patches is subdivided (flat, at
        # edge mid-points: the same surface, the same connectivity refined)
        while work.shape[0] < MIN_POINTS_PER_PATCH * max(ks) and subdivisions < MAX_SUBDIVISIONS:
            work, work_faces = subdivide_midpoints(work, work_faces)
            subdivisions += 1
    if subdivisions and work.shape[0] < MIN_POINTS_PER_PATCH * max(ks):
        raise ValueError(
            f"k={max(ks)} is too large for this mesh: {n} vertices, {work.shape[0]} after {subdivisions} subdivisions, "
            f"and the topology stage needs {MIN_POINTS_PER_PATCH} per patch; use k <= {work.shape[0] // MIN_POINTS_PER_PATCH}"
        )
    ks = [check_k(k, work.shape[0]) for k in ks]
    # duplicate points (repeated scans of one spot) are merged: they carry no
    # surface information and would give zero-length graph edges
    pts, inverse = _unique_rows(work)
    # space-filling order: every neighbour gather later on stays in cache
    # (measured on 10^6 sampled points: the surface graph 7.5 -> 5.4 s)
    order = _morton_order(pts)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    pts, inverse = pts[order], rank[inverse]
    faces = None
    if work_faces is not None:
        faces = inverse[work_faces]
        faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    for k in ks:
        if pts.shape[0] < k:
            raise ValueError(f"k={k} is larger than the number of distinct points ({pts.shape[0]})")
        check_k(k, pts.shape[0])
        if k < 4:
            raise ValueError(f"k={k} is too small: a closed surface needs at least 4 patches")
    if np.linalg.matrix_rank(pts - pts.mean(0), tol=1e-9 * float(np.ptp(pts, axis=0).max() or 1.0)) < 2:
        raise ValueError("the points are all on one line (or one point): they sample no surface")
    timings["load"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if faces is not None:
        normals = mesh_normals(pts, faces)
        t1 = time.perf_counter()
        surface: Surface = MeshSurface(pts, faces, normals)
    else:
        normals = point_normals(pts)
        t1 = time.perf_counter()
        surface = PointSurface(pts, normals, device=device)
    timings["normals"] = t1 - t0
    timings["surface"] = time.perf_counter() - t1

    t0 = time.perf_counter()
    keep = _drop_outliers(surface, min(ks))
    n_out = int((~keep).sum())
    if n_out:
        surface = surface.restrict(keep)
    timings["surface"] += time.perf_counter() - t0
    for k in ks:
        check_k(k, surface.points.shape[0])
    # the input's own vertices come first in a subdivided mesh
    return _Prepared(pts_in, faces_in, inverse[:n], pts.shape[0], surface, keep, n_out, timings, work.shape[0], subdivisions)


def estimate(
    data: object,
    k: int,
    *,
    seed: int = 0,
    device: "_device.Device | str | None" = None,
    adapt_iterations: int = 50,
    m: float = 0.01,
    gamma: float = 0.2,
    c: float = 1.0,
    dt: float = 0.05,
) -> TopologyResult:
    """Topology estimation of ``data`` (points ``(n, 3)``, a ``(vertices, faces)``
    mesh, an open3d geometry or a path) into a CTS triangle mesh from ``k``
    Voronoi patches, then ``adapt_iterations`` steps of the mass-spring
    adaptation (m, gamma, c, dt: paper §V; 0 keeps the fan mesh).  Several
    disconnected objects are each meshed (the result then has several
    components); isolated outliers are dropped and counted.  An input mesh
    with fewer than 8 vertices per patch is first subdivided at its edge
    mid-points (up to 3 times; ``stats["input_subdivisions"]``).
    """
    _check_params(adapt_iterations)
    prep = _prepare(data, [k], device)
    k = check_k(k, prep.surface.points.shape[0])
    part = partition(prep.surface.points, k, seed=seed, device=device)
    return _mesh_refined(prep, part, k, device=device, adapt_iterations=int(adapt_iterations), params=(m, gamma, c, dt), seed=seed)


def estimate_multires(
    data: object,
    ks: "list[int] | tuple[int, ...]",
    *,
    seed: int = 0,
    device: "_device.Device | str | None" = None,
    adapt_iterations: int = 50,
    m: float = 0.01,
    gamma: float = 0.2,
    c: float = 1.0,
    dt: float = 0.05,
) -> list[TopologyResult]:
    """One :class:`TopologyResult` per ``k`` in ``ks`` (in the order given),
    from a single splitting run whose sequence passes through every ``k``
    (paper §IV-C); normals and the surface model are computed once, each level
    is then refined by its own Lloyd passes and meshed on its own.  The
    ``timings`` of each result count the shared stages (load, normals,
    surface, splitting) in full, so they are not additive across levels."""
    from .partition import partition_multires

    _check_params(adapt_iterations)
    try:
        ks_list = [int(x) for x in ks]
    except TypeError:
        raise ValueError(f"ks must be a list of patch counts, got {ks!r}") from None
    if not ks_list:
        raise ValueError("ks is empty: give at least one resolution")
    if len(set(ks_list)) != len(ks_list):
        raise ValueError(f"ks has repeated values: {ks_list}")
    prep = _prepare(data, ks_list, device)
    parts = partition_multires(prep.surface.points, ks_list, seed=seed, device=device)
    return [
        _mesh_refined(prep, part, kk, device=device, adapt_iterations=int(adapt_iterations), params=(m, gamma, c, dt), seed=seed)
        for kk, part in zip(ks_list, parts)
    ]


#: An input mesh with fewer than MIN_POINTS_PER_PATCH vertices per patch is
#: subdivided at its edge mid-points, at most this many times (64x the vertices).
MAX_SUBDIVISIONS = 3


#: Rounds of local refinement where the dual leaves patches without a junction.
REFINE_ROUNDS = 3


def _mesh_refined(prep: _Prepared, part, k: int, **kw) -> TopologyResult:
    """:func:`_topology_rounds`, then the adaptation; where faces are left
    against the surface (a thin part, an ear at K = 100, wrapped by
    patches larger than it), the patches round them and their neighbours
    are split in two, and the topology and the adaptation run again, at
    most :data:`FOLD_ROUNDS` times (until none is left).  Of the results
    with the first one's shape (:func:`_same_shape`) the one with
    the fewest faces against is returned where it has at most
    :data:`FOLD_GAIN` of the first one's, else the first.  ``stats["faces_against"]``
    counts those left, ``stats["fold_rounds"]`` the rounds run."""
    from .adapt import adapt
    from .partition import refine

    kw0 = {"device": kw["device"], "seed": kw["seed"]}
    t_all = time.perf_counter()
    doubled = 0
    for attempt in range(COARSE_DOUBLINGS + 1):
        # patches too coarse for any polyhedral model (a torus at K = 6-8,
        # a double torus at K = 6-12) are each split in two, and again
        try:
            res, coarse, part, labels, refined = _topology_rounds(prep, part, k, **kw0)
            break
        except RuntimeError:
            finer = refine(prep.surface.points, part, np.arange(part.k), **kw0) if attempt < COARSE_DOUBLINGS else part
            if finer is part:
                raise
            doubled += finer.k - part.k
            part = finer
    refined += doubled
    kept: dict = {}
    ref, t_ref = _reference_shape(prep, part, k, keep=kept, **kw0)
    if ref is not None and kept.get("wide") and int(res.stats["boundary_loops"]) < ref[2] and int(res.stats["genus"]) == ref[0]:
        # an opening of the reference a patch or more across that this mesh
        # closed: the same patches, with holes of the dual as wide kept open
        # where they run along the data's border (a disk at K = 14-15: 10 of
        # 30 seeds had the rim hole filled across the disk; the gap probes
        # of so coarse a fill lie on the data)
        try:
            alt = _mesh(prep, part, k, refine_openings=False, wide=kept["wide"], **kw0)
        except RuntimeError:
            alt = None
        if alt is not None and not _shape_differs(alt[0], ref) and alt[1].size <= coarse.size:
            res, coarse, labels = alt
    (res, coarse, part, labels, refined), n_shape = _shape_rounds(prep, k, (res, coarse, part, labels, refined), ref, ref_part=kept.get("partition"), **kw0)
    (res, coarse, part, labels, refined), n_handle = _handle_rounds(prep, k, (res, coarse, part, labels, refined), ref, **kw0)
    (res, coarse, part, labels, refined), n_cover = _cover_rounds(prep, k, (res, coarse, part, labels, refined), ref, **kw0)
    shape = {"reference_genus": -1 if ref is None else ref[0], "shape_rounds": n_shape, "handle_rounds": n_handle, "cover_rounds": n_cover, "reference": t_ref}
    # a fold round that changes the shape is brought back to the reference's
    # (the rocker arm mesh, K = 50, seed 0: the third round left no face
    # turned over but lost the handle)
    fold_ref = ref if ref is not None and not _shape_differs(res, ref) else None
    iters = int(kw["adapt_iterations"])
    if not iters:
        return _finish(res, coarse, refined, time.perf_counter() - t_all - shape["reference"] if refined else None, shape)
    m, gamma, c, dt = kw["params"]
    # refining round a fold is not to change the genus, nor the openings of
    # closed data (:func:`_same_shape`)
    shape0 = _shape(res)
    best = first = None
    fold_rounds = 0
    fold_failed = False
    for attempt in range(FOLD_ROUNDS + 1):
        t0 = time.perf_counter()
        ad = adapt(res.initial_vertices, res.faces, prep.surface, iterations=iters, m=m, gamma=gamma, c=c, dt=dt, device=kw["device"])
        # (the fold rounds go by the faces the springs left against: the last
        # pass, adapt._flatten_steep, lays some down, but the rounds take the
        # same course with it as without)
        if ad.against_springs.any() and _side_repair_near(res, ad.against_springs, prep.surface):
            # a thin part's far-side vertices projected onto its near side
            # (patches wrapping a 100 x 100 x 1 plate's rim: K = 400, seed
            # 2, 3 faces turned over, none with them put back); kept only
            # where it leaves none (else the rounds below refine round the
            # faces as they were: the rocker arm points, K = 50, seed 2,
            # went 3 -> 1 faces with it and the next round changed the genus;
            # without it 3 -> 0 in three rounds)
            side = adapt(res.initial_vertices, res.faces, prep.surface, iterations=iters, m=m, gamma=gamma, c=c, dt=dt, device=kw["device"],
                         side_repair=True)
            if not side.against_springs.any():
                ad = side
        t_adapt = time.perf_counter() - t0
        n_against = int(ad.against_springs.sum())
        # a round of the reference's shape beats every round not of it (the
        # rocker arm points, K = 32, seed 15069: the first mesh of genus 1
        # had a hole, the second fold round none and no face against, and
        # the first was kept for its shape)
        on_ref = ref is not None and not _shape_differs(res, ref)
        if best is None or (on_ref and not best[6]) or (
            on_ref == best[6] and n_against < best[0] and _same_shape(_shape(res), shape0, ref, first[0] >= FOLD_RESHAPE_AGAINST)
        ):
            best = (n_against, res, ad, t_adapt, coarse, refined, on_ref)
        if first is None:
            first = best
        if n_against == 0 or attempt == FOLD_ROUNDS:
            break
        kk = int(res.stats["patches"])
        bad = np.zeros(kk, bool)
        fc = res.faces[ad.against_springs]
        bad[fc[fc < kk]] = True
        fold_patches = _patches_round(part.labels, labels, bad, prep.surface.edges)
        if fold_patches.size == 0:
            break
        try:
            # where none of the patches can be split they are laid out anew,
            # from another draw each round (bun000 at K = 2,172, seed 58957,
            # and 2,887, 5584: one face against, none after one round; K =
            # 2,675, seed 41701: 1,402, none after three; fandisk points at K
            # = 571, seed 85913: 7, none after one)
            finer, _ = _split_or_reseed(prep.surface.points, part, fold_patches, seed=kw["seed"], draw=attempt, device=kw["device"])
            if finer is part:
                # not even that changed a label: every further round would be
                # this one again (bun000, K = 2521, seed 77671: 5 rounds, 2.3 s)
                break
            part = finer
            res, coarse, part, labels, more = _topology_rounds(prep, part, k, first=False, **kw0)
            (res, coarse, part, labels, more), n_shape = _shape_rounds(prep, k, (res, coarse, part, labels, more), fold_ref, fill=False, **kw0)
            shape["shape_rounds"] += n_shape
            # a fold round's patches can cut a flap off again (bun000, K =
            # 200, seed 0: none left by the cover rounds, 20 points after)
            (res, coarse, part, labels, more), n_cover = _cover_rounds(prep, k, (res, coarse, part, labels, more), fold_ref, **kw0)
            shape["cover_rounds"] += n_cover
        except RuntimeError:
            # no polyhedral model from the finer patches (a 100 x 100 x 1
            # plate's rim at K = 100-800, where faces near the rim run
            # through the plate): the best mesh so far stands
            fold_failed = True
            break
        refined += int(fold_patches.size) + more
        fold_rounds += 1
    if best[0] > FOLD_GAIN * first[0] and best[6] == first[6]:
        # the rounds did not resolve the folds: the first mesh stands (a
        # 100 x 100 x 1 plate's rim, which patches wrap at any K here: K =
        # 1500, seed 1, went 115 -> 149 -> 132 -> 108 faces against by its
        # own normals, and 1 -> 9 -> 14 -> 19 by the box's; the bunny's
        # ears at K = 50-800 came down to 0 in 1-5 rounds, up and down)
        best = first
    n_against, res, ad, t_adapt, coarse, refined, _ = best
    t_refine = time.perf_counter() - t_all - t_adapt - shape["reference"] if refined else None
    res.stats["fold_rounds"] = fold_rounds
    res.stats["fold_round_failed"] = int(fold_failed)
    res.timings["adapt"] = t_adapt
    topo = analyse(ad.vertices, res.faces)
    if not topo.is_cts:
        raise RuntimeError(f"internal error: the adapted mesh is not a CTS ({', '.join(topo.problems())})")
    res.vertices = ad.vertices
    res.max_displacement = ad.max_displacement
    res.stats["adapt_reverted_nodes"] = ad.reverted
    res.stats["adapt_unfolded_faces"] = ad.unfolded
    res.stats["adapt_sliver_nodes"] = ad.slivers_relaxed
    res.stats["adapt_side_nodes"] = ad.side_moved
    res.stats["adapt_steep_nodes"] = ad.steep_moved
    res.stats["adapt_crease_nodes"] = ad.crease_moved
    res.stats["faces_against"] = int(ad.against.sum())
    res.angle_histograms["after"] = angle_histogram(ad.vertices, res.faces)
    return _finish(res, coarse, refined, t_refine, shape)


def _side_repair_near(res: TopologyResult, against: np.ndarray, surface: Surface) -> bool:
    """Whether :func:`adapt.side_repair` would move a vertex of one of the
    faces left ``against (T,) bool`` (a thin plate's: 3 such faces, each
    with a vertex moved; elsewhere it did not turn them: bunny points, K =
    101, 2 nodes moved beside 8 such faces, and a whole adaptation for
    nothing, 0.1 s)."""
    from .adapt import side_repair

    moved_x, moved = side_repair(res.initial_vertices, res.faces, surface)
    if not moved:
        return False
    f = res.faces
    near = np.zeros(len(moved_x), bool)
    near[f[against].reshape(-1)] = True
    return bool((near & (moved_x != res.initial_vertices).any(axis=1)).any())


def _same_shape(shape: tuple[int, int, int], shape0: tuple[int, int, int], ref: tuple[int, bool, int] | None, many_against: bool = False) -> bool:
    """Whether a fold round's ``shape`` (genus, loops, components) may stand
    for the first round's ``shape0``: the same, or, with the same genus and
    components, other loops where the reference (:func:`_reference_shape`)
    has a border (the bunny, K = 164, seed 61508: the round that left no
    face of 13 turned over had opened one of its base's holes), or fewer
    loops where there is no reference and the first round left
    ``many_against`` (:data:`FOLD_RESHAPE_AGAINST`) faces turned over (the
    rocker arm points, K = 312, seed 42681: 53 faces round a hole that the
    topology's second round had opened; the fold round closed it, none
    left)."""
    if shape == shape0:
        return True
    if (shape[0], shape[2]) != (shape0[0], shape0[2]):
        return False
    if ref is not None:
        return not ref[1] and shape[1] >= ref[2]
    return many_against and shape[1] < shape0[1]


def _shape(res: TopologyResult) -> tuple[int, int, int]:
    """Genus, boundary loops and components of a result."""
    return tuple(int(res.stats[key]) for key in ("genus", "boundary_loops", "components"))


def _finish(res: TopologyResult, coarse: np.ndarray, refined: int, t_refine: float | None, shape: dict) -> TopologyResult:
    """The refinement's stats and time (``t_refine``: all rounds in full, the
    stage timings being the kept round's; None where none ran), the shape
    check's (:func:`_shape_rounds`) and the total."""
    res.stats["patches_refined"] = refined
    res.stats["reference_genus"] = shape["reference_genus"]
    res.stats["shape_rounds"] = shape["shape_rounds"]
    res.stats["handle_rounds"] = shape["handle_rounds"]
    res.stats["cover_rounds"] = shape["cover_rounds"]
    res.timings["reference"] = shape["reference"]
    res.stats["coarse_patches_left"] = int(coarse.size)
    if t_refine is not None:
        res.timings["refine"] = t_refine
    res.timings["total"] = sum(v for key, v in res.timings.items() if key != "total")
    return res


#: Rounds of local refinement where faces are left against the surface after adaptation.
FOLD_ROUNDS = 5
#: Where the patches give no polyhedral model at all, every one is split in
#: two, at most this many times.
COARSE_DOUBLINGS = 3
#: Where the first mesh leaves at least this many faces turned over and no
#: reference shape exists, a fold round may close its loops (:func:`_same_shape`).
FOLD_RESHAPE_AGAINST = 10
#: The fold rounds' best result is kept where it leaves at most this share
#: of the first result's faces against.
FOLD_GAIN = 0.25


def _topology_rounds(prep: _Prepared, part, k: int, *, device, seed: int, first: bool = True):
    """:func:`_mesh`, then, while some patches got no junction (a thin part
    narrower than a patch: the dual cannot represent it and its points would
    be far from the mesh), split those patches and their neighbours in two
    (where none can be split, lay them out anew: :func:`partition.reseed`),
    re-run Lloyd and mesh again; at most :data:`REFINE_ROUNDS` rounds, keeping
    the first result with no such patch (else the last one).  On an input
    mesh, whose genus is known, a round of another genus is not kept while
    one of the input's genus exists (bunny mesh, K = 101: the third round
    made a handle where the first had the bunny's genus 0).  Returns the
    result, its coarse patches, its partition, its points' patches and the
    number of patches split."""
    kw0 = {"device": device, "seed": seed}
    res, coarse, labels = _mesh(prep, part, k, refine_openings=first, **kw0)
    rounds = [(res, coarse, part, labels)]
    refined = 0
    laid_out_anew = None  # patches left before the last round that laid them out anew
    for n_round in range(REFINE_ROUNDS):
        if coarse.size == 0:
            break
        # where none can be split (under 20 points each) they are laid out
        # anew (bun000, K = 1,028, seed 39535: two rounds of splitting had
        # left 155 -> 262 -> 301 such patches, the view's head cut off the
        # dual and 8.3 % of the points over 2 % of the diagonal off; 15 and
        # 0.4 % after this one)
        finer, anew = _split_or_reseed(prep.surface.points, part, coarse, seed=seed, draw=n_round, device=device)
        if anew:
            if finer is not part and laid_out_anew is not None and coarse.size >= laid_out_anew:
                break  # the last one left no fewer (bun000, K = 2,521: 16, 15, 15)
            laid_out_anew = coarse.size
        if finer is part:
            break  # not even that changed a label: the same round again
        part = finer
        refined += int(coarse.size)
        res, coarse, labels = _mesh(prep, part, k, refine_openings=False, **kw0)
        rounds.append((res, coarse, part, labels))
    genus = _input_genus(prep.surface) if len(rounds) > 1 else None
    if genus is not None and res.stats["genus"] != genus:
        right = [(i, rc) for i, rc in enumerate(rounds) if rc[0].stats["genus"] == genus]
        if right:
            # the fewest patches left without a junction; of those the most refined
            res, coarse, part, labels = min(right, key=lambda irc: (irc[1][1].size, -irc[0]))[1]
    return res, coarse, part, labels, refined


#: Rounds of refinement where the mesh's genus differs from the
#: reference's (or a closed reference's mesh has a border).
SHAPE_ROUNDS = 3
#: Share of the partition's patches split per shape round: those with the
#: input point farthest from the mesh (the rocker arm points at K = 50-70,
#: a handle lost at 5 of 30 seeds: all regained in 1-2 rounds).
SHAPE_SPLIT_SHARE = 0.2
#: Shape rounds run for patches left without a junction (the shape being
#: right) where they and their neighbours are at least this share of the
#: partition's (bun000 at K = 500-2,700 keeps about 10, 1-2 %, on a ragged
#: strip of its border, which the rounds do not reduce: 1-6 s for nothing).
FILL_MIN_SHARE = 0.03
#: A point cloud's reference shape is the dual's of its partition with
#: every patch split in two, REF_DOUBLINGS times (refined by REF_LLOYD Lloyd
#: passes each), where that leaves REF_POINTS_PER_PATCH points a patch; none
#: where even one split does not.
REF_DOUBLINGS = 2
REF_LLOYD = 3
REF_POINTS_PER_PATCH = 25
#: ... and once where 4 ``k`` would be over this many patches: 2 ``k`` is
#: then finer than any handle a mesh of ``k`` patches can keep, and the
#: reference's time grows with its patches (rocker arm, 10^6 points, K =
#: 10,000, seeds 1-3: the same shape, genus 1 and closed, in 3.9-5.8 s
#: against 9.6-14.2 s at 40,000 patches)
REF_MAX_PATCHES = 20_000
#: ... and at least this many patches where that many have
#: REF_POINTS_PER_PATCH points (more doublings at a coarse K: the rocker
#: arm points at K = 8 and 9, seeds drawn at random: 4 K patches lost the
#: handle at 5 of 7, 64 at 1 of them, 128 at none)
REF_MIN_PATCHES = 128
#: A reference handle found within this many rings of a patch centre
#: (:func:`topology.local_handles`) is checked by a reference once finer.
REF_HANDLE_RINGS = 2
#: ... as is any reference of fewer patches than this.
REF_CHECK_PATCHES = 2 * REF_MIN_PATCHES
#: The finer check runs where its patches hold this many points (fewer than
#: REF_POINTS_PER_PATCH: it is taken only where it is the simpler shape, and
#: sampling noise adds holes and handles rather than taking them away; the
#: fandisk points at K = 79, seed 27835: a handle 2 rings round at 158
#: patches, of 41 points, none at 316, of 20, and the mesh made it too).
REF_CHECK_POINTS = 16


def _reference_shape(prep: _Prepared, part, k: int, *, device, seed: int, keep: dict | None = None) -> tuple[tuple[int, bool, int] | None, float]:
    """The genus, closedness and wide openings (:func:`_wide_openings`) the
    mesh at ``k`` is to have, and the seconds it took: an input mesh's own
    (where it has a genus); for a point cloud the dual's of ``part`` with
    every patch split in two, twice (a patch half as wide keeps handles and
    thin parts that large ones lose: the rocker arm
    points, genus 1 so at K = 50-70 and every one of 10 seeds, where K
    itself lost it at 5 of 30), once where 4 ``k`` patches would have under
    :data:`REF_POINTS_PER_PATCH` points or be over :data:`REF_MAX_PATCHES`,
    more often where 4 ``k`` is under :data:`REF_MIN_PATCHES`; None where
    2 ``k`` would have too few points.  ``keep``: gets the
    point cloud's finer partition as ``keep["partition"]``, and the width
    from which an opening is wide as ``keep["wide"]`` where it has one."""
    from .partition import refine

    t0 = time.perf_counter()
    surface = prep.surface
    if surface.is_mesh:
        shape = surface.shape
        if shape is None or shape[0] < 0:
            return None, time.perf_counter() - t0
        wide, rim = _wide_openings(surface.points, surface.faces, k, (surface.edges, surface._edge_faces)) if shape[1] else (0, None)
        if keep is not None and wide:
            keep["wide"] = rim
        return (shape[0], shape[1] == 0, wide), time.perf_counter() - t0
    n = surface.points.shape[0]
    most = max(REF_DOUBLINGS, int(np.ceil(np.log2(REF_MIN_PATCHES / part.k))))
    doublings = next((d for d in range(most, 0, -1)
                      if (2**d) * part.k * REF_POINTS_PER_PATCH <= n and (d == 1 or (2**d) * part.k <= REF_MAX_PATCHES)), 0)
    if not doublings:
        return None, time.perf_counter() - t0
    def doubled(p):
        return refine(surface.points, p, np.arange(p.k), seed=seed, device=device, max_iter=REF_LLOYD)

    def dual_shape(p):
        # (edge flips leave the shape as it is: 10^6 points, K = 10,000, 1.2 s
        # of the reference's 14 at 40,000 patches)
        st = _dual_stage(prep, p, p.k, {}, flip_valence=False)
        return st, surface_shape(st[-1].faces) if len(st[-1].faces) else None

    fine = part
    for _ in range(doublings):
        fine = doubled(fine)
    stage, shape = dual_shape(fine)
    coarse = shape is not None and stage[2] < REF_CHECK_PATCHES
    border = coarse and shape[1] > 0
    if (shape is not None and 2 * fine.k * REF_CHECK_POINTS <= n and 2 * fine.k <= REF_MAX_PATCHES
            and (coarse or (shape[0] > 0 and local_handles(stage[-1].faces, stage[2], REF_HANDLE_RINGS).any()))):
        # a handle within a few rings, or any shape of a reference this
        # coarse, may be the sampling's: a finer reference tells (the rocker
        # arm points at K = 38, seed 54323: genus 2 by a handle 2 rings
        # round at 154 patches, genus 1 at 304, and the mesh made the handle
        # too; a double torus's at K = 12, three seeds, stays at 304-328.  K
        # = 8, seed 82560, and 11, 86453: a hole of 25 patches at 128 and
        # 176, none at 256, and the mesh kept it)
        finer = doubled(fine)
        stage2, shape2 = dual_shape(finer)
        # a lower genus, or the same with fewer loops; where a coarse
        # border asked, fewer loops at any genus (the rocker arm points at K
        # = 21, seed 42922: genus 0 and a loop at 137 patches, its handle's
        # bridge cut, genus 1 and closed at 264, and the mesh cut it too);
        # for a coarse reference, a higher genus none of whose handles is
        # local (K = 19, seed 59727: genus 0 at 147 patches, the handle
        # lost, genus 1 at 294)
        if shape2 is not None and shape2[0] >= 0 and (shape2[:2] < shape[:2] or (border and shape2[1] < shape[1])
                                                      or (coarse and shape2[0] > shape[0] and not local_handles(stage2[-1].faces, stage2[2], REF_HANDLE_RINGS).any())):
            fine, stage, shape = finer, stage2, shape2
    cents, dual = stage[3], stage[-1]
    if keep is not None:
        keep["partition"] = fine
    if shape is None or shape[0] < 0:
        return None, time.perf_counter() - t0
    wide, rim = _wide_openings(cents, dual.faces, k) if shape[1] else (0, None)
    if keep is not None and wide:
        keep["wide"] = rim
    return (shape[0], shape[1] == 0, wide), time.perf_counter() - t0


#: An opening of the reference at least this many patches of the mesh at K
#: across (the diameter of a disc of its area; a patch: the square root of
#: the surface's area over K) is kept by that mesh too: only smaller ones
#: may be closed (a disk at K = 14-15 came out closed over at 10 of 30
#: seeds, its rim hole, 4 patches across, filled across the disk; the
#: bunny points' base holes are 0.9-1.1 patches across at K = 100, 1.1-1.3
#: at 200 and 1.6-1.9 at 400, seeds 0-2: the meshes at K = 100-200 close
#: them, at 400 keep both; the bunny mesh's 5 are 0.3-0.8 at K = 100 and
#: 0.9-2.2 at 800, where the mesh keeps the 4 that are over 1.5).
WIDE_OPENING = 1.5


def _wide_openings(verts: np.ndarray, faces: np.ndarray, k: int, edges: tuple | None = None) -> tuple[int, float | None]:
    """The number of border loops of the mesh ``verts (V, 3)``, ``faces (F,
    3)`` at least :data:`WIDE_OPENING` patches of ``k`` across
    (:func:`polyhedron._loop_width`; ``edges``: the mesh's
    :func:`topology.edges_of` edges and face counts, if known), and that
    width (None: no border)."""
    from .polyhedron import _loop_width, border_edge_loops

    f = np.asarray(faces, np.int64)
    e, c = edges if edges is not None else edges_of(f)[:2]
    b = e[c == 1]
    if b.size == 0:
        return 0, None
    t = verts[f]
    area = 0.5 * float(np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())
    wide = float(WIDE_OPENING * np.sqrt(area / k))
    count = sum(_loop_width(verts[loop]) >= wide for loop in border_edge_loops(b))
    return int(count), wide


def _shape_differs(res: TopologyResult, ref: tuple[int, bool, int]) -> bool:
    """Whether ``res`` has another genus than ``ref`` (genus, closed, wide
    openings), a border where ``ref`` is closed, or fewer loops than its
    wide openings (a coarse mesh may close small openings that a finer one
    keeps, never open a closed surface nor close an opening a patch
    across: :data:`WIDE_OPENING`)."""
    genus, closed, wide = ref
    loops = int(res.stats["boundary_loops"])
    return int(res.stats["genus"]) != genus or (closed and loops > 0) or loops < wide


def _shape_rounds(prep: _Prepared, k: int, rounds: tuple, ref: tuple[int, bool, int] | None, *, device, seed: int, fill: bool = True,
                  ref_part=None) -> tuple[tuple, int]:
    """``rounds`` (:func:`_topology_rounds`' result) as it is where its mesh
    has the shape ``ref`` (:func:`_reference_shape`; None: any) and under
    :data:`FILL_MIN_SHARE` of its patches are left without a junction; else, at most :data:`SHAPE_ROUNDS` times, the
    :data:`SHAPE_SPLIT_SHARE` of partition patches with the farthest input
    point from the fan mesh are split in two and the topology run again,
    until the shape is ``ref``'s (or, without one, the given one's) and no
    patch is left without a junction (such a patch's region is missing
    from the mesh: the bunny mesh at K = 101, seed 0, kept 12 round its
    ears, 9 % of the diagonal off, where the round that had none made a
    handle).  Returns the first such result, else the one of that shape
    with the fewest such patches, else the given one; and the number of
    rounds run.  ``fill=False``: for the shape only (the fold rounds, which
    go by faces against the data: bun000 at K = 2,521, seed 77671, ran 3
    such rounds more for nothing, 1 s).  ``ref_part``: the reference's own
    partition, meshed where no round has the reference's shape (the rocker
    arm points at K = 9-19, 3 seeds of 164 draws: genus 1 with a hole, or
    genus 0, after the rounds at up to 1.7 ``k`` patches); for an input
    mesh, which has none, its patches doubled to 4 ``k`` and to
    :data:`REF_MIN_PATCHES`."""
    from .metrics import point_to_mesh
    from .partition import refine

    wrong = ref is not None and _shape_differs(rounds[0], ref)
    if not wrong and (rounds[1].size < FILL_MIN_SHARE * rounds[2].k or not fill):
        return rounds, 0
    shape0 = _shape(rounds[0])

    def fits(res: TopologyResult) -> bool:
        return not _shape_differs(res, ref) if ref is not None else _shape(res) == shape0

    sp = prep.surface.points
    cur = rounds
    best = None if wrong else rounds
    refined = rounds[4]
    n_round = 0
    for n_round in range(1, SHAPE_ROUNDS + 1):
        r, _, part, _, _ = cur
        far = np.zeros(part.k)
        np.maximum.at(far, part.labels, np.abs(point_to_mesh(sp, r.initial_vertices, r.faces)))
        split = np.argsort(-far, kind="stable")[: max(1, int(SHAPE_SPLIT_SHARE * part.k))]
        try:
            finer = refine(sp, part, split, seed=seed, device=device)
            if finer is part:
                break  # nothing could be split: the same round again
            part = finer
            res2, coarse2, part2, labels2, more = _topology_rounds(prep, part, k, first=False, device=device, seed=seed)
        except RuntimeError:
            break
        refined += int(split.size) + more
        cur = (res2, coarse2, part2, labels2, refined)
        if fits(res2) and (best is None or coarse2.size < best[1].size):
            best = cur
            if coarse2.size == 0 or not fill:
                return cur, n_round
        elif not wrong:
            break  # a round for such patches alone that left no fewer: the next would not either
    if best is None and wrong and ref_part is None and prep.surface.is_mesh:
        # an input mesh's reference is its own genus, without a partition:
        # the patches doubled up to 4 K, and to REF_MIN_PATCHES (the rocker
        # arm mesh at K = 8, seed 56347: genus 0 after every shape round)
        ref_part = rounds[2]
        while ref_part.k < max(4 * rounds[2].k, REF_MIN_PATCHES) and 2 * ref_part.k * MIN_POINTS_PER_PATCH <= sp.shape[0]:
            finer = refine(sp, ref_part, np.arange(ref_part.k), seed=seed, device=device, max_iter=REF_LLOYD)
            if finer is ref_part:
                break
            ref_part = finer
        if ref_part is rounds[2]:
            ref_part = None
    if best is None and wrong and ref_part is not None:
        # the reference's partition, whose dual has the reference's shape
        # (its pieces too small to stand alone judged at its own K, as the
        # reference's were: at K they would be most of its patches)
        n_round += 1
        try:
            res2, coarse2, labels2 = _mesh(prep, ref_part, ref_part.k, refine_openings=False, device=device, seed=seed)
        except RuntimeError:
            res2 = None
        if res2 is not None and fits(res2):
            res2.k = k
            best = (res2, coarse2, ref_part, labels2, rounds[4] + ref_part.k - rounds[2].k)
    return (rounds if best is None else best), n_round


def _handle_rounds(prep: _Prepared, k: int, rounds: tuple, ref: tuple[int, bool, int] | None, *, device, seed: int) -> tuple[tuple, int]:
    """``rounds`` (:func:`_topology_rounds`' result) with the handles that
    lie within :data:`HANDLE_RINGS` rings of a patch centre
    (:func:`topology.local_handles`: the sampling's, not the surface's)
    taken out where it can be: a point cloud's mesh without a reference
    shape (at under 50 points a patch), the patches there laid out anew
    (:func:`~topoest_cl.partition.reseed`, another draw each round) and the
    topology run again, at most :data:`HANDLE_ROUNDS` times.  A round is
    kept where its genus is lower, its loops and components the same and
    no more patches are left without a junction.  The fandisk points at K
    = 642, seed 12843, and 584, seed 2732 (10 points a patch): genus 1 by
    a handle across a groove, 0 after one round.  Returns the result and
    the number of rounds run."""
    from .partition import reseed

    if ref is not None or prep.surface.is_mesh or int(rounds[0].stats["genus"]) <= 0:
        return rounds, 0
    cur = rounds
    n_round = 0
    found_in = found = None  # the mesh last searched for handles, and what it holds
    for n_round in range(1, HANDLE_ROUNDS + 1):
        r, coarse, part, labels, refined = cur
        if found_in is not r:
            found_in = r
            found = local_handles(r.faces, len(r.initial_vertices), HANDLE_RINGS, np.arange(int(r.stats["patches"])))
        if not found.any():
            return cur, n_round - 1
        patches = _patches_round(part.labels, labels, found, prep.surface.edges)
        finer = reseed(prep.surface.points, part, patches, seed=seed + 7 * n_round, device=device)
        if finer is part:
            break
        try:
            res2, coarse2, part2, labels2, more = _topology_rounds(prep, finer, k, first=False, device=device, seed=seed)
        except RuntimeError:
            continue
        s2, s1 = _shape(res2), _shape(r)
        if s2[0] < s1[0] and s2[1:] == s1[1:] and coarse2.size <= coarse.size:
            cur = (res2, coarse2, part2, labels2, refined + int(patches.size) + more)
    return cur, n_round


#: Rounds of :func:`_handle_rounds` at most, and the rings round a patch
#: centre within which a handle is the sampling's.
HANDLE_ROUNDS = 3
HANDLE_RINGS = 3


#: A point farther than this many mean edges of the fan mesh from it is off
#: the mesh (measured here, points to the fan mesh in mean edges at K =
#: 64-1,500: the closed bunny, rocker arm and fandisk at most 1.34; bun000
#: 2.1-5.4, with 5-129 points over 2)...
COVER_FAR = 2.0
#: ... and a connected set of at least this share of a patch's points (n /
#: K), and COVER_MIN_POINTS, off it is a region the mesh dropped
#: (:func:`_dropped_regions`) where it is at least COVER_MIN_ROWS samples
#: wide: a row of samples off the surface (mixed pixels at a range view's
#: silhouette) has no area for a patch to cover.
COVER_MIN_SHARE = 0.1
COVER_MIN_POINTS = 6
COVER_MIN_ROWS = 2.0
#: Rounds of :func:`_cover_rounds` at most.
COVER_ROUNDS = 3


def _dropped_regions(prep: _Prepared, res: TopologyResult, k: int, labels: np.ndarray | None = None) -> np.ndarray:
    """``(n,) bool``: surface points of regions the fan mesh of ``res`` (from
    ``k`` patches) dropped (:data:`COVER_FAR`, :data:`COVER_MIN_SHARE`): a
    flap of data joined to the rest only by necks narrower than a patch,
    whose patches the dual cut off (bun000's silhouette at K = 400: 106
    points 7 % of the diagonal off).  Looked for only where the dual left a
    patch out.  ``labels (n,)``: the points' patches in ``res`` (its first
    vertices are their centroids, -1 for none), to skip the points near
    their own."""
    from scipy.spatial import cKDTree

    from .metrics import point_to_mesh

    sp = prep.surface.points
    n = sp.shape[0]
    out = np.zeros(n, bool)
    if int(res.stats["isolated_patches"]) == 0:
        return out
    v, f = res.initial_vertices, res.faces
    e = edges_of(f)[0]
    thr = COVER_FAR * float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())
    least = max(COVER_MIN_POINTS, int(COVER_MIN_SHARE * n / k))
    # a point within thr of a mesh vertex is within thr of the mesh: the
    # exact distance only for the rest (bunny points, K = 807: 31 -> 9 ms),
    # and first its own patch's centroid (bunny points, K = 807: 13-15 ->
    # 4 ms a check, the same points)
    far = np.ones(n, bool)
    if labels is not None:
        own = labels >= 0
        far[own] = np.einsum("ij,ij->i", *(sp[own] - v[labels[own]],) * 2) > thr * thr
    far[far] = cKDTree(v).query(sp[far], distance_upper_bound=thr, workers=-1)[0] > thr
    if far.sum() < least:
        return out
    far[far] = np.abs(point_to_mesh(sp[far], v, f)) > thr
    if far.sum() < least:
        return out
    E = prep.surface.edges
    E = E[far[E[:, 0]] & far[E[:, 1]]]
    _, comp = graph_components(E[:, 0], E[:, 1], n)
    size = np.bincount(comp[far], minlength=n)
    # each point's nearest neighbour among them
    elen = np.linalg.norm(sp[E[:, 0]] - sp[E[:, 1]], axis=1)
    near = np.full(n, np.inf)
    np.minimum.at(near, E[:, 0], elen)
    np.minimum.at(near, E[:, 1], elen)
    for c in np.flatnonzero(size >= least).tolist():
        idx = np.flatnonzero(far & (comp == c))
        # a region, not a row of samples: its area (points times spacing
        # squared) over its length (from its spread) is at least
        # COVER_MIN_ROWS spacings (bun000, K = 1,500: a scan line of 11
        # points 10 mm off the rest, 0.8 samples wide; its flap 4)
        spacing = float(np.median(near[idx]))
        q = sp[idx] - sp[idx].mean(axis=0)
        length = np.sqrt(12.0) * float(np.linalg.svd(q, compute_uv=False)[0]) / np.sqrt(idx.size)
        if idx.size * spacing**2 >= COVER_MIN_ROWS * spacing * length:
            out[idx] = True
    return out


def _cover_rounds(prep: _Prepared, k: int, rounds: tuple, ref: tuple[int, bool, int] | None, *, device, seed: int) -> tuple[tuple, int]:
    """``rounds`` (:func:`_topology_rounds`' result) with the regions its
    mesh dropped (:func:`_dropped_regions`) meshed where it can be: their
    partition patches and their neighbours (the necks that join a flap to
    the rest are narrower than the patches there) split in two, or laid out
    anew, and the topology run again, at most :data:`COVER_ROUNDS` times,
    each from the last.  Of the rounds with the reference's shape (``ref``),
    else the same genus and components (a flap joined at both ends adds a
    loop), the one that leaves the fewest such points is kept, the given one
    where none leaves fewer.  Returns the result and the number of rounds run."""
    cur = rounds
    lost = _dropped_regions(prep, cur[0], cur[2].k, cur[3])
    best, best_lost = cur, int(lost.sum())
    shape0 = _shape(cur[0])
    n_round = 0
    for n_round in range(1, COVER_ROUNDS + 1):
        if not lost.any():
            return cur, n_round - 1
        _, _, part, _, refined = cur
        patches = _coarse_patches(part.labels, lost.astype(np.int64), np.array([True, False]), prep.surface.edges)
        finer, _ = _split_or_reseed(prep.surface.points, part, patches, seed=seed, draw=n_round, device=device)
        if finer is part:
            break
        try:
            res2, coarse2, part2, labels2, more = _topology_rounds(prep, finer, k, first=False, device=device, seed=seed)
        except RuntimeError:
            break
        if ref is not None and _shape_differs(res2, ref) or ref is None and (_shape(res2)[0], _shape(res2)[2]) != (shape0[0], shape0[2]):
            break
        cur = (res2, coarse2, part2, labels2, refined + int(patches.size) + more)
        lost = _dropped_regions(prep, res2, part2.k, labels2)
        if lost.sum() < best_lost:
            best, best_lost = cur, int(lost.sum())
    if best_lost:
        # what the rounds could not join stands as a piece of its own where
        # it is a flap of open data (bun000, K = 400, seed 3: 12 patches that
        # no round gave a junction, 76 points 5.2 % of the diagonal off, median)
        res0, _, part0, _, refined0 = best
        try:
            alt = _mesh(prep, part0, k, refine_openings=False, flaps=True, device=device, seed=seed)
        except RuntimeError:
            alt = None
        if alt is not None and int(alt[0].stats["flaps"]) and int(alt[0].stats["genus"]) == int(res0.stats["genus"]) and (ref is None or not _shape_differs(alt[0], ref)):
            if int(_dropped_regions(prep, alt[0], part0.k, alt[2]).sum()) < best_lost:
                best = (alt[0], alt[1], part0, alt[2], refined0)
    return best, n_round


def _input_genus(surface: Surface) -> int | None:
    """The genus of an input mesh (None for a point cloud, or where the
    input mesh is not a manifold with a genus)."""
    if not surface.is_mesh:
        return None
    shape = surface.shape
    return None if shape is None or shape[0] < 0 else shape[0]


#: A patch with at least this share of its points on a border of the data
#: (and 2 points) is on the data's border.  Measured: patches without a
#: junction on the bunny's base (K = 800) 9-24 %; on its ears (K = 200, a
#: thin part) and on the closed rocker arm 0-2 of 5-26 points.
BORDER_PATCH_SHARE = 0.08


def _on_data_border(surface: Surface, labels: np.ndarray, which: np.ndarray) -> np.ndarray:
    """``(K',) bool``: patches of ``which`` (bool ``(K',)``) on a border of
    the data (:data:`BORDER_PATCH_SHARE`); a patch without a junction there
    is a ragged edge of open data, not a thin part, and is not refined
    (bunny, K = 800: a whole meshing round, about 0.17 s, for nothing)."""
    out = np.zeros(which.size, bool)
    if not which.any():
        return out
    idx = np.flatnonzero((labels >= 0) & which[np.maximum(labels, 0)])
    lab = labels[idx]
    on = np.bincount(lab[surface.border(idx)], minlength=which.size)
    tot = np.bincount(lab, minlength=which.size)
    out[which] = (on[which] >= 2) & (on[which] >= BORDER_PATCH_SHARE * tot[which])
    return out


#: A hole of the dual judged an opening of the data with less than this
#: share of its patches on the data's border is none: the data goes on
#: around it, and the patches are too coarse to follow (measured here: the
#: openings of bun000, the bunny's base, a disk and an open cylinder at 0.89
#: to 1.0; a double torus at K = 34, 2 patches round a tube, 0; the closed
#: rocker arm points at K = 231, seed 5895, a sampling gap 10 patches
#: round, 0.3, whose rows of samples give false border points).
FALSE_OPENING_SHARE = 0.5
#: ... and a patch counts as on the data's border with this many border
#: points (a lone one is the border test's noise: the rocker arm points,
#: K = 228, seed 62526, a 3-patch hole, 1 border point in each of 2 of 53)
FALSE_OPENING_POINTS = 2


def _false_openings(surface: Surface, labels: np.ndarray, dual) -> np.ndarray:
    """``(K',) bool``: patches on a border loop of the dual that lies off the
    data's border (:data:`FALSE_OPENING_SHARE`): they are refined.  Every
    loop counts, not only those judged openings (fandisk points, K = 571,
    seed 74034: a hole of 5 patches, none with a point on a border of the
    data, neither filled nor judged an opening, left genus 1 and a loop)."""
    out = np.zeros(int(labels.max()) + 1, bool)
    loops = [np.asarray(lp) for lp in boundary_loops(dual.faces)]
    for lp, share in zip(loops, border_shares(loops, labels, surface.border, FALSE_OPENING_POINTS)):
        if share < FALSE_OPENING_SHARE:
            out[lp] = True
    return out


def _unmeshed_pieces(surface: Surface, labels: np.ndarray, kept: np.ndarray, k: int) -> np.ndarray:
    """``(k,) bool``: patches on a connected piece of the data's graph
    where no patch got a mesh vertex."""
    _, comp = surface.components()
    m = labels >= 0
    meshed = np.zeros(int(comp.max()) + 1, bool)
    meshed[comp[m][kept[labels[m]]]] = True
    out = np.zeros(k, bool)
    out[labels[m][~meshed[comp[m]]]] = True
    return out


def _split_or_reseed(points: np.ndarray, part, patches: np.ndarray, *, seed: int, draw: int, device) -> tuple:
    """``part`` with ``patches`` split in two (:func:`partition.refine`), or,
    where none of them can be split, laid out anew from draw ``draw``
    (:func:`partition.reseed`); and whether it was the latter."""
    from .partition import refine, reseed

    finer = refine(points, part, patches, seed=seed, device=device)
    if finer is not part:
        return finer, False
    return reseed(points, part, patches, seed=seed + draw, device=device), True


def _patches_round(part_labels: np.ndarray, labels: np.ndarray, bad: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Partition patches round the (sub)patches ``bad (K',) bool`` of the
    points' ``labels (n,)``, with their neighbours (:func:`_coarse_patches`);
    an unlabelled point never makes its patch one of them."""
    sub = labels.copy()
    sub[sub < 0] = bad.size
    return _coarse_patches(part_labels, sub, np.r_[~bad, True], edges)


def _coarse_patches(part_labels: np.ndarray, sub_labels: np.ndarray, kept: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Partition patches to split: those holding points of a (sub)patch that
    got no mesh vertex, with their neighbours in the point graph."""
    m = sub_labels >= 0
    lost = np.zeros(sub_labels.shape[0], bool)
    lost[m] = ~kept[sub_labels[m]]
    if not lost.any():
        return np.zeros(0, np.int64)
    pl = part_labels.astype(np.int64)
    bad = np.zeros(int(pl.max()) + 1, bool)
    bad[pl[lost]] = True
    a, b = pl[edges[:, 0]], pl[edges[:, 1]]
    nb = bad.copy()
    nb[b[bad[a]]] = True
    nb[a[bad[b]]] = True
    return np.flatnonzero(nb)


def _dual_stage(prep: _Prepared, part, k: int, timings: dict[str, float], flip_valence: bool = True, wide: float | None = None,
                flaps: bool = False) -> tuple:
    """Subclusters, PAT and dual of a partition (stage times into
    ``timings``): the surface points' patches ``(n,)``, the subclustering's
    counts, the patch count, centroids ``(K', 3)``, adjacent pairs and their
    support, and the dual (``flip_valence``, ``wide``, ``flaps``: see :func:`build_dual`)."""
    surface = prep.surface
    sp = surface.points
    t0 = time.perf_counter()
    labels, sub = subcluster(part.labels, surface.edges, min_size=max(4, int(0.25 * sp.shape[0] / k)))
    kk = int(labels.max()) + 1
    cents, pnormals, counts = _patch_geometry(sp, labels, kk)
    timings["subcluster"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    pairs, support = patch_adjacency(labels, surface.edges, min_edges=1)
    timings["adjacency"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    # an input mesh's border is exact: a dual hole along it is an opening of
    # the data (bunny mesh, K = 800: 4 of its 5 base holes kept, 2 before).
    # A point cloud's border test is not as sure (the rocker arm's rows of
    # samples give false border points): its holes are judged by their fill
    dual = build_dual(cents, pnormals, pairs, sp, labels, tree=getattr(surface, "tree", None), border=surface.border if surface.is_mesh else None, strip_border=None if surface.is_mesh else surface.border,
                      flip_valence=flip_valence, wide=wide, flaps=flaps, edges=surface.edges)
    timings["polyhedron"] = time.perf_counter() - t0
    return labels, sub, kk, cents, pairs, support, dual


def _mesh(
    prep: _Prepared,
    part,
    k: int,
    *,
    device,
    seed: int,
    refine_openings: bool = True,
    wide: float | None = None,
    flaps: bool = False,
) -> tuple[TopologyResult, np.ndarray, np.ndarray]:
    """Stages after the partition: subclusters, PAT, dual, fan mesh (adaptation
    is :func:`_mesh_refined`'s, once on the final mesh); also the partition
    patches :func:`_coarse_patches` finds too coarse, and the surface
    points' patches ``(n,)`` (-1: none)."""
    timings = dict(prep.timings)
    surface = prep.surface
    timings["partition"] = part.timings["total"]
    labels, sub, kk, cents, pairs, support, dual = _dual_stage(prep, part, k, timings, wide=wide, flaps=flaps)

    t0 = time.perf_counter()
    df = dual.faces
    # the junction is the mid-point of its three centroids, projected using
    # only those patches' points (never the far side of a thin part)
    junctions = surface.project(cents[df].mean(axis=1), allowed=df, labels=labels)
    cproj = surface.project(cents, allowed=np.arange(kk)[:, None], labels=labels)
    fan = fan_triangulate(df, kk)
    if fan.size == 0:
        # dual triangles that share no edge (a double torus at K = 6-12)
        raise RuntimeError("no triangle mesh: no two junctions are joined (too few patches for this surface?)")
    verts = np.concatenate([cproj, junctions])
    vmap = np.full(verts.shape[0], -1, np.int64)
    vused = np.zeros(verts.shape[0], bool)
    vused[fan.reshape(-1)] = True
    vmap[vused] = np.arange(int(vused.sum()))
    verts = verts[vused]
    fan = vmap[fan]
    fan = orient_faces(fan, verts)
    # a patch whose centroid no fan triangle uses (isolated in the dual, or on
    # the border with a single junction) hands its points to a neighbour; then patch
    # ids are renumbered so that patch i is mesh vertex i, polygon i, centroid i
    kept = vused[:kk]
    verts, fan, band = _border_band(surface, labels, verts, fan, np.flatnonzero(kept))
    # a patch without a vertex beside an opening of the data is mostly a
    # ragged edge of open data, not a thin part: after the first round it is
    # not refined again (bunny, K = 800: 3 more rounds, 0.45 s, for nothing;
    # on the closed rocker arm one round does close holes first judged
    # openings)
    by_opening = np.zeros(kk, bool)
    # (an input mesh's border is exact: never refined there)
    if (not refine_openings or surface.is_mesh) and dual.opening is not None and dual.opening.any():
        op = dual.opening
        by_opening[pairs[:, 0][op[pairs[:, 1]]]] = True
        by_opening[pairs[:, 1][op[pairs[:, 0]]]] = True
    # a patch without a junction on an opening of the dual, or between just
    # two others (PAT degree 2), and on the data's border is a ragged edge of
    # open data: not refined at all (its points go to a neighbour, within a
    # patch).  Without these bounds a strip of bun000 (K = 1500, seed 2,
    # 3,125 points) was lost instead of refined
    on_rim = dual.opening if dual.opening is not None else np.zeros(kk, bool)
    deg = np.bincount(pairs.reshape(-1), minlength=kk)
    ragged = _on_data_border(surface, labels, ~kept & ((deg <= 2) | on_rim))
    if (ragged | by_opening).any():
        # a piece of the data with no meshed patch at all is not a ragged
        # edge (no neighbour takes its points): it is refined (bun000, K =
        # 400: a separate piece of 388 points in two patches was left
        # unmeshed, 12.4 % of the diagonal from the mesh)
        island = _unmeshed_pieces(surface, labels, kept, kk)
        ragged &= ~island
        by_opening &= ~island
    false_open = _false_openings(surface, labels, dual)
    coarse = _coarse_patches(part.labels, labels, (kept | by_opening | ragged) & ~false_open, surface.edges)
    if not kept.all():
        labels = _merge_unused(labels, kept, pairs, support)
    unmeshed = int(((labels >= 0) & ~kept[np.maximum(labels, 0)]).sum())
    labels = np.where((labels >= 0) & kept[np.maximum(labels, 0)], labels, -1)
    pid = np.cumsum(kept) - 1
    labels = np.where(labels >= 0, pid[np.maximum(labels, 0)], -1)
    polys = [vmap[p] for p, u in zip(patch_polygons(df, kk), kept) if u]
    if (band >= 0).any():
        # a border patch's polygon runs on round its new faces (its ring in the mesh)
        moved = np.flatnonzero(band[: len(polys)] >= 0)
        for x, ring in zip(moved.tolist(), vertex_rings(fan, moved)):
            polys[x] = ring
    timings["mesh"] = time.perf_counter() - t0

    timings["adapt"] = 0.0
    topo = analyse(verts, fan)
    if not topo.is_cts:
        raise RuntimeError(f"internal error: the triangle mesh is not a CTS ({', '.join(topo.problems())})")
    distinct_labels = np.full(prep.n_distinct, -1, np.int64)
    distinct_labels[np.flatnonzero(prep.keep)] = labels
    out_labels = distinct_labels[prep.inverse]
    stats = {
        **topo.counts(),
        "patches": int(kept.sum()),
        "patches_before_subclustering": k,
        "subclusters_split": sub["split"],
        "subclusters_merged": sub["merged"],
        "junctions_3": int(df.shape[0]),
        "junctions_4": int(_count_four_junctions(df, junctions, cents)),
        "outliers_dropped": prep.n_out + sub["dropped"],
        "unmeshed_points": unmeshed,
        "duplicates_merged": int(prep.n_work - prep.n_distinct),
        "input_subdivisions": prep.subdivisions,
        "isolated_patches": int(dual.stats.get("isolated_patches", 0)),
        "holes_filled": int(dual.stats.get("filled", 0)),
        "hinges_cut": int(dual.stats.get("hinges", 0)),
        "rejoin_faces": int(dual.stats.get("rejoined", 0)),
        "bridges": int(dual.stats.get("bridged", 0)),
        "flaps": int(dual.stats.get("flaps", 0)),
        "valence_flips": int(dual.stats.get("valence_flips", 0)),
        "border_band_vertices": int((band >= 0).sum()),
        "adapt_reverted_nodes": 0,
        "adapt_unfolded_faces": 0,
        "adapt_sliver_nodes": 0,
        "adapt_side_nodes": 0,
        "adapt_steep_nodes": 0,
        "adapt_crease_nodes": 0,
    }
    timings["total"] = sum(v for key, v in timings.items())
    centroids_out = cproj[kept]
    return TopologyResult(
        vertices=verts.copy(),
        faces=fan.astype(np.int64),
        polygons=polys,
        labels=out_labels,
        centroids=centroids_out,
        timings=timings,
        stats=stats,
        initial_vertices=verts,
        max_displacement=np.zeros(0),
        angle_histograms={"bins": ANGLE_BINS, "before": angle_histogram(verts, fan), "after": angle_histogram(verts, fan)},
        k=k,
        seed=seed,
        device=part.device,
        input_points=prep.pts_in,
        input_faces=prep.faces_in,
    ), coarse, labels


def _border_band(surface: Surface, labels: np.ndarray, verts: np.ndarray, fan: np.ndarray, patch_of: np.ndarray) -> tuple:
    """The fan mesh with its band out to the data's border
    (:func:`triangulation.border_band`): on open data the fan stops half a
    patch short of the border (bun000, K = 400: 7 % of its points over 1 %
    of the diagonal from the mesh).  ``patch_of (K',)``: the patch of each
    centroid vertex.  Returns the vertices, the faces and each old vertex's
    band vertex ``(V,)`` (-1: none)."""
    he = border_half_edges(fan)
    u, w, _ = he
    if u.size == 0:
        return verts, fan, np.full(verts.shape[0], -1, np.int64)
    nk = patch_of.size
    on = np.zeros(int(labels.max()) + 1, bool)
    ends = np.r_[u, w]
    on[patch_of[ends[ends < nk]]] = True
    idx = np.flatnonzero((labels >= 0) & on[np.maximum(labels, 0)])
    idx = idx[surface.border(idx)]
    e = border_points(verts, fan, nk, patch_of, surface.points[idx], labels[idx], half_edges=he)
    verts, fan, e_of = border_band(verts, fan, e, half_edges=he)
    return verts, fan, e_of


def _unique_rows(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of ``(n, 3)`` (lexicographic order) and, per input row,
    the index of its distinct row; a sort on the first coordinate, the rows
    that share it then lexsorted (the same order as a lexsort of all rows,
    which took 0.8 s of 10^6 points here, this 0.4; unique(axis=0) far more)."""
    x = np.ascontiguousarray(points[:, 0])
    order = np.argsort(x, kind="stable")
    xs = x[order]
    tie = np.r_[False, xs[1:] == xs[:-1]]
    tie[:-1] |= tie[1:]
    t = np.flatnonzero(tie)
    if t.size:
        # (stable, like the lexsort: equal rows keep their input order)
        sub = order[t]
        order[t] = sub[np.lexsort(points[sub].T[::-1])]
    srt = points[order]
    new = np.r_[True, (srt[1:] != srt[:-1]).any(axis=1)]
    ids = np.cumsum(new) - 1
    inverse = np.empty(points.shape[0], np.int64)
    inverse[order] = ids
    return srt[new], inverse


def _morton_order(points: np.ndarray) -> np.ndarray:
    """Permutation ``(n,)`` that sorts points along a Z-order curve (21 bits per axis)."""
    lo = points.min(axis=0)
    span = float(np.ptp(points, axis=0).max()) or 1.0
    q = np.minimum(((points - lo) / span * (2**21 - 1)).astype(np.uint64), np.uint64(2**21 - 1))
    # spread each axis's 21 bits three apart with the usual shift-and-mask
    # steps (5 per axis instead of a loop over the 63 bits; 35,000 points,
    # the argsort included: 9.7 -> 6.4 ms here)
    code = np.zeros(points.shape[0], np.uint64)
    for d in range(3):
        x = q[:, d].copy()
        for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F), (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
            x = (x | (x << np.uint64(shift))) & np.uint64(mask)
        code |= x << np.uint64(d)
    return np.argsort(code, kind="stable")


def _merge_unused(labels: np.ndarray, used: np.ndarray, pairs: np.ndarray, support: np.ndarray) -> np.ndarray:
    """Points of patches without a mesh vertex go to their best-supported
    neighbouring patch that has one (through chains of such patches, too);
    points of a piece with no such neighbour keep their unused label."""
    a = np.concatenate([pairs[:, 0], pairs[:, 1]])
    b = np.concatenate([pairs[:, 1], pairs[:, 0]])
    w = np.concatenate([support, support])
    m = ~used[a] & used[b]
    target = np.full(used.size, -1, np.int64)
    o = np.lexsort((-w[m], a[m]))
    aa, bb = a[m][o], b[m][o]
    first = np.r_[True, aa[1:] != aa[:-1]] if aa.size else np.zeros(0, bool)
    target[aa[first]] = bb[first]
    # follow chains: an unused patch next to an unused patch with a target
    for _ in range(used.size):
        m2 = ~used[a] & ~used[b] & (target[a] < 0) & (target[b] >= 0)
        if not m2.any():
            break
        target[a[m2]] = target[b[m2]]
    out = labels.copy()
    sel = (labels >= 0) & ~used[np.maximum(labels, 0)] & (target[np.maximum(labels, 0)] >= 0)
    out[sel] = target[labels[sel]]
    return out


def _count_four_junctions(dual_faces: np.ndarray, junctions: np.ndarray, cents: np.ndarray) -> int:
    """Pairs of dual triangles across an edge whose junction points nearly
    coincide (closer than a fifth of the mean patch spacing): four patches
    meeting at one place, represented as two triangles split along the
    Delaunay diagonal."""
    e, _, fa, fb, _ = face_adjacency(dual_faces)
    if fa.size == 0:
        return 0
    d = np.linalg.norm(junctions[fa] - junctions[fb], axis=1)
    spacing = np.linalg.norm(cents[e[:, 0]] - cents[e[:, 1]], axis=1).mean()
    return int((d < 0.2 * spacing).sum())
