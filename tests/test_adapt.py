"""Mesh adaptation (paper §V): the OpenCL spring step, its NumPy reference, and what it must achieve."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import shapes
from conftest import data_file
from topoest_cl import estimate, io
from topoest_cl.adapt import SpringKernel, adapt, csr_adjacency, rest_lengths, spring_step_reference
from topoest_cl.normals import point_normals
from topoest_cl.surface import PointSurface
from topoest_cl.topology import edges_of


@pytest.fixture(scope="module")
def fan_mesh():
    p = shapes.sphere(8000)
    r = estimate(p, 150, adapt_iterations=0)
    return r.vertices, r.faces, PointSurface(p, point_normals(p))


def test_rest_lengths_follow_eqs_11_12():
    # two triangles sharing an edge: areas 0.5 and 2
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 2, 0]], float)
    f = np.array([[0, 1, 2], [1, 3, 2]])
    e, rest = rest_lengths(v, f)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    side = np.sqrt(4 * np.sqrt(3) / 3 * area)
    shared = np.flatnonzero((e == [1, 2]).all(1))[0]
    assert rest[shared] == pytest.approx(side.mean())
    assert rest[np.flatnonzero((e == [0, 1]).all(1))[0]] == pytest.approx(side[0])
    # an equilateral triangle's own side
    t = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    assert np.allclose(rest_lengths(t, np.array([[0, 1, 2]]))[1], 1.0)


def test_rest_length_kernel_matches_numpy_reference(cl_device, fan_mesh):
    """kernels/rest.cl renews the rest lengths on the device: per CSR slot,
    the mean equilateral side over its edge's faces (one face on a border)."""
    from topoest_cl.adapt import edge_faces
    from topoest_cl.topology import edges_of

    v, f, _ = fan_mesh
    rng = np.random.default_rng(3)
    f = f[rng.permutation(len(f))[30:]]  # holes: border edges with one face
    x = v + rng.normal(scale=0.01, size=v.shape)
    eof = edges_of(f)
    e, rest = rest_lengths(x, f, eof)
    assert (eof[1] == 1).sum() > 50 and (eof[1] == 2).any()
    indptr, nbr, slot_edge = csr_adjacency(len(x), e, np.arange(len(e), dtype=np.float64))
    slot_edge = slot_edge.astype(np.int64)
    ef = edge_faces(eof[2], len(e))
    # each edge's faces hold it, and the border's second is -1
    for j in range(2):
        has = ef[:, j] >= 0
        assert (eof[2][ef[has, j]] == np.arange(len(e))[has, None]).any(axis=1).all()
    assert ((ef[:, 1] < 0) == (eof[1] == 1)).all()
    sf = ef[slot_edge]
    out, sides = cl_device.empty(4 * len(sf)), cl_device.empty(4 * len(f))
    ls, lf = cl_device.local_size("rest_lengths"), cl_device.local_size("face_sides")
    cl_device.run(cl_device.kernel("rest", "face_sides"), "face_sides", -(-len(f) // lf) * lf,
                  cl_device.to_device(SpringKernel._f4(x)), cl_device.to_device(f.astype(np.int32)), np.int32(len(f)), sides)
    # each face's side: that of the equilateral triangle of its area
    area = 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]), axis=1)
    np.testing.assert_allclose(cl_device.read(sides, np.empty(len(f), np.float32)), np.sqrt(4.0 / np.sqrt(3.0) * area), rtol=1e-5)
    cl_device.run(cl_device.kernel("rest", "rest_lengths"), "rest_lengths", -(-len(sf) // ls) * ls,
                  sides, cl_device.to_device(sf.astype(np.int32)), np.int32(len(sf)), out)
    got = cl_device.read(out, np.empty(len(sf), np.float32))
    np.testing.assert_allclose(got, rest[slot_edge], rtol=1e-5)


def test_spring_kernel_matches_numpy_reference(cl_device, fan_mesh):
    v, f, surf = fan_mesh
    rng = np.random.default_rng(0)
    x = v - v.mean(0)
    e, rest = rest_lengths(x, f)
    indptr, nbr, rs = csr_adjacency(len(x), e, rest * rng.uniform(0.8, 1.2, len(rest)))
    nrm = x / np.linalg.norm(x, axis=1, keepdims=True)
    # 10 % border nodes sliding along random directions, a third of them corners
    line = np.zeros((len(x), 4))
    on_line = rng.random(len(x)) < 0.1
    t = rng.normal(size=x.shape)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    fixed = on_line & (rng.random(len(x)) < 0.33)
    line[on_line, 3] = 1.0
    line[on_line & ~fixed, :3] = t[on_line & ~fixed]
    vel = rng.normal(scale=1e-3, size=x.shape)
    vel -= (vel * nrm).sum(1, keepdims=True) * nrm
    vel[on_line] = ((vel * t).sum(1, keepdims=True) * t)[on_line]
    kern = SpringKernel(cl_device, indptr, nbr, rs, line)
    kern.set_velocity(vel)
    xk = kern.step(x, nrm, 1.0, 0.2, 0.01, 0.05)
    vk = kern.velocity()
    vr, xr = spring_step_reference(x, vel, nrm, indptr, nbr, rs, line, 1.0, 0.2, 0.01, 0.05)
    scale = np.abs(xr - x).max()
    assert scale > 0
    np.testing.assert_allclose(xk, xr, atol=1e-5 * scale + 1e-6)
    np.testing.assert_allclose(vk, vr, atol=1e-4 * np.abs(vr).max())
    assert np.all(xk[fixed] == x[fixed].astype(np.float32))
    slide = on_line & ~fixed
    d = xr[slide] - x[slide]
    assert np.abs(d - (d * t[slide]).sum(1, keepdims=True) * t[slide]).max() < 1e-9 * scale + 1e-12  # along the line only
    assert np.abs((d * t[slide]).sum(1)).max() > 0


def test_quadric_is_not_extrapolated_beyond_its_radius():
    """z = u^2 fitted within radius 1: at u = 10 the surface is taken level
    at z = 1 (extrapolated it would be 100, the spikes a thin plate's rim
    used to give), with the plane's normal; inside the radius it is exact."""
    mu, e1, e2, nrm = (np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]]), np.array([[0.0, 0, 1]]))
    coef, rho = np.array([[1.0, 0, 0, 0, 0, 0]]), np.array([1.0])
    p, n = PointSurface._evaluate(np.array([[10.0, 0, 5]]), mu, e1, e2, nrm, coef, rho)
    np.testing.assert_allclose(p, [[10.0, 0, 1]])
    np.testing.assert_allclose(n, [[0.0, 0, 1]], atol=1e-12)
    p, n = PointSurface._evaluate(np.array([[0.5, 0, 5]]), mu, e1, e2, nrm, coef, rho)
    np.testing.assert_allclose(p, [[0.5, 0, 0.25]])
    np.testing.assert_allclose(n, [[-1.0, 0, 1]] / np.sqrt(2))


def test_projection_kernel_matches_numpy_reference(cl_device, fan_mesh):
    from topoest_cl.adapt import SpringKernel, project_nodes_reference

    v, f, surf = fan_mesh
    rng = np.random.default_rng(1)
    q = v + rng.normal(scale=0.01, size=v.shape)  # nodes a little off the unit sphere
    fit = surf.fit_rows(surf.nearest(q)).astype(np.float32).astype(np.float64)
    # a tenth of them far out in their fit's plane, beyond its radius
    far = rng.random(len(v)) < 0.1
    q[far] += 3.0 * fit[far, 18:19] * fit[far, 3:6]
    n_prev = v * np.where(rng.random(len(v)) < 0.5, -1.0, 1.0)[:, None]  # both sides: the kernel turns to them
    fixed = rng.random(len(v)) < 0.05
    n, nb = len(v), 16 * len(v)
    kern = cl_device.kernel("project", "project_nodes")
    ls = cl_device.local_size("project_nodes")
    bufs = [cl_device.to_device(SpringKernel._f4(a)) for a in (q, v, n_prev)]
    fitb, fixb = cl_device.to_device(fit.astype(np.float32)), cl_device.to_device(fixed.astype(np.int32))
    xo, no, db = cl_device.empty(nb), cl_device.empty(nb), cl_device.empty(4 * (n + 7))
    cl_device.run(kern, "project_nodes", -(-n // ls) * ls, bufs[0], fitb, bufs[1], bufs[2], fixb, np.int32(n), xo, no, db, np.int32(7))
    out4 = np.empty((n, 4), np.float32)
    xk = cl_device.read(xo, out4.copy())[:, :3]
    nk = cl_device.read(no, out4.copy())[:, :3]
    dk = cl_device.read(db, np.empty(n + 7, np.float32))[7:]
    xr, nr, dr = project_nodes_reference(q, fit, v, n_prev, fixed)
    np.testing.assert_allclose(xk, xr, atol=2e-5)
    np.testing.assert_allclose(nk, nr, atol=2e-4)
    np.testing.assert_allclose(dk, dr, atol=2e-5)
    assert np.abs(np.linalg.norm(xr[~fixed & ~far], axis=1) - 1).max() < 2e-3  # back on the sphere
    assert np.all(xk[fixed] == v[fixed].astype(np.float32)) and np.all(dk[fixed] == 0)
    assert ((nk * n_prev).sum(1) > 0).all()


@pytest.fixture(scope="module")
def rocker_mesh():
    from topoest_cl.normals import mesh_normals
    from topoest_cl.surface import MeshSurface

    v, f = io.read_mesh(data_file("rocker-arm.obj"))
    return v, f, MeshSurface(v, f, mesh_normals(v, f))


def test_closest_on_triangles_is_the_closest_point():
    from topoest_cl.surface import closest_on_triangles

    rng = np.random.default_rng(5)
    a, b, c = (rng.normal(size=(400, 3)) for _ in range(3))
    a[:20] = b[:20] = c[:20]  # a point triangle
    c[20:40] = 2 * b[20:40] - a[20:40]  # a segment
    p = rng.normal(scale=2.0, size=(400, 3))
    got = closest_on_triangles(p, a, b, c)
    # against a dense sampling of each triangle: never farther, and on it
    w = rng.dirichlet(np.ones(3), size=4000)
    samples = w[None, :, 0:1] * a[:, None] + w[None, :, 1:2] * b[:, None] + w[None, :, 2:3] * c[:, None]
    d_got = np.linalg.norm(got - p, axis=1)
    d_best = np.linalg.norm(samples - p[:, None], axis=2).min(axis=1)
    assert (d_got <= d_best + 1e-9).all() and (d_best - d_got).max() < 0.1
    # barycentric coordinates of the result: on the triangle
    n = np.cross(b - a, c - a)
    good = np.linalg.norm(n, axis=1) > 1e-9
    off_plane = np.abs(np.einsum("ij,ij->i", got - a, n))[good] / np.linalg.norm(n[good], axis=1)
    assert off_plane.max() < 1e-9
    np.testing.assert_allclose(got[:20], a[:20])


def test_mesh_projection_kernel_matches_numpy_reference(cl_device, rocker_mesh):
    from topoest_cl.adapt import SpringKernel, project_mesh_reference

    v, f, surf = rocker_mesh
    fn, ptr, idx, mf = surf.triangle_table()
    rng = np.random.default_rng(3)
    n = 3000
    base = surf.project(v[rng.choice(len(v), n, replace=False)] + rng.normal(scale=0.3, size=(n, 3)))
    hint = surf.closest_vertices(base)
    # a third start a ring or two away: the search walks from there
    for _ in range(2):
        off = rng.random(n) < 0.33
        hint[off] = mf[idx[ptr[hint[off]]], rng.integers(0, 3, off.sum())]
    q = base + rng.normal(scale=0.05, size=(n, 3))
    x_prev, n_prev = base, fn[rng.integers(0, len(fn), n)]
    fixed = rng.random(n) < 0.05
    centre = v.mean(0)
    mv = (v - centre).astype(np.float32).astype(np.float64)
    qc, xc = q - centre, x_prev - centre
    kern = cl_device.kernel("project_mesh", "project_mesh_nodes")
    ls = cl_device.local_size("project_mesh_nodes")
    f4 = SpringKernel._f4
    hb = cl_device.empty(4 * n)
    cl_device.write(hb, hint.astype(np.int32))
    args = [cl_device.to_device(f4(qc)), hb, cl_device.to_device(f4(mv)), cl_device.to_device(mf.astype(np.int32).reshape(-1)),
            cl_device.to_device(f4(fn)), cl_device.to_device(ptr.astype(np.int32)), cl_device.to_device(idx.astype(np.int32)),
            cl_device.to_device(f4(xc)), cl_device.to_device(f4(n_prev)), cl_device.to_device(fixed.astype(np.int32))]
    xo, no, db = cl_device.empty(16 * n), cl_device.empty(16 * n), cl_device.empty(4 * (n + 5))
    cl_device.run(kern, "project_mesh_nodes", -(-n // ls) * ls, *args, np.int32(n), xo, no, db, np.int32(5))
    out4 = np.empty((n, 4), np.float32)
    xk, nk = cl_device.read(xo, out4.copy())[:, :3], cl_device.read(no, out4.copy())[:, :3]
    hk = cl_device.read(hb, np.empty(n, np.int32))
    dk = cl_device.read(db, np.empty(n + 5, np.float32))[5:]
    qr = f4(qc)[:, :3].astype(np.float64)
    xr, nr, dr, hr = project_mesh_reference(qr, hint, mv, mf, fn, ptr, idx, f4(xc)[:, :3].astype(np.float64), n_prev, fixed)
    diag = np.linalg.norm(np.ptp(v, axis=0))
    np.testing.assert_allclose(xk, xr, atol=1e-5 * diag)
    np.testing.assert_allclose(dk, dr, atol=1e-5 * diag)
    same = hk == hr  # a tie may pick another triangle with the same point
    assert same.mean() > 0.99
    np.testing.assert_allclose(nk[same], nr[same], atol=1e-5)
    assert np.all(xk[fixed] == f4(xc)[fixed, :3]) and np.all(dk[fixed] == 0) and np.all(hk[fixed] == hint[fixed])
    # on the input mesh, and no farther than the vertex the search started from
    free = ~fixed
    assert surf._closest(xr[free] + centre)["points"].numpy().shape == (free.sum(), 3)
    on = np.linalg.norm(surf.project(xr[free] + centre) - (xr[free] + centre), axis=1)
    assert on.max() < 1e-5 * diag
    assert (np.linalg.norm(xr - qr, axis=1)[free] <= np.linalg.norm(mv[hint] - qr, axis=1)[free] + 1e-9).all()


def test_mesh_input_kernel_and_reference_runs_agree(rocker_mesh):
    """The device loop (walking search on the input mesh) and the host
    reference (exact closest points) adapt alike and both end on the mesh."""
    from topoest_cl.report import quality

    v, f, surf = rocker_mesh
    r = estimate((v, f), 300, adapt_iterations=0)
    a = adapt(r.vertices, r.faces, surf, iterations=50)
    b = adapt(r.vertices, r.faces, surf, iterations=50, use_kernel=False)
    qa, qb = quality(a.vertices, r.faces), quality(b.vertices, r.faces)
    assert abs(qa["angles_45_75"] - qb["angles_45_75"]) < 0.02 and abs(qa["mean_q"] - qb["mean_q"]) < 0.005
    diag = np.linalg.norm(np.ptp(v, axis=0))
    for x in (a.vertices, b.vertices):
        assert np.linalg.norm(surf.project(x) - x, axis=1).max() < 1e-5 * diag
    assert np.median(np.linalg.norm(a.vertices - b.vertices, axis=1)) < 0.01 * diag


def test_fold_kernels_match_numpy_reference(cl_device, fan_mesh):
    from topoest_cl.adapt import SpringKernel, _face_normals, fold_check_reference

    v, f, _ = fan_mesh
    rng = np.random.default_rng(2)
    x = v + rng.normal(scale=0.04, size=v.shape)  # rough enough to fold some faces
    nrm = v * np.where(rng.random(len(v)) < 0.02, -1.0, 1.0)[:, None]
    ref = _face_normals(v, f)
    was = rng.random(len(f)) < 0.1
    # the step's start: a few faces squeezed flatter than they end (a
    # collapse only where Q drops below Q_MIN during the step)
    from topoest_cl.adapt import Q_MIN
    from topoest_cl.report import triangle_quality as _quality

    x0 = x.copy()
    squeeze = rng.choice(len(f), 40, replace=False)
    x[f[squeeze, 0]] = 0.5 * (x[f[squeeze, 1]] + x[f[squeeze, 2]]) + 0.01 * (x[f[squeeze, 0]] - x[f[squeeze, 1]])
    fold_r, against_r = fold_check_reference(x, nrm, f, ref, was, x0)
    collapse = (_quality(x, f) < Q_MIN) & (_quality(x, f) < _quality(x0, f))
    assert collapse.sum() >= 20 and fold_r[collapse].all()
    assert not np.array_equal(fold_r, fold_check_reference(x, nrm, f, ref, was)[0])
    assert 0 < fold_r.sum() < len(f) // 2 and against_r.any()
    n, t = len(v), len(f)
    fk, rk = cl_device.kernel("folds", "fold_check"), cl_device.kernel("folds", "revert_nodes")
    xb, nb = cl_device.to_device(SpringKernel._f4(x)), cl_device.to_device(SpringKernel._f4(nrm))
    fb = cl_device.to_device(f.astype(np.int32))
    refb, wasb = cl_device.to_device(SpringKernel._f4(ref)), cl_device.to_device(was.astype(np.uint8))
    foldb, agb = cl_device.empty(t), cl_device.empty(t)
    ls = cl_device.local_size("fold_check")
    x0b = cl_device.to_device(SpringKernel._f4(x0))
    # the check's "any fold" flag: set in its own slot only
    flags = cl_device.to_device(np.zeros(6, np.int32))
    nostop = cl_device.to_device(np.zeros(n, np.uint8))
    first = (nostop, np.int32(0), np.int32(-1))  # a step's first check: no flag before it
    cl_device.run(fk, "fold_check", -(-t // ls) * ls, xb, x0b, np.float32(Q_MIN), nb, fb, refb, wasb, np.int32(t), foldb, agb, flags, *first, np.int32(2))
    fold_k = cl_device.read(foldb, np.empty(t, np.uint8)).astype(bool)
    ag_k = cl_device.read(agb, np.empty(t, np.uint8)).astype(bool)
    np.testing.assert_array_equal(fold_k, fold_r)
    np.testing.assert_array_equal(ag_k, against_r)
    np.testing.assert_array_equal(cl_device.read(flags, np.empty(6, np.int32)), [0, 0, 1, 0, 0, 0])
    # and not at all where no face folds (every position as before the step)
    assert not fold_check_reference(v, v, f, ref, np.zeros(len(f), bool), v)[0].any()
    vb = cl_device.to_device(SpringKernel._f4(v))
    cl_device.run(fk, "fold_check", -(-t // ls) * ls, vb, vb, np.float32(Q_MIN), vb, fb, refb,
                  cl_device.to_device(np.zeros(t, np.uint8)), np.int32(t), cl_device.empty(t), cl_device.empty(t), flags, *first, np.int32(3))
    assert cl_device.read(flags, np.empty(6, np.int32))[3] == 0
    # undo: every node of a folded face goes back, with zero velocity and
    # move; nothing moves where the flag it is given is not set
    order = np.argsort(f.reshape(-1), kind="stable")
    ptr = np.r_[0, np.cumsum(np.bincount(f.reshape(-1), minlength=n))]
    x_prev = v.copy()
    xnb, nnb = cl_device.empty(16 * n), cl_device.empty(16 * n)
    cl_device.write(xnb, SpringKernel._f4(x))
    cl_device.write(nnb, SpringKernel._f4(nrm))
    vel = cl_device.empty(16 * n)
    cl_device.write(vel, np.ones((n, 4), np.float32))
    stopb, dispb = cl_device.empty(2 * n), cl_device.empty(8 * n)
    cl_device.write(stopb, np.zeros(2 * n, np.uint8))
    cl_device.write(dispb, np.ones(2 * n, np.float32))
    lr = cl_device.local_size("revert_nodes")
    vf = (cl_device.to_device(ptr.astype(np.int32)), cl_device.to_device((order // 3).astype(np.int32)), foldb)
    prev = (cl_device.to_device(SpringKernel._f4(x_prev)), cl_device.to_device(SpringKernel._f4(v)), np.int32(n), xnb, nnb, vel, stopb, dispb, flags)
    cl_device.run(rk, "revert_nodes", -(-n // lr) * lr, *vf, *prev, np.int32(3), np.int32(n))
    assert not cl_device.read(stopb, np.empty(2 * n, np.uint8)).any()
    cl_device.run(rk, "revert_nodes", -(-n // lr) * lr, *vf, *prev, np.int32(2), np.int32(n))
    bad = np.zeros(n, bool)
    bad[f[fold_r].reshape(-1)] = True
    xk = cl_device.read(xnb, np.empty((n, 4), np.float32))[:, :3]
    np.testing.assert_array_equal(xk[bad], x_prev[bad].astype(np.float32))
    np.testing.assert_array_equal(xk[~bad], x[~bad].astype(np.float32))
    stop = cl_device.read(stopb, np.empty(2 * n, np.uint8))
    np.testing.assert_array_equal(stop[n:].astype(bool), bad)
    assert not stop[:n].any()
    vk = cl_device.read(vel, np.empty((n, 4), np.float32))
    assert (vk[bad] == 0).all() and (vk[~bad] == 1).all()
    dk = cl_device.read(dispb, np.empty(2 * n, np.float32))
    assert (dk[n:][bad] == 0).all() and (dk[n:][~bad] == 1).all() and (dk[:n] == 1).all()
    # the re-check after the undo: as a full check of the undone positions,
    # with a flag of its own where a fold is left; nothing where the flag
    # before it is not set
    xu = x.copy()
    xu[bad] = x_prev[bad]
    fold_u, against_u = fold_check_reference(xu, np.where(bad[:, None], v, nrm), f, ref, was, x0)
    assert not np.array_equal(fold_u, fold_r)
    agb2 = cl_device.to_device(ag_k.astype(np.uint8))
    cl_device.run(fk, "fold_check", -(-t // ls) * ls, xnb, x0b, np.float32(Q_MIN), nnb, fb, refb, wasb, np.int32(t), foldb, agb2, flags,
                  stopb, np.int32(n), np.int32(3), np.int32(4))
    np.testing.assert_array_equal(cl_device.read(foldb, np.empty(t, np.uint8)).astype(bool), fold_r)
    cl_device.run(fk, "fold_check", -(-t // ls) * ls, xnb, x0b, np.float32(Q_MIN), nnb, fb, refb, wasb, np.int32(t), foldb, agb2, flags,
                  stopb, np.int32(n), np.int32(2), np.int32(4))
    np.testing.assert_array_equal(cl_device.read(foldb, np.empty(t, np.uint8)).astype(bool), fold_u)
    np.testing.assert_array_equal(cl_device.read(agb2, np.empty(t, np.uint8)).astype(bool), against_u)
    assert cl_device.read(flags, np.empty(6, np.int32))[4] == int(fold_u.any())


def test_undo_rounds_kernel_matches_the_two_kernels(cl_device, fan_mesh):
    """kernels/folds.cl's undo_rounds (one work-group, the rounds after a
    batched step's first) leaves every buffer as revert_nodes and the
    re-check launched in turn do: positions, normals, velocities, stops,
    moves, fold and against flags and the rounds' own flags; nothing where
    its first flag is not set.  (Those two match their NumPy references in
    test_fold_kernels_match_numpy_reference.)"""
    from topoest_cl.adapt import Q_MIN, _face_normals, vertex_faces

    v, f, _ = fan_mesh
    n, t = len(v), len(f)
    order, ptr = vertex_faces(f, n)
    ref = _face_normals(v, f)
    ls_f, ls_r = cl_device.local_size("fold_check"), cl_device.local_size("revert_nodes")
    fk, rk = cl_device.kernel("folds", "fold_check"), cl_device.kernel("folds", "revert_nodes")
    uk = cl_device.kernel("folds", "undo_rounds")
    rounds_with_work = []
    # (the last round of the rough ones has work: it runs after a fold was left)
    for seed, scale, rounds in ((2, 0.04, 3), (5, 0.08, 2), (4, 0.3, 2), (7, 0.0, 2)):
        rng = np.random.default_rng(seed)
        x = v + rng.normal(scale=scale, size=v.shape)
        nrm = v * np.where(rng.random(n) < (0.02 if scale else 0.0), -1.0, 1.0)[:, None]
        was = (rng.random(t) < 0.1).astype(np.uint8)
        vel = rng.normal(size=(n, 4)).astype(np.float32)
        flip_prev = np.where(rng.random(n) < (0.3 if scale else 0.0), -1.0, 1.0)
        outs = []
        for fused in (False, True):
            buf = {"x": SpringKernel._f4(x), "n": SpringKernel._f4(nrm), "v": vel, "stop": np.zeros(n, np.uint8),
                   "disp": np.ones(n, np.float32), "fold": np.zeros(t, np.uint8), "ag": np.zeros(t, np.uint8), "flags": np.zeros(8, np.int32)}
            b = {k: cl_device.to_device(a.copy()) for k, a in buf.items()}
            common = (cl_device.to_device(f.astype(np.int32)), cl_device.to_device(SpringKernel._f4(ref)), cl_device.to_device(was))
            # (the normals before the step differ from the step's: the undo's show)
            xp, n_p = cl_device.to_device(SpringKernel._f4(v)), cl_device.to_device(SpringKernel._f4(v * flip_prev[:, None]))
            vf = (cl_device.to_device(ptr.astype(np.int32)), cl_device.to_device((order // 3).astype(np.int32)))
            # the step's first check (flag slot 1), then the rounds from slot 1
            cl_device.run(fk, "fold_check", -(-t // ls_f) * ls_f, b["x"], xp, np.float32(Q_MIN), b["n"], *common, np.int32(t), b["fold"], b["ag"],
                          b["flags"], b["stop"], np.int32(0), np.int32(-1), np.int32(1))
            if fused:
                cl_device.run(uk, "undo_rounds", cl_device.local_size("undo_rounds"), *vf, b["fold"], xp, n_p, np.int32(n), b["x"], b["n"], b["v"],
                              b["stop"], b["disp"], np.float32(Q_MIN), *common, np.int32(t), b["ag"], b["flags"], np.int32(0), np.int32(1), np.int32(rounds))
            else:
                for r in range(rounds):
                    cl_device.run(rk, "revert_nodes", -(-n // ls_r) * ls_r, *vf, b["fold"], xp, n_p, np.int32(n), b["x"], b["n"], b["v"], b["stop"],
                                  b["disp"], b["flags"], np.int32(1 + r), np.int32(0))
                    cl_device.run(fk, "fold_check", -(-t // ls_f) * ls_f, b["x"], xp, np.float32(Q_MIN), b["n"], *common, np.int32(t), b["fold"],
                                  b["ag"], b["flags"], b["stop"], np.int32(0), np.int32(1 + r), np.int32(2 + r))
            outs.append({k: cl_device.read(b[k], np.empty_like(a)) for k, a in buf.items()})
        for k in outs[0]:
            np.testing.assert_array_equal(outs[1][k], outs[0][k], err_msg=k)
        flags = outs[0]["flags"]
        rounds_with_work.append(int(flags[1:1 + rounds].sum()))
        if scale == 0.0:
            # no fold: nothing moved back, nothing stopped
            assert flags.sum() == 0 and not outs[0]["stop"].any()
            np.testing.assert_array_equal(outs[0]["x"], SpringKernel._f4(x))
    # a fold in the first check everywhere but on the clean mesh, and the
    # rougher ones keep a fold through a round, so that the next has work
    assert rounds_with_work[0] >= 1 and rounds_with_work[1] >= 2 and rounds_with_work[2] >= 2


def test_sliver_pass_lifts_the_smallest_angles(bunny_points):
    """The springs leave a few slivers (a node held by the fold guard, two
    junctions close together on a sharp bend); the sliver pass moves their
    nodes only where the smallest angle around them grows.  Measured at K =
    800, seed 0: a smallest angle of 1.7 without it and 20.2 with it (1.1
    and 24.6 before the surface's normal repair; the pass that only tried
    steps towards the neighbours' mean left 15.1 there)."""
    from topoest_cl.report import triangle_angles
    from topoest_cl.normals import point_normals

    r = estimate(bunny_points, 800, adapt_iterations=0)
    surf = PointSurface(bunny_points, point_normals(bunny_points))
    a = adapt(r.vertices, r.faces, surf, sliver_deg=20.0)
    b = adapt(r.vertices, r.faces, surf, sliver_deg=0.0)
    ma, mb = triangle_angles(a.vertices, r.faces).min(1), triangle_angles(b.vertices, r.faces).min(1)
    assert a.slivers_relaxed > 0 and b.slivers_relaxed == 0
    assert ma.min() > mb.min() + 5 and (ma < 20).sum() <= max(1, (mb < 20).sum() // 3)
    moved = np.linalg.norm(a.vertices - b.vertices, axis=1) > 0
    assert moved.sum() <= 3 * a.slivers_relaxed + 10  # local: only around the slivers (and their fold guards)
    # the same faces, none folded; a face the two runs orient differently is
    # one the unfolding left against the surface and the sliver pass turned:
    # against the true normals at 3 or 4 of its centroid and corners before,
    # with them after (2 faces with the data's oriented normals: one of them
    # against at its centroid and two corners, 0.15 at the third)
    from scipy.spatial import cKDTree
    from topoest_cl.normals import mesh_normals

    truth = mesh_normals(*io.read_mesh(data_file("stanford-bunny.obj")))
    tree = cKDTree(bunny_points)
    against = [faces_against(SimpleNamespace(vertices=x.vertices, faces=r.faces), bunny_points, truth) for x in (a, b)]
    n0 = np.cross(*(b.vertices[r.faces[:, j]] - b.vertices[r.faces[:, 0]] for j in (1, 2)))
    n1 = np.cross(*(a.vertices[r.faces[:, j]] - a.vertices[r.faces[:, 0]] for j in (1, 2)))
    turned = np.flatnonzero((n0 * n1).sum(1) <= 0)
    assert against[0] == 0 and turned.size <= 3

    def probes_against(x, n):
        t = r.faces[turned]
        return sum((n[turned] * truth[tree.query(q)[1]]).sum(axis=1) < 0 for q in [x[t].mean(axis=1)] + [x[t[:, j]] for j in range(3)])

    assert (probes_against(b.vertices, n0) >= 3).all() and (probes_against(a.vertices, n1) <= 1).all()


def _grid_mesh(n: int = 5):
    """A flat n x n grid of unit squares, two triangles each: positions
    ``(n*n, 3)`` on z = 0, faces oriented to +z, and its border nodes."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x = np.stack([i.ravel(), j.ravel(), np.zeros(n * n)], axis=1).astype(np.float64)
    v = (i[:-1, :-1] * n + j[:-1, :-1]).ravel()
    f = np.concatenate([np.stack([v, v + n, v + n + 1], 1), np.stack([v, v + n + 1, v + 1], 1)])
    border = (x[:, 0] == 0) | (x[:, 0] == n - 1) | (x[:, 1] == 0) | (x[:, 1] == n - 1)
    return x, f, border


def test_sliver_pass_sends_a_node_back_where_no_move_helps():
    """A border node the springs slid along the border (bun000, K = 400,
    seed 4: 1.6 mm, a face of 3.8 degrees that was 12.5 in the fan mesh) is
    held by the sliver pass, which moves border nodes only along the data's
    border band; with ``home`` the node goes back where the springs found
    it, once the moves round each node are done.  Interior nodes still take
    their own moves first: without a border sliver the result is the same
    with and without ``home``."""
    from topoest_cl.adapt import _relax_slivers, vertex_faces
    from topoest_cl.report import triangle_angles

    x0, f, border = _grid_mesh()
    e = edges_of(f)[0]
    indptr, nbr, _ = csr_adjacency(len(x0), e, np.zeros(len(e)))
    up = np.tile([0.0, 0.0, 1.0], (len(x0), 1))
    ref = np.tile([0.0, 0.0, 1.0], (len(f), 1))

    def plane(q):
        q = np.asarray(q, np.float64).copy()
        q[:, 2] = 0.0
        return q, np.tile([0.0, 0.0, 1.0], (len(q), 1))

    def run(x, home):
        return _relax_slivers(x, f, up, ref, indptr, nbr, border, plane, 20.0, vf=vertex_faces(f, len(x)), home=home)

    slid = x0.copy()
    slid[2, 1] += 0.9  # node (2, 0) 0.9 of an edge along the border
    before = triangle_angles(slid, f).min()
    held, moved_held, _ = run(slid, None)
    back, moved_back, turned = run(slid, x0)
    # held (a border node, no band): its neighbours' moves lift it to 13.7 only
    assert before < 10.0 and triangle_angles(held, f).min() < 15.0
    assert moved_back >= 1 and turned == 0
    assert triangle_angles(back, f).min() >= 20.0
    # back towards home (all or half of the way: the neighbours moved first)
    assert np.linalg.norm(back[2] - x0[2]) <= 0.5 * np.linalg.norm(slid[2] - x0[2]) + 1e-12
    # an interior node pushed aside: its own moves mend it, home or not
    pushed = x0.copy()
    pushed[12, :2] += [0.85, 0.2]
    assert triangle_angles(pushed, f).min() < 20.0
    a, na, _ = run(pushed, None)
    b, nb_, _ = run(pushed, x0)
    assert na == nb_ >= 1 and triangle_angles(a, f).min() >= 20.0
    np.testing.assert_array_equal(a, b)


def _sliver_case(rng, fan_mesh, c=27):
    """Candidate moves of 40 nodes of the sphere's fan mesh, as the sliver
    pass makes them, some next to a neighbour (a needle of a triangle) or on
    it (an edge of no length: no normal), some turned over, and every fifth
    pair free of its reference."""
    x, f, _ = fan_mesh
    ids = rng.choice(len(x), 40, replace=False)
    corners = f.reshape(-1)
    order = np.argsort(corners, kind="stable")
    ptr = np.r_[0, np.cumsum(np.bincount(corners, minlength=len(x)))]
    cnt = ptr[ids + 1] - ptr[ids]
    start = np.cumsum(cnt) - cnt
    slot = np.repeat(ptr[ids] - start, cnt) + np.arange(cnt.sum())
    pf, pc = order[slot] // 3, order[slot] % 3
    edge = np.linalg.norm(x[f[:, 0]] - x[f[:, 1]], axis=1).mean()
    pq = x[ids][None] + rng.normal(0.0, 0.3 * edge, (c, len(ids), 3))
    nb = x[f[pf[start[:10]], (pc[start[:10]] + 1) % 3]]
    pq[0, :5] = nb[:5]  # onto a neighbour
    pq[0, 5:10] = nb[5:] + 1e-7 * (x[ids[5:10]] - nb[5:])  # next to it
    pq[1, 10:15] = x[ids[10:15]] + 3.0 * edge * rng.normal(size=(5, 3))  # far: turned over
    nrm = x / np.linalg.norm(x, axis=1, keepdims=True)
    nq = np.broadcast_to(nrm[ids], pq.shape) + rng.normal(0.0, 0.2, pq.shape)
    fn = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])
    free = np.arange(pf.size) % 5 != 0
    return pq, nq, x[f[pf]], nrm[f[pf]], fn[pf], pc, free, start


def test_sliver_score_kernel_matches_numpy_reference(cl_device, fan_mesh):
    """kernels/slivers.cl against adapt.sliver_scores_reference, on every
    device with float64: the same scores, to the last bit but for the
    arccos's (an ulp), and exactly where a move is refused (-1: turned over,
    or an edge of no length); calls of other sizes reuse and grow the buffers."""
    from topoest_cl.adapt import SliverScores, sliver_scores_reference

    if not cl_device.has_fp64:
        pytest.skip(f"{cl_device.info.label} has no float64")
    rng = np.random.default_rng(8)
    scorer = SliverScores(cl_device)
    for c in (27, 5, 60):
        case = _sliver_case(rng, fan_mesh, c)
        ref = sliver_scores_reference(*case)
        got = scorer(*case)
        assert got.shape == ref.shape == (c, 40)
        np.testing.assert_allclose(got, ref, rtol=1e-15, atol=0)
        assert ((ref == -1.0) == (got == -1.0)).all()
        # refused moves, needles and the usual angles all occurred
        assert (ref[0, :5] == -1.0).all() and (0 < ref).any() and (ref[ref > 0] < 1e-3).any() and (ref > 10).mean() > 0.5
        assert (got == ref).mean() > 0.9


def test_sliver_pass_is_the_same_with_the_kernel(bunny_points):
    """The sliver pass with its scores from kernels/slivers.cl moves the same
    nodes to the same places as with the NumPy reference (bunny points, K =
    800: the pass moves 14 nodes there)."""
    import topoest_cl.adapt as A
    from topoest_cl.device import get_device

    dev = get_device()
    if not dev.has_fp64:
        pytest.skip("no float64 on the default device")
    calls = []
    orig = A._relax_slivers

    def spy(*a, **kw):
        calls.append((a, kw))
        return orig(*a, **kw)

    r = estimate(bunny_points, 800, adapt_iterations=0)
    A._relax_slivers = spy
    try:
        adapt(r.vertices, r.faces, PointSurface(bunny_points, point_normals(bunny_points)))
    finally:
        A._relax_slivers = orig
    (a, kw), = calls
    assert isinstance(kw["scorer"], A.SliverScores)
    with_kernel = orig(*a, **kw)
    without = orig(*a, **{**kw, "scorer": None})
    assert with_kernel[1] == without[1] > 5
    np.testing.assert_array_equal(with_kernel[0], without[0])


def test_orientation_found_beside_the_device_loop(fan_mesh, monkeypatch):
    """On a surface just made, the data's oriented normals are found in a
    thread while the device runs the steps (one thread, none once they are
    known): the call ends with them found, and with the same mesh as on a
    surface that had them before."""
    import threading

    import topoest_cl.adapt as A

    started = []

    class Spy(threading.Thread):
        def start(self):
            # (the KD-tree's worker threads start here too)
            if getattr(self._target, "__name__", "") == "oriented_normals":
                started.append(self._target)
            super().start()

    monkeypatch.setattr(A.threading, "Thread", Spy)
    x, f, s = fan_mesh
    fresh = PointSurface(s.points, s.normals)
    assert not fresh.has_oriented_normals
    a = adapt(x, f, fresh)
    assert fresh.has_oriented_normals and started == [fresh.oriented_normals]
    np.testing.assert_array_equal(fresh.oriented_normals()[0], s.oriented_normals()[0])
    b = adapt(x, f, fresh)
    assert len(started) == 1
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.against, b.against)


def test_batched_steps_match_step_by_step(bunny_points, monkeypatch):
    """Steps run in batches without reading the fold flags in between; a
    batch with a fold left over runs again step by step.  At K = 100 folds
    are left over in the first batch (bunny, seed 0: steps 1 and 2), so both
    paths run; the result is the one of every step read and checked."""
    from topoest_cl import adapt as ad

    r = estimate(bunny_points, 100, adapt_iterations=0)
    surf = PointSurface(bunny_points, point_normals(bunny_points))
    redone = []
    leftover = ad._DeviceSteps.leftover

    def spy(self, it0, it1):
        out = leftover(self, it0, it1)
        redone.append(out)
        return out

    monkeypatch.setattr(ad._DeviceSteps, "leftover", spy)
    a = ad.adapt(r.vertices, r.faces, surf)
    assert len(redone) >= 2 and any(redone) and not all(redone)
    monkeypatch.setattr(ad._DeviceSteps, "leftover", lambda self, it0, it1: True)
    b = ad.adapt(r.vertices, r.faces, surf)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.max_displacement, b.max_displacement)
    assert a.reverted == b.reverted > 0


def test_side_repair_puts_nodes_back_on_their_side():
    """A node of a thin part's top sheet (its faces point up) put on the
    bottom (the data's normal there points down) goes back to the top, to
    the nearest sample within its mean edge; no other node moves, and a
    mesh with every node on its side is left as it is."""
    from topoest_cl.adapt import side_repair

    pts = shapes.thin_plate(60_000, size=20.0)
    r = estimate(pts, 60, adapt_iterations=0)
    surf = PointSurface(pts, point_normals(pts))
    x, f = r.vertices, r.faces
    same, moved = side_repair(x, f, surf)
    assert moved == 0 and np.array_equal(same, x)
    # five top nodes well inside the rim, mirrored onto the bottom
    top = np.flatnonzero((x[:, 2] > 0.45) & (np.abs(x[:, :2]).max(axis=1) < 6))
    pick = top[:: max(1, top.size // 5)][:5]
    assert pick.size == 5
    bad = x.copy()
    bad[pick, 2] = -bad[pick, 2]
    got, moved = side_repair(bad, f, surf)
    assert moved == 5
    assert (got[pick, 2] > 0.45).all()
    assert np.linalg.norm(got[pick, :2] - x[pick, :2], axis=1).max() < 1.0
    rest_ = np.setdiff1d(np.arange(len(x)), pick)
    np.testing.assert_array_equal(got[rest_], bad[rest_])
    # inside the adaptation too (which centres the mesh: here far from the
    # origin), the nodes end on the top
    shift = np.array([1e3, -400.0, 250.0])
    surf_far = PointSurface(pts + shift, point_normals(pts))
    a = adapt(bad + shift, f, surf_far, iterations=10, side_repair=True)
    assert a.side_moved == 5 and (a.vertices[pick, 2] - shift[2] > 0.45).all()
    assert adapt(bad + shift, f, surf_far, iterations=10).side_moved == 0


def test_kernel_and_reference_runs_agree(fan_mesh):
    v, f, surf = fan_mesh
    a = adapt(v, f, surf, iterations=50)
    b = adapt(v, f, surf, iterations=50, use_kernel=False)
    assert np.abs(a.vertices - b.vertices).max() <= 1e-3 * np.ptp(v, axis=0).max()


def test_rest_lengths_are_renewed_every_few_steps(fan_mesh):
    """``rest_every`` steps recompute eqs. (11)-(12) from the current mesh:
    the kernel (its rest buffer rewritten) and the reference agree, the
    angles come out better than with the initial rest lengths, and a
    renewal after the last step would change nothing (so ``rest_every`` at
    or above ``iterations`` is the paper's fixed reference)."""
    from topoest_cl.report import quality

    v, f, surf = fan_mesh
    a = adapt(v, f, surf, iterations=30, rest_every=5, sliver_deg=0)
    b = adapt(v, f, surf, iterations=30, rest_every=5, sliver_deg=0, use_kernel=False)
    assert np.abs(a.vertices - b.vertices).max() <= 1e-3 * np.ptp(v, axis=0).max()
    fixed = adapt(v, f, surf, iterations=30, rest_every=0, sliver_deg=0)
    once = adapt(v, f, surf, iterations=30, rest_every=30, sliver_deg=0)
    np.testing.assert_array_equal(fixed.vertices, once.vertices)
    assert not np.array_equal(fixed.vertices, a.vertices)
    assert quality(a.vertices, f)["angles_45_75"] > quality(fixed.vertices, f)["angles_45_75"]
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="rest_every"):
            adapt(v, f, surf, rest_every=bad)
    for bad in (0, -3, 1.5):
        with pytest.raises(ValueError, match="refresh_every must be a positive integer"):
            adapt(v, f, surf, refresh_every=bad)


def test_adaptation_converges_and_stays_on_the_surface(fan_mesh):
    v, f, surf = fan_mesh
    a = adapt(v, f, surf, iterations=50)
    d = a.max_displacement
    assert d.shape == (50,) and d[-1] < 0.2 * d[0]
    r = np.linalg.norm(a.vertices, axis=1)  # the unit sphere
    assert np.abs(r - 1).max() < 2e-3


def test_adapted_nodes_end_on_the_fit_of_their_nearest_sample(bunny_points):
    """The nearest samples are found again 5 steps before the end, so the
    nodes end on the quadric of the sample nearest them: bunny, K = 800,
    largest gap 0.055 % of the diagonal (0.40 % with the last refresh at
    step 25 of 50)."""
    surf = PointSurface(bunny_points, point_normals(bunny_points))
    r = estimate(bunny_points, 800)
    gap = np.linalg.norm(surf.project_with_normals(r.vertices)[0] - r.vertices, axis=1)
    assert gap.max() < 1e-3 * np.linalg.norm(np.ptp(bunny_points, axis=0))


def test_border_nodes_slide_along_the_border():
    """On a disk (border: the unit circle) border nodes move along the border,
    stay on it, keep their order, hold still at corners, and the border's
    triangles improve.  The border band (``triangulation.border_band``)
    puts the border on the data's own: its nodes slide along their
    neighbours' chord and go back onto the data's border line at the end."""
    from topoest_cl.adapt import border_lines
    from topoest_cl.report import quality

    r = estimate(shapes.disk(), 200)
    e, c, _ = edges_of(r.faces)
    be = e[c == 1]
    border = np.unique(be)
    w, x = r.initial_vertices, r.vertices
    moved = np.linalg.norm(x[border] - w[border], axis=1)
    edge = np.linalg.norm(w[be[:, 0]] - w[be[:, 1]], axis=1).mean()
    assert (moved > 0.05 * edge).sum() > 0.3 * border.size  # they slide
    corner = ~border_lines(w, be)[border, :3].any(axis=1)
    np.testing.assert_array_equal(x[border[corner]], w[border[corner]])
    # they stay by the border of the data (the unit circle): sliding along a
    # chord of a zigzag border moves a node inward by a fraction of an edge;
    # the line through the two border samples nearest a node that slid far
    # lies a little outside the circle (measured: one node, 0.023 edge)
    rad0, rad1 = np.linalg.norm(w[border, :2], axis=1), np.linalg.norm(x[border, :2], axis=1)
    assert rad1.max() <= 1.0 + 0.05 * edge and np.abs(x[border, 2]).max() < 1e-3
    # the band's nodes are the data's own border samples from the start
    # (measured: 97 of 98; at radii 0.95-1, the sampling's own rim)
    from scipy.spatial import cKDTree

    assert (cKDTree(shapes.disk()).query(w[border])[0] < 1e-12).mean() > 0.9
    # (outward, towards the circle, a node may go further: measured 0.39 edge;
    # inward, a band node goes back onto the line of the border samples
    # nearest where it slid, whose rim is ragged, radii 0.965-1: measured
    # 0.33 edge)
    assert abs(rad1.mean() - rad0.mean()) < 0.05 * edge and (rad0 - rad1).max() < 0.4 * edge
    # same cyclic order round the circle (a node may slide across the cut at
    # -pi): of the nodes on the rim, where the band ends the border turns in
    # to the fan's border half a patch inside, whose nodes a rim node passes
    # in angle without crossing them
    rim = border[rad0 > 0.95]
    a0, a1 = np.arctan2(w[rim, 1], w[rim, 0]), np.arctan2(x[rim, 1], x[rim, 0])
    o0, o1 = np.argsort(a0), np.argsort(a1)
    np.testing.assert_array_equal(np.roll(o1, -int(np.flatnonzero(o1 == o0[0])[0])), o0)
    near = np.isin(r.faces, border).any(axis=1)
    # measured with the band: 35.6 % of their angles in [45, 75] before,
    # 55.9 % with the border held fixed, 76.9 % sliding (without the band,
    # whose nodes next to the border have 7 faces or 4-5: 62.7, 71.8, 89.8 %)
    assert quality(x, r.faces[near])["angles_45_75"] > 0.7
    assert not np.array_equal(x, w)


@pytest.mark.parametrize("seed", [0, 4])
def test_bunny_k800_quality_improves_and_error_stays(bunny_points, seed):
    """The issue's targets on the bunny points at K = 800, 50 iterations.
    Measured, seeds 0-4: 96.7-97.4 % of angles in [45, 75], smallest angle
    24.4-33.7, mean Q 0.982-0.985, valence 6 86.2-87.6 %, mean distance
    0.91-0.95 of the fan mesh's.  Before the rest lengths were renewed
    every 10 steps: 93.7-94.8 % and mean Q 0.975; seed 4 had a 15-sided
    hole-fill patch (a 7.6 degree angle) before fill diagonals were flipped."""
    import open3d as o3d

    r = estimate(bunny_points, 800, seed=seed)
    before, after = r.quality(before=True), r.quality()
    assert after["angles_45_75"] >= 0.95 and after["angles_45_75"] > before["angles_45_75"] + 0.1
    assert after["mean_q"] >= 0.97
    assert after["valence6"] >= 0.85
    assert after["min_angle"] >= 20.0
    h = r.angle_histograms
    assert h["before"].sum() == h["after"].sum() == 3 * len(r.faces)
    centre = lambda hist: (hist * (h["bins"][:-1] + 2.5)).sum() / hist.sum()  # noqa: E731
    spread = lambda hist: np.sqrt((hist * (h["bins"][:-1] + 2.5 - 60) ** 2).sum() / hist.sum())  # noqa: E731
    assert abs(centre(h["after"]) - 60) < 1 and spread(h["after"]) < spread(h["before"])

    def mean_dist(vertices):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(r.faces.astype(np.uint32)))
        return scene.compute_distance(o3d.core.Tensor(bunny_points.astype(np.float32))).numpy().mean()

    assert mean_dist(r.vertices) <= 1.10 * mean_dist(r.initial_vertices)


@pytest.mark.parametrize(
    "name,k,seed",
    [("rocker-arm.obj", 50, 0), ("rocker-arm.obj", 50, 4), ("rocker-arm.obj", 200, 0), ("rocker-arm.obj", 800, 0), ("rocker-arm.obj", 1000, 0), ("rocker-arm.obj", 1000, 1),
     ("fandisk.obj", 400, 0), ("fandisk.obj", 400, 2), ("fandisk.obj", 400, 3), ("stanford-bunny.obj", 800, 0),
     ("stanford-bunny.obj", 100, 0), ("stanford-bunny.obj", 100, 3), ("stanford-bunny.obj", 200, 4),
     ("stanford-bunny.obj", 59, 59886), ("stanford-bunny.obj", 164, 61508)],
)
@pytest.mark.parametrize("mode", ["points", "mesh"])
def test_no_face_points_against_the_surface(name, k, seed, mode):
    """After adaptation no face normal points against the input mesh's
    normal at its centroid and at its three corners.  The fan mesh had up
    to 19 fully inverted faces on the bunny mesh and 15 on the rocker arm
    points; they are unfolded before the springs run (each node moving at
    most half an edge, so that thin parts keep their shape), hole fills
    take ears that do not fold first, and a face the unfolding cannot turn
    is turned by the sliver pass (the rocker arm mesh at K = 1000, seed 1,
    and the fandisk points at K = 400, seed 2, had one each).  Measured at
    seeds 0-2 on all these inputs: none.  On the bunny's ears at K = 100
    and 200, where patches wrap an ear thinner than they are, 3 to 27
    faces stayed turned over (points and mesh, seeds 0-4) until the
    patches round them were refined after the adaptation (at K = 100 and
    200, seeds 0-4, and 400, 800: none left).  The rocker arm at K = 50:
    seed 4's points lost the handle and kept a face turned over; seed 0's
    mesh kept 2, as the one fold round that turned them all lost the
    handle; both are held to the reference's shape now (0 left).  The
    bunny at K = 59 (mesh) and 164 (points), random seeds: 5 and 13 faces
    were left, as the fold round that turned them opened a hole of the
    bunny's base; a round may now change the loops where the reference has
    a border."""
    from topoest_cl.normals import mesh_normals
    from topoest_cl.surface import MeshSurface

    v, f = io.read_mesh(data_file(name))
    truth = MeshSurface(v, f, mesh_normals(v, f))
    r = estimate(v if mode == "points" else (v, f), k, seed=seed)
    d = probe_dots(r.vertices, r.faces, truth)
    assert (d < 0).all(axis=0).sum() == 0
    # at centroids only: a coarse face across a sharp crease or a thin rim may
    # read the far side (measured: up to 7 of 1,200 on the rocker arm at K = 200;
    # on the bunny at K = 100 and 200, faces wider than its ears are thick, up
    # to 1.9 %, seeds 0-4; on the rocker arm at K = 50, 330-560 faces each
    # about as wide as its rims and bosses, 1.5-3.8 %; 4.8 % at seed 4 since
    # a hole's lone border points no longer keep it open, and the hole the
    # first mesh had is refined away there instead of by a shape round)
    bound = 0.05 if k <= 50 else 0.025 if k <= 200 and name == "stanford-bunny.obj" else 0.01
    assert (d[0] < 0).mean() < bound


def probe_dots(x: np.ndarray, t: np.ndarray, truth) -> np.ndarray:
    """``(4, T)``: each face's normal (not unit) dotted with the input
    mesh's normal at the closest point to its centroid and to each corner,
    the mesh's orientation taken from the centroids' majority."""
    n = np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]])
    probes = [x[t].mean(axis=1)] + [x[t[:, j]] for j in range(3)]
    d = np.stack([(n * truth.project_with_normals(p)[1]).sum(axis=1) for p in probes])
    # an open surface may come out the other way round
    return -d if (d[0] < 0).sum() > len(t) / 2 else d


@pytest.mark.parametrize(
    "name,k,seed",
    [("rocker-arm.obj", 440, 14157), ("rocker-arm.obj", 525, 63181), ("rocker-arm.obj", 254, 10370), ("fandisk.obj", 619, 2066)],
)
def test_steep_faces_are_laid_down(name, k, seed, monkeypatch):
    """Random K and seeds on point clouds where one face ended against the
    input mesh's normal at all four probes, although the adaptation's own
    test passed it: edge-on across a rim or turned over where the nodes'
    normals, carried along the mesh, had turned with it.  The last pass
    (``adapt._flatten_steep``), judged by the data's oriented normals,
    moves a node of each; without it the face stays.  (The fold rounds'
    reseeding, :func:`~topoest_cl.partition.reseed`, is held off: at the
    fandisk's 10 points a patch it meshes the region anew, and the pass is
    what is tested here.)"""
    import sys

    from topoest_cl import adapt as adapt_mod
    from topoest_cl.normals import mesh_normals
    from topoest_cl.surface import MeshSurface

    monkeypatch.setattr(sys.modules["topoest_cl.partition"], "reseed", lambda points, part, patches, **kw: part)
    v, f = io.read_mesh(data_file(name))
    truth = MeshSurface(v, f, mesh_normals(v, f))
    r = estimate(v, k, seed=seed)
    assert r.stats["adapt_steep_nodes"] >= 1
    assert (probe_dots(r.vertices, r.faces, truth) < 0).all(axis=0).sum() == 0
    assert r.quality()["min_angle"] >= 14.0
    plain = adapt_mod.adapt
    monkeypatch.setattr(adapt_mod, "adapt", lambda *a, **kw: plain(*a, **{**kw, "steep_cos": None}))
    r0 = estimate(v, k, seed=seed)
    assert r0.stats["adapt_steep_nodes"] == 0
    assert (probe_dots(r0.vertices, r0.faces, truth) < 0).all(axis=0).sum() >= 1


def test_steepness_counts_three_probes_of_four():
    """A face's steepness is its second largest cosine with the data's
    normal over centroid and corners; an unknown (zero) normal counts as 1;
    the whole-mesh version looks up centroids only where two corners are
    under the bound, and agrees with the full one there."""
    from topoest_cl.adapt import _mesh_steepness, _steepness

    tri = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])  # normal +z
    up, down, side = [0.0, 0, 1], [0.0, 0, -1], [1.0, 0, 0]
    corners = np.array([[up, down, down]])
    assert _steepness(tri, corners, np.array([down]))[0] == pytest.approx(-1.0)
    assert _steepness(tri, corners, np.array([up]))[0] == pytest.approx(1.0)
    assert _steepness(tri, np.array([[side, side, down]]), np.array([up]))[0] == pytest.approx(0.0)
    assert _steepness(tri, np.array([[side, side, [0.0, 0, 0]]]), np.array([side]))[0] == pytest.approx(0.0)
    assert _steepness(tri, np.array([[up, [0.0, 0, 0], down]]), np.array([down]))[0] == pytest.approx(1.0)
    # the whole-mesh version on a noisy sphere mesh with random data normals
    p = shapes.sphere(3000)
    r = estimate(p, 100, adapt_iterations=0)
    rng = np.random.default_rng(5)
    x = r.vertices
    node_n = rng.normal(size=x.shape)
    node_n /= np.linalg.norm(node_n, axis=1, keepdims=True)
    cen_n = rng.normal(size=(len(r.faces), 3))
    looked = []

    def normal_at(q):
        looked.append(len(q))
        # the random normal of the face whose centroid q is
        idx = np.argmin(((q[:, None] - x[r.faces].mean(axis=1)[None]) ** 2).sum(axis=2), axis=1)
        return cen_n[idx]

    full = _steepness(x[r.faces], node_n[r.faces], cen_n)
    part = _mesh_steepness(x, r.faces, node_n, normal_at, 0.1)
    assert ((full < 0.1) == (part < 0.1)).all() and (full < 0.1).sum() > 10
    np.testing.assert_allclose(part[full < 0.1], full[full < 0.1])
    assert sum(looked) < len(r.faces)


def test_steep_pass_turns_no_face_against_the_data():
    """Fandisk mesh, K = 91, seed 24271 (found exploring): the springs left
    no face against the data, but the steep pass laid a steep face at a
    crease over, the only one left.  A move may not turn a face against the
    data now (:func:`~topoest_cl.adapt._against_corners`, the final test's
    rule, by the data's normals at its corners)."""
    r = estimate(io.read_mesh(data_file("fandisk.obj")), 91, seed=24271)
    assert r.stats["adapt_steep_nodes"] >= 1
    assert r.stats["faces_against"] == 0
    from test_estimate import assert_cts

    assert_cts(r, genus=0, loops=0)


def test_against_rule_on_corners():
    """A face is against the data where its normal is against the data's at
    all three corners, or at two with their sum where the corners' normals
    stand at most 120 degrees apart (at a crease one corner reads across)."""
    from topoest_cl.adapt import _against_corners

    fn = np.array([0.0, 0.0, 1.0])
    up, down = [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]
    tilt = [0.0, np.sin(np.radians(60)), -np.cos(np.radians(60))]  # 60 degrees from down
    across = [0.0, 0.0, 1.0]
    cases = [
        ([up, up, up], False),
        ([down, down, down], True),
        ([down, down, up], False),  # two against, but the corners stand 180 apart
        ([down, tilt, [0.0, 0.6, -0.8]], True),
        ([[0.995, 0.0, -0.1], [0.0, 0.995, -0.1], [-0.31, -0.31, 0.9]], False),  # two below, their sum not
        ([down, tilt, across], False),
    ]
    nf = np.array([c for c, _ in cases])
    got = _against_corners(nf, np.broadcast_to(fn, (len(cases), 3)))
    assert got.tolist() == [w for _, w in cases]
    # the batch shape of the steep pass: (candidates, faces, 3, 3)
    assert _against_corners(nf[None].repeat(2, 0), np.broadcast_to(fn, (2, len(cases), 3))).shape == (2, len(cases))


def test_min_angles_match_the_corner_angles():
    """The sliver pass's smallest angle (law of cosines on the shortest
    edge) is the smallest of the three corner angles, degenerate triangles
    included (0 where an edge or the whole triangle has no length)."""
    from topoest_cl.adapt import _min_angles
    from topoest_cl.report import triangle_angles

    rng = np.random.default_rng(3)
    p = rng.normal(size=(500, 3, 3))
    p[:50, 2] = p[:50, 0] + 1e-3 * rng.normal(size=(50, 3))  # slivers
    p[50:60, 1] = p[50:60, 0]  # an edge of no length
    p[60:65] = p[60:65, :1]  # a point
    v = p.reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    ref = triangle_angles(v, f).min(axis=1)
    got = _min_angles(p)
    np.testing.assert_allclose(got[65:], ref[65:], atol=1e-8)
    assert (got[50:65] == 0).all()
    assert _min_angles(p.reshape(5, 100, 3, 3)).shape == (5, 100)


def test_steep_below_matches_the_steepness():
    """The steep pass's test on its candidates is :func:`_steepness` under
    the bound, with the centroids' normals looked up only where two
    corners are under it; zero data normals (unknown) included."""
    from topoest_cl.adapt import _steep_below, _steepness

    rng = np.random.default_rng(5)
    tri = rng.normal(size=(6, 200, 3, 3))
    base = rng.normal(size=3)
    cn = base + 1.2 * rng.normal(size=tri.shape)
    cn /= np.linalg.norm(cn, axis=-1, keepdims=True)
    cn[0, :20, 1] = 0.0
    field = rng.normal(size=3)
    asked = []

    def normal_at(q):
        asked.append(len(q))
        n = np.cos(q @ field)[:, None] * base + np.sin(q @ field)[:, None] * field
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    for c in (-0.3, 0.1, 0.5):
        asked.clear()
        got = _steep_below(tri, cn, normal_at, c)
        assert got.shape == tri.shape[:2] and 0 < asked[0] < got.size
        want = _steepness(tri, cn, normal_at(tri.reshape(-1, 3, 3).mean(axis=1)).reshape(tri.shape[:2] + (3,))) < c
        np.testing.assert_array_equal(got, want)
        assert 0 < got.sum() < got.size


def test_corner_angles_match_the_report():
    """The steep pass's corner angles (one cross product for all three
    corners) are the report's, in its corner order, for a batch shape."""
    from topoest_cl.adapt import _corner_angles
    from topoest_cl.report import triangle_angles

    rng = np.random.default_rng(4)
    p = rng.normal(size=(400, 3, 3))
    p[:40, 2] = p[:40, 0] + 1e-3 * rng.normal(size=(40, 3))  # slivers
    v = p.reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    got = np.stack(_corner_angles(p.reshape(4, 100, 3, 3)), axis=-1).reshape(-1, 3)
    np.testing.assert_allclose(got, triangle_angles(v, f), atol=1e-9)
    np.testing.assert_allclose(got.sum(axis=1), 180.0, atol=1e-9)


def test_steep_pass_leaves_a_smooth_surface_alone(fan_mesh):
    """On a sphere no face stands steeply: the pass moves nothing and the
    result is the one without it, bit for bit."""
    v, f, surf = fan_mesh
    a = adapt(v, f, surf)
    b = adapt(v, f, surf, steep_cos=None)
    assert a.steep_moved == 0
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_steep_pass_on_an_input_mesh():
    """Mesh input: the data's normal is the input mesh's at the closest
    point.  Bunny mesh, K = 100: faces standing on the ears' rims are laid
    down (fewer steep faces by the mesh's exact normals), none turned over."""
    from topoest_cl import adapt as adapt_mod
    from topoest_cl.normals import mesh_normals
    from topoest_cl.surface import MeshSurface

    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    truth = MeshSurface(v, f, mesh_normals(v, f))
    r = estimate((v, f), 100)
    surf = MeshSurface(*io.read_mesh(data_file("stanford-bunny.obj")), mesh_normals(v, f))
    a = adapt(r.initial_vertices, r.faces, surf)
    b = adapt(r.initial_vertices, r.faces, surf, steep_cos=None)
    assert a.steep_moved >= 1 and b.steep_moved == 0

    def steep(x):
        d = probe_dots(x, r.faces, truth) / np.linalg.norm(np.cross(x[r.faces[:, 1]] - x[r.faces[:, 0]], x[r.faces[:, 2]] - x[r.faces[:, 0]]), axis=1)
        return int((np.sort(d, axis=0)[2] < adapt_mod.STEEP_COS).sum())

    assert steep(a.vertices) < steep(b.vertices)
    assert (probe_dots(a.vertices, r.faces, truth) < 0).all(axis=0).sum() == 0


def test_fold_round_may_close_a_hole_round_many_folds():
    """Rocker arm points, K = 312 (32 points a patch: no reference shape),
    seed 42681: the topology's second round opened a hole, and 53 faces
    round it stood turned over; the first fold round closed it and left
    none.  Where the first mesh leaves that many, a round may close loops
    (same genus and components; :func:`pipeline._same_shape`).  The hole
    itself is refined in the topology rounds now (under half its patches
    hold a border point: ``FALSE_OPENING_SHARE``), so the rule is shown on
    the shapes themselves."""
    from topoest_cl.pipeline import _same_shape

    v = io.read_points(data_file("rocker-arm.obj"))
    r = estimate(v, 312, seed=42681)
    assert r.stats["reference_genus"] == -1 and r.stats["fold_rounds"] >= 1
    assert (r.stats["genus"], r.stats["boundary_loops"], r.stats["faces_against"]) == (1, 0, 0)
    first, closed = (1, 1, 1), (1, 0, 1)
    assert _same_shape(closed, first, None, many_against=True)
    assert not _same_shape(closed, first, None, many_against=False)
    assert not _same_shape((1, 2, 1), first, None, many_against=True)  # more loops: never
    assert not _same_shape((2, 0, 1), first, None, many_against=True)  # another genus: never
    assert _same_shape((1, 2, 1), first, (1, False, 0)) and not _same_shape(closed, first, (1, True, 0))
    # never fewer loops than the reference's wide openings
    assert _same_shape((1, 2, 1), first, (1, False, 2)) and not _same_shape(closed, first, (1, False, 1))


def test_fold_rounds_refine_the_patches_round_the_ears(bunny_points, monkeypatch):
    """Bunny points, K = 100: without the fold rounds faces stay turned
    over on the ears (against the true normals at centroid and corners),
    and the adaptation's own count sees them; with them the patches there
    are refined until none is left, at the first mesh's genus."""
    from topoest_cl import pipeline
    from topoest_cl.normals import mesh_normals

    truth = mesh_normals(*io.read_mesh(data_file("stanford-bunny.obj")))
    r = estimate(bunny_points, 100, seed=0)
    assert r.stats["fold_rounds"] >= 1 and r.stats["faces_against"] == 0
    assert faces_against(r, bunny_points, truth) == 0 and r.stats["genus"] == 0
    monkeypatch.setattr(pipeline, "FOLD_ROUNDS", 0)
    r0 = estimate(bunny_points, 100, seed=0)
    assert r0.stats["fold_rounds"] == 0 and r0.stats["faces_against"] > 0
    assert faces_against(r0, bunny_points, truth) > 0
    assert r.stats["patches"] > r0.stats["patches"]


def test_mesh_input_adapts_on_the_input_mesh():
    import open3d as o3d

    v, f = io.read_mesh(data_file("rocker-arm.obj"))
    r = estimate((v, f), 400)
    assert r.quality()["angles_45_75"] > r.quality(before=True)["angles_45_75"]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(r.vertices.astype(np.float32))).numpy()
    assert d.max() <= 1e-4 * np.linalg.norm(np.ptp(v, axis=0))


@pytest.mark.parametrize(
    "kw,match",
    [({"m": 0}, "m must be"), ({"dt": -1}, "dt must be"), ({"gamma": np.nan}, "gamma must be"), ({"iterations": -1}, "iterations")],
)
def test_bad_parameters(fan_mesh, kw, match):
    v, f, surf = fan_mesh
    with pytest.raises(ValueError, match=match):
        adapt(v, f, surf, **kw)


def test_estimate_rejects_bad_iterations():
    with pytest.raises(ValueError, match="adapt_iterations must be a non-negative integer"):
        estimate(shapes.sphere(2000), 20, adapt_iterations=2.5)


def _unit(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _torus_normal(p, R=1.0):
    q = p.copy()
    q[:, :2] -= R * _unit(np.c_[p[:, :2], np.zeros(len(p))])[:, :2]
    return _unit(q)


def _double_torus_normal(p):
    x, y, z = p.T

    def tf(cx):
        q = np.sqrt((x - cx) ** 2 + y * y)
        g = 2 * (q - 1)[:, None] * np.stack([(x - cx) / q, y / q, 0 * z], 1) + np.stack([0 * z, 0 * z, 2 * z], 1)
        return (q - 1) ** 2 + z * z - 0.35**2, g

    fa, ga = tf(-1.0)
    fb, gb = tf(1.0)
    return _unit(ga * fb[:, None] + gb * fa[:, None])


def faces_against(r, points: np.ndarray, normals: np.ndarray) -> int:
    """Faces of ``r`` whose normal points against the true surface normal
    (``normals`` at the input ``points``, taken at the nearest input point)
    at their centroid and at all three corners; the mesh's own orientation
    is taken from the majority."""
    from scipy.spatial import cKDTree

    tree = cKDTree(points)
    x, t = r.vertices, r.faces
    n = np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]])
    d = np.stack([(n * normals[tree.query(q)[1]]).sum(axis=1) for q in [x[t].mean(axis=1)] + [x[t[:, j]] for j in range(3)]])
    if (d[0] < 0).sum() > len(t) / 2:
        d = -d
    return int((d < 0).all(axis=0).sum())


@pytest.mark.parametrize(
    "shape,k",
    [("sphere", 200), ("sphere", 800), ("torus", 400), ("double_torus", 1000), ("open_cylinder", 600), ("disk", 200)],
)
def test_no_face_points_against_a_synthetic_surface(shape, k):
    """The synthetic shapes of the topology tests, against their exact
    normals: measured none at these and lower K."""
    pts = getattr(shapes, shape)()
    nrm = {
        "sphere": lambda p: _unit(p),
        "torus": _torus_normal,
        "double_torus": _double_torus_normal,
        "open_cylinder": lambda p: _unit(np.c_[p[:, :2], np.zeros(len(p))]),
        "disk": lambda p: np.tile([0.0, 0.0, 1.0], (len(p), 1)),
    }[shape](pts)
    assert faces_against(estimate(pts, k), pts, nrm) == 0


def _tent(lift: float):
    """A 7 x 7 grid of unit squares in the plane z = 0 with the nodes (3,
    2..4) lifted by ``lift``: a ridge whose two sides' normals stand over
    120 degrees apart while each is within 90 degrees of +z."""
    xs, ys = np.meshgrid(np.arange(7.0), np.arange(7.0), indexing="ij")
    fan = np.c_[xs.ravel(), ys.ravel(), np.zeros(49)]
    idx = np.arange(49).reshape(7, 7)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    x = fan.copy()
    x[idx[3, 2:5], 2] = lift
    return fan, x, f, idx


def test_creases_the_steps_made_are_smoothed_out():
    """Faces creased onto each other (normals over 120 degrees apart) on a
    smooth stretch of surface that the fan mesh did not have are smoothed out
    onto the surface, none turned against its reference; a mesh with no new
    crease is left as it is, and so is a crease where the nodes' normals
    stand opposed (a sharp edge: the rocker arm points at K = 50 had 11,
    which the smoothing took down to a smallest angle of 13.3 degrees from
    23.4) and a round that would leave slivers (bun000, K = 200, seed 0: two
    pairs after 30-50 steps, smoothed out)."""
    from topoest_cl.adapt import _creased, _uncrease
    from topoest_cl.topology import face_adjacency

    fan, x, f, idx = _tent(3.0)
    e = edges_of(f)[0]
    indptr, nbr, _ = csr_adjacency(len(x), e, np.ones(len(e)))
    up = np.tile([0.0, 0.0, 1.0], (len(x), 1))
    ref = np.tile([0.0, 0.0, 1.0], (len(f), 1))
    on_border = np.isin(np.arange(len(x)), np.r_[idx[0], idx[-1], idx[:, 0], idx[:, -1]])

    def plane(q):
        return np.c_[q[:, :2], np.zeros(len(q))], np.tile([0.0, 0.0, 1.0], (len(q), 1))

    _, _, fa, fb, _ = face_adjacency(f)
    assert _creased(x, f, fa, fb).sum() == 2 and not _creased(fan, f, fa, fb).any()
    assert _creased(x, f, fa, fb, up).sum() == 2
    out, nrm, moved = _uncrease(x, up, f, ref, indptr, nbr, on_border, plane, fan)
    assert moved >= 3 and not _creased(out, f, fa, fb).any()
    fn = np.cross(out[f[:, 1]] - out[f[:, 0]], out[f[:, 2]] - out[f[:, 0]])
    assert (fn[:, 2] > 0).all() and np.abs(out[:, 2]).max() < 1e-12
    # a shallow ridge is no crease: nothing moves
    _, low, _, _ = _tent(0.3)
    same, _, moved = _uncrease(low, up, f, ref, indptr, nbr, on_border, plane, fan)
    assert moved == 0 and same is low
    # a sharp edge: the nodes either side of the ridge face away from it
    sharp = up.copy()
    sharp[idx[:3].ravel()] = [-1.0, 0.0, 0.0]
    sharp[idx[4:].ravel()] = [1.0, 0.0, 0.0]
    assert not _creased(x, f, fa, fb, sharp).any()
    same, _, moved = _uncrease(x, sharp, f, ref, indptr, nbr, on_border, plane, fan)
    assert moved == 0 and same is x

    # a surface that squeezes what moves onto a narrow strip: every round
    # keeps the faces' orientation but thins them to slivers, and none is kept
    def squeeze(q):
        p, n = plane(q)
        p[:, 0] = 3.0 + 0.02 * (p[:, 0] - 3.0)
        return p, n

    same, _, moved = _uncrease(x, up, f, ref, indptr, nbr, on_border, squeeze, fan)
    assert moved == 0 and same is x
