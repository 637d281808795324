"""The surface models' border tests, and the refinement rule that relies on them."""

from __future__ import annotations

import numpy as np
import pytest

import shapes
from conftest import data_file
from topoest_cl import io
from topoest_cl.normals import point_normals
from topoest_cl.surface import MeshSurface, PointSurface


def test_point_border_is_the_rim_of_a_disk():
    p = shapes.disk(8000, seed=3)
    s = PointSurface(p, point_normals(p))
    b = s.border(np.arange(p.shape[0]))
    r = np.linalg.norm(p[:, :2], axis=1)
    spacing = float(np.median(s.spacing))  # the distance to the 8th neighbour
    assert b[r > 1.0 - 0.3 * spacing].mean() > 0.85  # the outermost ring
    assert not b[r < 1.0 - 2.0 * spacing].any()  # nothing inside


def test_border_project_onto_a_disks_rim():
    """Points near the rim go onto the line of the two border samples nearest
    them (on the rim to within the sampling's raggedness); the middle of
    the disk, with no border sample near, gets NaN."""
    p = shapes.disk(8000, seed=3)
    s = PointSurface(p, point_normals(p))
    ang = np.linspace(0.0, 2.0 * np.pi, 50, endpoint=False)
    q = np.c_[0.99 * np.cos(ang), 0.99 * np.sin(ang), np.zeros(50)]
    b = s.border_project(q)
    assert not np.isnan(b).any()
    spacing = float(np.median(s.spacing))
    assert np.abs(np.linalg.norm(b[:, :2], axis=1) - 1.0).max() < 2.0 * spacing
    assert np.isnan(s.border_project(np.zeros((1, 3)))).all()
    # mostly along the rim (the line through two samples of a ragged rim
    # can stand steeply on it: measured up to 0.93 of the radius' direction)
    _, d = s.border_line(q)
    assert np.median(np.abs(np.einsum("ij,ij->i", d[:, :2], q[:, :2] / 0.99))) < 0.4


def test_mesh_border_project_is_the_closest_point_on_the_border_edges():
    xs, ys = np.meshgrid(np.arange(5.0), np.arange(5.0))
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(25)]
    i = (np.arange(4)[None, :] + 5 * np.arange(4)[:, None]).ravel()
    f = np.concatenate([np.c_[i, i + 1, i + 6], np.c_[i, i + 6, i + 5]])
    s = MeshSurface(v, f, np.tile([0.0, 0.0, 1.0], (25, 1)))
    q = np.array([[2.3, -0.4, 0.1], [0.2, 1.7, 0.0], [4.6, 3.2, -0.2]])
    np.testing.assert_allclose(s.border_project(q), [[2.3, 0.0, 0.0], [0.0, 1.7, 0.0], [4.0, 3.2, 0.0]], atol=1e-12)
    _, d = s.border_line(q)  # the border edge's direction there
    np.testing.assert_allclose(np.abs(d), [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0]], atol=1e-12)
    closed = MeshSurface(*io.read_mesh(data_file("rocker-arm.obj")), np.zeros((1, 3)))
    assert np.isnan(closed.border_project(q)).all()


def test_point_border_answers_are_kept(monkeypatch):
    """The border test runs once per point: the meshing rounds, the dual's
    hole rules and the band ask again (bun000, K = 400: 0.98 -> 0.70 s)."""
    p = shapes.disk(4000, seed=5)
    s = PointSurface(p, point_normals(p))
    idx = np.arange(0, 4000, 3)
    expect = s.border_test(idx)
    asked = []
    real = s.border_test
    monkeypatch.setattr(s, "border_test", lambda i, *a: asked.append(len(i)) or real(i, *a))
    np.testing.assert_array_equal(s.border(idx), expect)
    np.testing.assert_array_equal(s.border(idx[::-1]), expect[::-1])
    np.testing.assert_array_equal(s.border(np.arange(4000))[idx], expect)
    assert asked == [idx.size, 4000 - idx.size]


def test_closed_surfaces_have_almost_no_point_border():
    for p in (shapes.sphere(8000, seed=1), shapes.torus(12000, seed=2)):
        s = PointSurface(p, point_normals(p))
        # random sampling leaves a rare wide gap (3 of 8,000 on the sphere)
        assert s.border(np.arange(p.shape[0])).mean() < 0.002


def test_anisotropic_rocker_arm_sampling_has_few_false_border_points():
    v, _ = io.read_mesh(data_file("rocker-arm.obj"))
    s = PointSurface(v, point_normals(v))
    assert s.border(np.arange(v.shape[0])).mean() < 0.03  # 1.2 % measured


def test_mesh_border_is_exact():
    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    s = MeshSurface(v, f, np.zeros_like(v))
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    u, c = np.unique(e, axis=0, return_counts=True)
    expect = np.zeros(v.shape[0], bool)
    expect[u[c == 1].ravel()] = True
    assert expect.sum() == 22 + 39 + 40 + 42 + 80  # the five holes in the base
    assert np.array_equal(s.border(np.arange(v.shape[0])), expect)


def test_ragged_border_patches_are_not_refined(bunny_points):
    """Patches without a junction on the bunny's open base are a ragged edge
    of the data: K = 800 runs no refinement round (it ran one, about 0.17 s,
    for 3-5 such patches), while the ears at K = 200, a thin part with no
    border, still are refined (test_thin_parts_narrower_than_a_patch...)."""
    from topoest_cl import estimate

    from topoest_cl.metrics import point_to_mesh

    for seed in (0, 1, 2):
        r = estimate(bunny_points, 800, seed=seed, adapt_iterations=0)
        assert r.stats["patches_refined"] == 0 and "refine" not in r.timings
        assert r.stats["genus"] == 0 and r.stats["boundary_loops"] >= 1
    # only patches on the rim, between two others, are excused: a strip of
    # the range view without junctions (3,125 points, 23.6 % of the diagonal
    # away) is refined again
    pts = io.read_points(data_file("bun000.ply"))
    r = estimate(pts, 1500, seed=2, adapt_iterations=0)
    d = np.abs(point_to_mesh(pts, r.vertices, r.faces)) / np.linalg.norm(np.ptp(pts, axis=0))
    assert r.stats["patches_refined"] > 0 and d.max() < 0.1 and (d > 0.05).sum() < 200  # 7.6 %, 61 points


def test_holes_along_an_input_mesh_border_stay_open():
    """The bunny mesh has five holes in its base (4-17 % of the diagonal
    across, a patch is about 3 %).  Its border is exact, so a hole of the
    dual along it is an opening: K = 800 keeps 4 of them (the smallest is
    covered by junctions), 1-2 before, while the closed rocker arm mesh
    stays closed."""
    from topoest_cl import estimate

    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    for seed in (0, 1):
        r = estimate((v, f), 800, seed=seed, adapt_iterations=0)
        assert r.stats["genus"] == 0 and r.stats["boundary_loops"] == 4
    v, f = io.read_mesh(data_file("rocker-arm.obj"))
    r = estimate((v, f), 800, adapt_iterations=0)
    assert r.stats["genus"] == 1 and r.stats["boundary_loops"] == 0


def test_border_share_counts_patches_with_a_border_point():
    from topoest_cl.polyhedron import BORDER_SHARE, border_share

    labels = np.array([0, 0, 1, 1, 2, 2, 3, -1])
    on = np.array([False, True, False, False, True, True, False, True])
    share = border_share(np.array([0, 1, 2, 3]), labels, lambda idx: on[idx])
    assert share == 0.5 and share >= BORDER_SHARE
    assert border_share(np.array([1, 3]), labels, lambda idx: on[idx]) == 0.0
    # several loops, one border test
    from topoest_cl.polyhedron import border_shares

    calls = []
    test = lambda idx: (calls.append(len(idx)), on[idx])[1]  # noqa: E731
    np.testing.assert_array_equal(border_shares([np.array([0, 1, 2, 3]), np.array([1, 3]), np.array([2])], labels, test), [0.5, 0.0, 1.0])
    assert calls == [7] and border_shares([], labels, test).size == 0
    # with least=2 a patch needs two border points (patch 2 has them, 0 one)
    np.testing.assert_array_equal(border_shares([np.array([0, 1, 2, 3])], labels, test, least=2), [0.25])


def test_fits_at_samples_reuse_the_neighbour_graph():
    """The fits at samples (:meth:`PointSurface.fit_rows`, the adaptation's
    projections) take each sample's neighbours from the graph's search: the
    same rows as a fit at the sample's place, with no KD-tree search."""
    p = shapes.torus(6000, seed=3)
    s = PointSurface(p, point_normals(p))
    idx = np.random.default_rng(1).integers(0, len(p), 500)
    ref = np.concatenate(s._fit(p[idx], None, None, 16), axis=1)

    class Counting:
        def __init__(self, tree):
            self.tree, self.calls = tree, 0

        def query(self, *a, **kw):
            self.calls += 1
            return self.tree.query(*a, **kw)

        def __getattr__(self, name):
            return getattr(self.tree, name)

    s.tree = Counting(s.tree)
    np.testing.assert_array_equal(s.fit_rows(idx), ref)
    assert s.tree.calls == 0
    # the NumPy reference still searches
    s2 = PointSurface(p, point_normals(p))
    s2.fit_kernel = False
    s2.tree = Counting(s2.tree)
    s2.fit_rows(idx[:50])
    assert s2.tree.calls == 1


@pytest.mark.parametrize("kernel", [True, False])
def test_fits_at_samples_are_made_once(monkeypatch, kernel):
    """A sample's fit is made on its first use and kept, on the device as in
    the reference: asked again, no fit is made, and a row comes out the same
    in any batch (the adaptation's projections ask hundreds of times)."""
    import importlib

    S = importlib.import_module("topoest_cl.surface")
    p = shapes.torus(6000, seed=3)
    normals = point_normals(p)
    s = PointSurface(p, normals)
    s.fit_kernel = kernel
    made = []
    real_kernel, real_ref = S.fit_quadrics, PointSurface._fit
    monkeypatch.setattr(S, "fit_quadrics", lambda *a, **kw: made.append(len(a[2])) or real_kernel(*a, **kw))
    monkeypatch.setattr(PointSurface, "_fit", lambda self, q, *a, **kw: made.append(len(q)) or real_ref(self, q, *a, **kw))
    rng = np.random.default_rng(2)
    idx = rng.integers(0, len(p), 500)
    first = s.fit_rows(idx)
    assert made == [np.unique(idx).size]
    np.testing.assert_array_equal(s.fit_rows(idx[::-1]), first[::-1])
    assert len(made) == 1
    more = rng.integers(0, len(p), 300)
    got = s.fit_rows(more)
    assert made[1] == np.setdiff1d(more, idx).size
    fresh = PointSurface(p, normals)
    fresh.fit_kernel = kernel
    np.testing.assert_array_equal(got, fresh.fit_rows(more))


def test_smooth_fits_keep_their_quadric():
    """The plane fallback (a quadric leaving its own disc by more than its
    radius; see test_thin_plate_rim_makes_no_spikes) leaves a sphere's fits,
    and the bunny's, curved."""
    p = shapes.sphere(4000)
    _, _, _, _, c, r = PointSurface(p, p)._fit(p[:200], None, None, 16)
    assert (np.abs(c[:, 0] + c[:, 2]) > 0.5).all() and (r > 0).all()  # mean curvature 1
    b = io.read_points(data_file("stanford-bunny.obj"))
    _, _, _, _, c, _ = PointSurface(b, point_normals(b))._fit(b[::10], None, None, 16)
    assert (np.abs(c[:, :3]).sum(axis=1) == 0).mean() < 0.002


def test_thin_plate_graph_keeps_its_faces_apart():
    """No graph edge joins the two faces of a 100 x 100 x 1 plate away from
    its rim: a PCA normal whose neighbours reach the other face is repaired
    first (10 such edges before, and a region of the top glued to the
    bottom); the data files' normals are left as they are."""
    from scipy.spatial import cKDTree

    from topoest_cl.surface import repair_normals

    p = shapes.thin_plate(200_000)
    raw = point_normals(p)
    s = PointSurface(p, raw)
    a, b = s.edges[:, 0], s.edges[:, 1]
    inner = (np.abs(p[a, :2]).max(axis=1) < 49) & (np.abs(p[b, :2]).max(axis=1) < 49)
    assert not (inner & (np.sign(p[a, 2]) != np.sign(p[b, 2]))).any()
    assert (np.abs((s.normals * raw).sum(axis=1)) < 0.9).sum() > 0
    for name in ("fandisk.obj", "bun000.ply"):  # a strip face two samples wide; a real scan's noise
        v = io.read_points(data_file(name))
        n = point_normals(v)
        nb = cKDTree(v).query(v, 17)[1][:, 1:]
        assert np.array_equal(repair_normals(n, nb), n), name


def test_sheet_variation_kernel_matches_numpy_reference(cl_device):
    """kernels/sheet.cl against the closed-form NumPy reference (itself
    against eigvalsh): a sparse thin plate (one sheet, two sheets, the rim's
    crease) and a sphere, far from the origin."""
    from scipy.spatial import cKDTree

    from topoest_cl.surface import sheet_variation, sheet_variation_reference

    p = np.r_[shapes.thin_plate(3000, size=20.0), shapes.sphere(2000) * 5 + [30.0, 0.0, 0.0]] + [1e3, -2e3, 5e2]
    _, nb = cKDTree(p).query(p, 17)
    nb = nb[:, 1:]
    q = p[nb] - p[nb].mean(axis=1, keepdims=True)
    w = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", q, q))
    ref = sheet_variation_reference(p, nb)
    np.testing.assert_allclose(ref, w[:, 0] / w.sum(axis=1), atol=1e-12)
    got = sheet_variation(p, nb, device=cl_device)
    np.testing.assert_allclose(got, ref, atol=2e-3)
    # both kinds occur: one sheet (near 0) and two (over the cut)
    from topoest_cl.surface import SHEET_VARIATION

    assert (ref < 0.01).sum() > 1000 and (ref > SHEET_VARIATION).sum() > 100


def test_local_normals_keep_to_one_sheet():
    """A thin plate sampled not much finer than it is thick: PCA normals
    whose 16 neighbours reach the other side tilt; those points take the
    normal of their 8 nearest (one side), so fewer are tilted.  A crease's
    normals (the rim, the fandisk) stay as they were where the new one
    would agree with the neighbours less."""
    from scipy.spatial import cKDTree

    from topoest_cl.surface import local_normals

    p = shapes.thin_plate(5000, size=20.0)  # median spacing 0.65, as 120,000 on 100 x 100
    nrm = point_normals(p)
    _, nb = cKDTree(p).query(p, 17)
    nb = nb[:, 1:]
    out = local_normals(p, nrm, nb)
    sheet = (np.abs(np.abs(p[:, 2]) - 0.5) < 1e-9) & (np.abs(p[:, :2]).max(axis=1) < 8.0)
    tilted = lambda n: int((np.abs(n[sheet, 2]) < np.cos(np.radians(30))).sum())  # noqa: E731
    assert tilted(nrm) >= 50 and tilted(out) <= tilted(nrm) // 5  # measured 111 -> 10
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-9)
    # the fandisk's creases: nothing changes
    v = io.read_points(data_file("fandisk.obj"))
    fn = point_normals(v)
    _, fnb = cKDTree(v).query(v, 17)
    np.testing.assert_array_equal(local_normals(v, fn, fnb[:, 1:]), fn)


def test_graph_edge_kernel_matches_numpy_reference(cl_device):
    """On a thin plate (edges across it are cut) with stray points above it
    (edges to them bridge a gap and are cut), far from the origin (the
    kernel centres the float32 coordinates)."""
    from scipy.spatial import cKDTree

    from topoest_cl.surface import graph_edges, graph_edges_reference

    rng = np.random.default_rng(4)
    p = np.r_[shapes.thin_plate(40000), np.c_[rng.uniform(0, 100, (30, 2)), np.full(30, 8.0)]]
    d, nb = cKDTree(p).query(p, 17)
    d, nb = d[:, 1:], nb[:, 1:]
    # the exact (unoriented) normals: the test is of the kernel, not of PCA
    nrm = np.zeros_like(p)
    nrm[np.arange(len(p)), np.argmax(np.abs(p) / [50.0, 50.0, 0.5], axis=1)] = 1.0
    nrm[-30:] = [0.0, 0.0, 1.0]
    sp = d[:, 8]
    ref = graph_edges_reference(p, nrm, nb, d, sp)
    got = graph_edges(p, nrm, nb, d, sp, device=cl_device)
    assert got.shape == nb.shape and got.dtype == bool
    # both cuts happen: across the plate (top to bottom), and over the stripe
    # the plate is centred, 1 thick; by its rim the PCA normals tilt
    sheet = (np.abs(p[:, 2]) == 0.5) & (np.abs(p[:, :2]).max(axis=1) < 45.0)
    across = sheet[:, None] & sheet[nb] & (np.abs(p[nb, 2] - p[:, None, 2]) > 0.5)
    over = (p[:, None, 2] == 8.0) != (p[nb, 2] == 8.0)  # stray point to plate
    p = p + [1e3, -2e3, 5e2]
    assert across.any() and over.any() and ref[across].mean() < 0.01 and not ref[over].any()
    assert ref.mean() > 0.5
    assert (got != ref).mean() < 1e-4  # float32: only edges at the very threshold may differ
    # and the other parameters reach the kernel
    ref2 = graph_edges_reference(p, nrm, nb, d, sp, tangent_cut=0.05, length_cut=1.2)
    got2 = graph_edges(p, nrm, nb, d, sp, tangent_cut=0.05, length_cut=1.2, device=cl_device)
    assert (got2 != ref2).mean() < 1e-4 and ref2.sum() < ref.sum()


def test_edge_list_kernel_matches_numpy_reference(cl_device):
    """kernels/edge_list.cl against the sort of every directed edge, on every
    device: the bunny's scan (2 % of its edges listed one way), a plate with
    stray points (edges cut by graph_edges), a grid (ties at the k-th
    distance), duplicate points (one may stand for another in its own row)
    and more neighbours than the kernel takes (the NumPy path)."""
    from scipy.spatial import cKDTree

    from topoest_cl.surface import EDGE_LIST_MAX_K, edge_list_reference, graph_edge_list, graph_edges

    v = io.read_points(data_file("bun000.ply"))[::4]
    rng = np.random.default_rng(4)
    plate = np.r_[shapes.thin_plate(20000), np.c_[rng.uniform(0, 100, (30, 2)), np.full(30, 8.0)]]
    grid = np.c_[np.mgrid[0:50, 0:50].reshape(2, -1).T * 0.5, np.zeros(2500)]
    clouds = [(v, 16), (plate, 16), (grid, 16), (np.r_[v[:3000], v[:200], v[:50]], 16), (v[:2000], EDGE_LIST_MAX_K + 2)]
    one_way = 0
    for p, k in clouds:
        d, nb = cKDTree(p).query(p, k + 1)
        d, nb = d[:, 1:], nb[:, 1:]
        nrm = point_normals(p)
        sp = d[:, k // 2]
        ok = graph_edges(p, nrm, nb, d, sp, device=cl_device)
        ref = edge_list_reference(nb, ok)
        got = graph_edge_list(p, nrm, nb, d, sp, device=cl_device)
        assert got.dtype == np.int64 and got.shape == ref.shape
        np.testing.assert_array_equal(got, ref)
        assert (ref[:, 0] < ref[:, 1]).all() and (np.diff(ref[:, 0] * len(p) + ref[:, 1]) > 0).all()
        # the edges of the rows: each listed one once, no other
        lo, hi = np.minimum(np.arange(len(p))[:, None], nb)[ok], np.maximum(np.arange(len(p))[:, None], nb)[ok]
        assert len(ref) == len(np.unique(lo * len(p) + hi)) - (lo == hi).sum()
        if k == 16:
            mutual = (nb[nb] == np.arange(len(p))[:, None, None]).any(axis=2)
            one_way += int((ok & ~mutual).sum())
    assert one_way > 0  # the kernel's own case occurred
    # the grid has ties at the k-th distance, which the kernel settles by j's row
    d, _ = cKDTree(grid).query(grid, 18)
    assert (d[:, 16] == d[:, 17]).any()


def _fits_both_ways(s: PointSurface, q: np.ndarray, allowed=None, labels=None):
    out = []
    for kernel in (False, True):
        s.fit_kernel = kernel
        fit = s._fit(q, allowed, labels, 16)
        out.append((s._evaluate(q, *fit)[0], fit))
    return out


def test_fit_kernel_matches_the_numpy_reference(cl_device):
    """kernels/fit.cl against PointSurface's NumPy fits, on every device: a
    thin plate (its one-sheet test at work by the rim), the same plate
    shrunk to 10^-3 and moved far off the origin (the damping of a fit
    10^-3 across, float32 on centred coordinates), with and without
    allowed patches."""
    plate = shapes.thin_plate(30000, seed=5)
    rng = np.random.default_rng(7)
    for p in (plate, plate * 1e-3 + [40.0, -25.0, 10.0]):
        s = PointSurface(p, point_normals(p), device=cl_device)
        diag = float(np.linalg.norm(np.ptp(p, axis=0)))
        i = rng.integers(0, len(p), 2000)
        q = p[i] + rng.normal(0.0, 0.5, (2000, 3)) * s.spacing[i, None]
        # patches: 8 x 8 columns of the plate (both sides and the rim in one)
        cell = np.floor((p[:, :2] - p[:, :2].min(axis=0)) / (np.ptp(p[:, :2], axis=0) / 8.0 + 1e-12)).astype(int)
        labels = np.minimum(cell[:, 0], 7) * 8 + np.minimum(cell[:, 1], 7)
        allowed = np.stack([labels[i], labels[rng.integers(0, len(p), 2000)], np.full(2000, -1)], axis=1)
        for a, lab in ((None, None), (allowed, labels)):
            (x_ref, f_ref), (x_k, f_k) = _fits_both_ways(s, q, a, lab)
            assert np.isfinite(x_k).all()
            d = np.linalg.norm(x_k - x_ref, axis=1) / diag
            assert d.max() < 1e-6, d.max()  # measured up to 7.5e-8
            # the same frame (up to sign) and radius
            assert (np.abs(np.einsum("ij,ij->i", f_k[3], f_ref[3])) > 0.999).mean() > 0.99
            np.testing.assert_allclose(f_k[5], f_ref[5], rtol=1e-4, atol=1e-6 * diag)
    # by the rim the one-sheet test drops the other side's points: without
    # it the fits differ (so the comparison above covered it)
    s = PointSurface(plate, point_normals(plate), device=cl_device)
    rim = np.flatnonzero(np.abs(plate[:, :2]).max(axis=1) > 49.7)[:300]
    q = plate[rim]
    base = _fits_both_ways(s, q)
    s.tangent_cut = 10.0
    loose = _fits_both_ways(s, q)
    for (x0, _), (x1, _) in zip(base, loose):
        assert np.linalg.norm(x1 - x0, axis=1).max() > 1e-3


def test_restricted_mesh_has_the_edges_of_its_faces():
    """MeshSurface.restrict takes the kept faces' edges from the mesh's own
    (no second edges_of): the same edges, face counts and corner edges as
    edges_of of the restricted faces, for the bunny's outliers dropped
    (1,113 vertices no face uses), a tenth of the vertices and nine tenths."""
    from topoest_cl.normals import mesh_normals
    from topoest_cl.pipeline import _drop_outliers
    from topoest_cl.topology import edges_of

    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    s = MeshSurface(v, f, mesh_normals(v, f))
    rng = np.random.default_rng(2)
    for keep in (_drop_outliers(s, 100), rng.random(len(v)) > 0.1, rng.random(len(v)) > 0.9):
        r = s.restrict(keep)
        e, c, corner = edges_of(r.faces)
        np.testing.assert_array_equal(r.edges, e)
        np.testing.assert_array_equal(r._edge_faces, c)
        np.testing.assert_array_equal(r._corner_edges, corner)
        assert (r.border(np.arange(len(r.points))) == np.isin(np.arange(len(r.points)), e[c == 1])).all()


def test_nearest_kernel_matches_the_kdtree(cl_device):
    """kernels/nearest.cl (SampleGrid) against the KD-tree, on every device
    with float64: a single range view (its cells grown to the cap), a thin
    plate, a flat grid of samples (ties, and a box with no depth),
    duplicate points and a cloud of five.  Where the grid answers, its
    sample is as near as the tree's, and the lowest index of those as near;
    near the surface it answers nearly always, far off it leaves the query
    to the tree, and PointSurface.nearest gives the tree's distances."""
    from scipy.spatial import cKDTree

    from topoest_cl.surface import GRID_CELLS_PER_SAMPLE, NEAREST_DEVICE_MIN, SampleGrid

    if not cl_device.has_fp64:
        pytest.skip(f"{cl_device.info.label} has no float64")
    rng = np.random.default_rng(11)
    view = io.read_points(data_file("bun000.ply"))
    # (shuffled: the samples' order is not the cells')
    flat = np.c_[np.mgrid[0:60, 0:60].reshape(2, -1).T * 0.5, np.zeros(3600)][rng.permutation(3600)]
    dup = np.r_[view[:3000], view[:400], view[:50]]
    clouds = [view, shapes.thin_plate(20000, seed=3), flat, dup, rng.normal(size=(5, 3))]
    for p in clouds:
        tree = cKDTree(p)
        sp = np.median(tree.query(p, 2)[0][:, 1])
        grid = SampleGrid(p, 3.0 * sp, cl_device)
        assert int(np.prod(grid.shape)) <= GRID_CELLS_PER_SAMPLE * len(p) + 27
        diag = float(np.linalg.norm(np.ptp(p, axis=0)))
        i = rng.integers(0, len(p), 3000)
        near = p[i] + rng.normal(0.0, 0.3 * sp, (3000, 3))
        far = p[i[:500]] + rng.normal(0.0, 2.0 * diag, (500, 3))
        # (on the flat grid: midway between four samples, some in other cells)
        mid = p[i] + [0.25, 0.25, 0.0] if p is flat else p[i]
        for q, at_least in ((p[i], 0.99), (near, 0.97), (far, 0.0), (mid, 0.99)):
            got = grid.query(q)
            ok = got >= 0
            assert got.dtype == np.int64 and ok.mean() >= at_least, ok.mean()
            d_ref = np.linalg.norm(p[tree.query(q)[1]] - q, axis=1)
            np.testing.assert_array_equal(np.linalg.norm(p[got[ok]] - q[ok], axis=1), d_ref[ok])
            # of the samples as near, the lowest index
            tie = np.linalg.norm(p[None, :, :] - q[ok][:200, None, :], axis=2) == d_ref[ok][:200, None]
            np.testing.assert_array_equal(got[ok][:200], np.argmax(tie, axis=1))
        assert not (grid.query(far) >= 0).all() or len(p) == 5
    # the duplicates' rows: their lowest index, which the tree need not give
    grid = SampleGrid(dup, 0.01, cl_device)
    assert (grid.query(view[:400]) == np.arange(400)).all()
    # a flat box: one cell deep
    assert SampleGrid(flat, 1.5, cl_device).shape[2] == 1
    # the surface asks the grid from NEAREST_DEVICE_MIN queries on, the tree where it cannot tell
    s = PointSurface(view, point_normals(view), device=cl_device)
    q = np.r_[view[:NEAREST_DEVICE_MIN] + 1e-4, view[:10] + 1.0]
    got = s.nearest(q)
    assert isinstance(s._grid, SampleGrid)
    s.nearest_kernel = False
    np.testing.assert_array_equal(np.linalg.norm(view[got] - q, axis=1), np.linalg.norm(view[s.nearest(q)] - q, axis=1))


@pytest.mark.parametrize("name", ["stanford-bunny.obj", "rocker-arm.obj", "fandisk.obj"])
def test_oriented_normals_agree_with_the_input_mesh(name):
    """The PCA normals oriented along the graph: within each region every
    point whose normal is within 60 degrees of the input mesh's normal
    there (up to sign) is turned the same way as it, up to one sign for the
    region; one region holds nearly all the points (measured: all of them
    on the bunny and the rocker arm, 6,475 of 6,475 on the fandisk)."""
    from topoest_cl.normals import mesh_normals

    v, f = io.read_mesh(data_file(name))
    on, region = PointSurface(v, point_normals(v)).oriented_normals()
    assert np.allclose(np.linalg.norm(on, axis=1), 1.0)
    d = (on * mesh_normals(v, f)).sum(axis=1)
    sure = np.abs(d) > 0.5
    pos = np.bincount(region, weights=sure & (d > 0))
    neg = np.bincount(region, weights=sure & (d < 0))
    assert np.minimum(pos, neg).sum() == 0
    assert np.bincount(region).max() >= 0.99 * len(v)


def test_orientation_follows_the_graph_and_stops_at_a_crease():
    """Random signs on exact normals: a sphere comes out with one sign
    throughout; two planes at right angles, their normals given exactly,
    are two regions, each with one sign."""
    from scipy.spatial import cKDTree

    from topoest_cl.normals import orient_normals

    rng = np.random.default_rng(3)
    p = shapes.sphere()
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    flips = np.where(rng.random(len(p)) < 0.5, -1.0, 1.0)
    nb = cKDTree(p).query(p, 9)[1][:, 1:]
    edges = np.stack([np.repeat(np.arange(len(p)), 8), nb.reshape(-1)], 1)
    sign, region = orient_normals(n * flips[:, None], edges)
    s = sign * flips
    assert np.unique(region).size == 1 and np.abs(s.sum()) == len(p)
    u, w = rng.uniform(0, 1, (2, 2000))
    q = np.concatenate([np.c_[u[:1000], w[:1000], 0 * u[:1000]], np.c_[u[1000:], 0 * u[1000:], -w[1000:]]])
    m = np.concatenate([np.tile([0.0, 0.0, 1.0], (1000, 1)), np.tile([0.0, 1.0, 0.0], (1000, 1))])
    flips = np.where(rng.random(len(q)) < 0.5, -1.0, 1.0)
    nb = cKDTree(q).query(q, 9)[1][:, 1:]
    edges = np.stack([np.repeat(np.arange(len(q)), 8), nb.reshape(-1)], 1)
    sign, region = orient_normals(m * flips[:, None], edges)
    s = sign * flips
    assert np.unique(region).size == 2 and np.unique(region[:1000]).size == 1 and np.unique(region[1000:]).size == 1
    assert np.abs(s[:1000].sum()) == 1000 and np.abs(s[1000:].sum()) == 1000


def test_mesh_surface_builds_its_kdtree_once(monkeypatch):
    """An input mesh's KD-tree of its vertices is built on first use and
    kept: every topology round's dual asks one (the bunny mesh at K = 61
    runs 4 rounds without the adaptation, 8 with its fold rounds, and built
    a tree of its 34,834 vertices in each).  The kept tree answers as a new
    one does."""
    import scipy.spatial

    from topoest_cl import estimate
    from topoest_cl import surface as surface_mod
    from topoest_cl.normals import mesh_normals

    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    s = MeshSurface(v, f, mesh_normals(v, f))
    q = np.random.default_rng(0).random((50, 3)) * np.ptp(v, axis=0) + v.min(axis=0)
    assert s.tree is s.tree
    np.testing.assert_array_equal(s.tree.query(q, 4)[1], scipy.spatial.cKDTree(v).query(q, 4)[1])

    built = []
    real = scipy.spatial.cKDTree

    class Counting(real):
        def __init__(self, data, *args, **kwargs):
            built.append(len(data))
            super().__init__(data, *args, **kwargs)

    monkeypatch.setattr(scipy.spatial, "cKDTree", Counting)
    monkeypatch.setattr(surface_mod, "cKDTree", Counting)
    r = estimate((v, f), 61, adapt_iterations=0)
    assert r.stats["patches"] > 61  # refinement rounds ran (the ears)
    used = int(np.unique(f).size)
    assert sum(n >= used for n in built) == 1, built
