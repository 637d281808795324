"""The triangle mesh stage: the border band out to the data's border."""

from __future__ import annotations

import numpy as np
import pytest

import shapes
from conftest import data_file
from topoest_cl import estimate, io
from topoest_cl.metrics import point_to_mesh
from topoest_cl.topology import analyse, edges_of, orient_faces, vertex_fans
from topoest_cl.triangulation import border_band, border_half_edges, border_points


def _grid(nx: int = 6, ny: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A flat triangulated rectangle [0, nx-1] x [0, ny-1] (one border loop)."""
    xs, ys = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(nx * ny)]
    i = np.arange(nx - 1)[None, :] + nx * np.arange(ny - 1)[:, None]
    i = i.ravel()
    f = np.concatenate([np.c_[i, i + 1, i + nx + 1], np.c_[i, i + nx + 1, i + nx]])
    return v, orient_faces(f, v)


def _bottom_points(v: np.ndarray, bottom: np.ndarray) -> np.ndarray:
    """A border point 0.8 below each bottom vertex, out along the diagonal at
    the two corners (straight down there the side's ramp would be flat)."""
    pts = np.full(v.shape, np.nan)
    pts[bottom] = v[bottom] + [0.0, -0.8, 0.0]
    pts[bottom[0]] = v[bottom[0]] + [-0.57, -0.57, 0.0]
    pts[bottom[-1]] = v[bottom[-1]] + [0.57, -0.57, 0.0]
    return pts


def _check(v: np.ndarray, f: np.ndarray) -> None:
    e, c, _ = edges_of(f)
    assert c.max() <= 2 and (vertex_fans(f, len(v)) == 1).all()
    he = np.stack([f, np.roll(f, -1, 1)], 2).reshape(-1, 2)
    assert len(np.unique(he, axis=0)) == len(he)
    assert analyse(v, f).is_cts


def test_band_runs_the_border_along_the_points_given():
    v, f = _grid()
    bottom = np.flatnonzero(v[:, 1] == 0)
    pts = _bottom_points(v, bottom)
    v2, f2, e_of = border_band(v, f, pts)
    _check(v2, f2)
    t0, t1 = analyse(v, f), analyse(v2, f2)
    assert (t1.euler, t1.boundary_loops, t1.components) == (t0.euler, t0.boundary_loops, t0.components)
    # one new vertex per bottom vertex, at its point; two faces per bottom
    # edge, and a ramp from each corner's up the side
    assert (e_of[bottom] >= 0).all() and (np.delete(e_of, bottom) < 0).all()
    np.testing.assert_array_equal(v2[e_of[bottom]], pts[bottom])
    assert len(f2) == len(f) + 2 * (bottom.size - 1) + 2
    # the new border runs along them: each in two or three faces, as a border vertex
    u, w, _ = border_half_edges(f2)
    assert set(e_of[bottom].tolist()) <= set(u.tolist()) | set(w.tolist())
    assert set(np.bincount(f2.ravel())[e_of[bottom]].tolist()) <= {2, 3}
    assert v2[:, 1].min() == -0.8


def test_band_ramps_where_a_point_is_missing_and_drops_a_bad_one():
    v, f = _grid()
    bottom = np.flatnonzero(v[:, 1] == 0)
    pts = _bottom_points(v, bottom)
    pts[bottom[2]] = np.nan  # no border point there: ramps on both sides
    pts[bottom[4]] = v[bottom[4]] + [0.0, 0.3, 0.0]  # inside the mesh: its faces would turn over
    v2, f2, e_of = border_band(v, f, pts)
    _check(v2, f2)
    assert analyse(v2, f2).boundary_loops == 1
    assert e_of[bottom[2]] < 0 and e_of[bottom[4]] < 0
    assert (e_of[bottom[[0, 1, 3, 5]]] >= 0).all()
    # the vertex alone between two band vertices closes its notch
    lone = sorted([bottom[2], e_of[bottom[1]], e_of[bottom[3]]])
    assert lone in np.sort(f2, axis=1).tolist()
    u, w, _ = border_half_edges(f2)
    assert bottom[2] not in set(u.tolist()) | set(w.tolist())
    # no face of the band turned against the mesh
    n = np.cross(v2[f2[:, 1]] - v2[f2[:, 0]], v2[f2[:, 2]] - v2[f2[:, 0]])
    assert (n[:, 2] * np.sign(n[0, 2]) > 0).all()


def test_border_points_are_straight_out_and_each_serves_one_vertex():
    v, f = _grid()
    rim = np.c_[np.arange(-10, 51) / 10.0, np.full(61, -0.7), np.zeros(61)]  # the data's border, below the mesh
    e = border_points(v, f, len(v), np.zeros(len(v), np.int64), rim, np.zeros(len(rim), np.int64))
    bottom = np.flatnonzero(v[:, 1] == 0)
    got = ~np.isnan(e).any(axis=1)
    assert got[bottom].all()
    inner = bottom[1:-1]  # (the corners look out along the diagonal)
    np.testing.assert_allclose(e[inner], v[inner] + [0.0, -0.7, 0.0], atol=1e-9)
    assert (e[bottom[[0, -1]], 1] < -0.5).all()
    # the other border vertices (sides, top) find no border point out of them within reach
    assert len(np.unique(e[got], axis=0)) == got.sum()
    # a border point of another patch does not serve
    e2 = border_points(v, f, len(v), np.zeros(len(v), np.int64), rim, np.ones(len(rim), np.int64))
    assert np.isnan(e2).all()


def test_the_mesh_reaches_the_disks_rim():
    """Before the band the fan mesh stopped at its border patches'
    centroids, half a patch in from the rim: a disk at K = 50 had its points
    2.2 % of its radius from the mesh on average, 19 % at most; with it
    0.04 % and 8 % (measured)."""
    pts = shapes.disk()
    for k in (50, 200):
        r = estimate(pts, k)
        d = np.abs(point_to_mesh(pts, r.vertices, r.faces))
        assert d.mean() < 0.002 and d.max() < 0.12, k
        e, c, _ = edges_of(r.faces)
        rad = np.linalg.norm(r.vertices[np.unique(e[c == 1]), :2], axis=1)
        assert np.median(rad) > 0.97  # the border on the rim (0.87-0.97 before)
    # closed data has no border and no band
    assert estimate(shapes.sphere(), 100).stats["border_band_vertices"] == 0


@pytest.mark.parametrize("name, mode, k, far_share", [
    ("bun000.ply", "points", 400, 0.035),
    ("stanford-bunny.obj", "mesh", 800, 0.012),
])
def test_open_data_is_covered_to_its_border(name, mode, k, far_share):
    """The share of input points more than 1 % of the diagonal from the
    mesh, measured: bun000, K = 400, 7.0 % -> 1.9 %; the bunny mesh, K =
    800 (its five base holes), 1.9 % -> 0.8 %.  Those left are strips of
    data narrower than a patch (bun000's ragged edges)."""
    p = data_file(name)
    data = io.read_points(p) if mode == "points" else io.read_mesh(p)
    pts = data if mode == "points" else data[0]
    r = estimate(data, k)
    d = np.abs(point_to_mesh(pts, r.vertices, r.faces)) / np.linalg.norm(np.ptp(pts, axis=0))
    assert (d > 0.01).mean() < far_share
    assert r.stats["border_band_vertices"] > 0


def _polygons_by_walking(f: np.ndarray, k: int) -> list[list[int]]:
    """Reference for :func:`patch_polygons`: walk each vertex's faces from
    the face after which none comes on the border (else its first face),
    to the face holding the half-edge back."""
    out = []
    for p in range(k):
        inc = [(t, int(np.flatnonzero(f[t] == p)[0])) for t in range(len(f)) if p in f[t]]
        if not inc:
            out.append([])
            continue
        def nxt(t, c):
            w = f[t, c - 1]
            for t2, c2 in inc:
                if f[t2, (c2 + 1) % 3] == w:
                    return (t2, c2)
            return None
        preds = {nxt(t, c) for t, c in inc} - {None}
        start = next((tc for tc in inc if tc not in preds), inc[0])
        seq, cur = [start], nxt(*start)
        while cur is not None and cur != start:
            seq.append(cur)
            cur = nxt(*cur)
        out.append([k + t for t, _ in seq])
    return out


@pytest.mark.parametrize("closed", [True, False])
def test_patch_polygons_walk_round_each_vertex(closed):
    """Each vertex's faces in cyclic order (an open chain from the border
    on an open mesh), as a walk round the vertex finds them."""
    from topoest_cl.triangulation import patch_polygons

    if closed:
        pts = shapes.sphere(300, seed=1)
        from scipy.spatial import ConvexHull

        f = orient_faces(ConvexHull(pts).simplices, pts)
    else:
        pts, f = _grid(7, 5)
    rng = np.random.default_rng(0)
    f = f[rng.permutation(len(f))]
    f = np.roll(f, 1, axis=1)  # (the same faces, other first corners)
    k = int(f.max()) + 1
    got = patch_polygons(f, k + 2)  # two vertices no face uses
    want = _polygons_by_walking(f, k + 2)
    assert [g.tolist() for g in got] == want
    assert got[-1].size == 0 and got[-2].size == 0
    assert all(len(g) == np.count_nonzero((f == p).any(axis=1)) for p, g in enumerate(got))
