"""The independent CTS counting code (topoest_cl.topology) on meshes of known topology."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import data_file
from topoest_cl import io
from topoest_cl.topology import analyse, orient_faces, surface_shape

TETRA_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_tetrahedron_is_closed_genus_0_and_outward():
    t = analyse(TETRA_V, TETRA_F)
    assert (t.V, t.E, t.F, t.euler, t.genus, t.boundary_loops, t.components) == (4, 6, 4, 2, 0, 0, 1)
    assert t.is_cts
    flipped = TETRA_F[:, ::-1]
    o = orient_faces(flipped, TETRA_V)
    np.testing.assert_array_equal(np.sort(o, 1), np.sort(TETRA_F, 1))
    vol = np.einsum("ij,ij->", TETRA_V[o[:, 0]], np.cross(TETRA_V[o[:, 1]], TETRA_V[o[:, 2]]))
    assert vol > 0


def test_non_manifold_cases_are_counted():
    v = np.r_[TETRA_V, [[2, 2, 2], [3, 2, 2], [2, 3, 2]]]
    t = analyse(v, np.r_[TETRA_F, [[3, 4, 5]]])  # a triangle hanging on vertex 3 only
    assert t.non_manifold_vertices == 1 and not t.is_cts
    t = analyse(v, np.r_[TETRA_F, [[0, 1, 4]]])  # edge 0-1 in three faces
    assert t.non_manifold_edges == 1 and not t.is_cts
    t = analyse(v, TETRA_F)
    assert t.unreferenced_vertices == 3 and not t.is_cts
    t = analyse(TETRA_V, np.r_[TETRA_F, TETRA_F[:1]])
    assert t.duplicate_faces == 1
    bad = TETRA_F.copy()
    bad[0] = bad[0][::-1]
    assert not analyse(TETRA_V, bad).oriented


@pytest.mark.parametrize("name,genus,loops", [("rocker-arm.obj", 1, 0), ("fandisk.obj", 0, 0), ("stanford-bunny.obj", 0, 5)])
def test_reference_meshes(name, genus, loops):
    v, f = io.read_mesh(data_file(name))
    rng = np.random.default_rng(0)
    scrambled = f.copy()
    flip = rng.random(len(f)) < 0.5
    scrambled[flip] = scrambled[flip][:, ::-1]
    o = orient_faces(scrambled, v)
    t = analyse(v, o)
    assert t.oriented and t.genus == genus and t.boundary_loops == loops and t.components == 1
    assert t.non_manifold_edges == 0 and t.non_manifold_vertices == 0


@pytest.mark.parametrize("name", ["rocker-arm.obj", "fandisk.obj", "stanford-bunny.obj"])
def test_surface_shape_agrees_with_the_full_count(name):
    v, f = io.read_mesh(data_file(name))
    t = analyse(v, f)
    assert surface_shape(f) == (t.genus, t.boundary_loops, t.components)
    # a disk beside it: loops and components add up; unreferenced vertices do not count
    g = np.r_[f, TETRA_F[1:] + len(v) + 5]
    assert surface_shape(g) == (t.genus, t.boundary_loops + 1, t.components + 1)


def test_surface_shape_of_small_cases():
    assert surface_shape(TETRA_F) == (0, 0, 1)
    assert surface_shape(TETRA_F[1:]) == (0, 1, 1)  # a disk
    assert surface_shape(np.r_[TETRA_F, [[0, 1, 4]]]) is None  # edge 0-1 in three faces
    assert surface_shape(np.zeros((0, 3), np.int64)) == (0, 0, 0)


def test_moebius_strip_is_not_orientable():
    n = 12
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = []
    for a in ang:
        for s in (-0.3, 0.3):
            v.append([(1 + s * np.cos(a / 2)) * np.cos(a), (1 + s * np.cos(a / 2)) * np.sin(a), s * np.sin(a / 2)])
    v = np.array(v)
    f = []
    for i in range(n):
        a0, a1 = 2 * i, 2 * i + 1
        if i < n - 1:
            b0, b1 = 2 * i + 2, 2 * i + 3
        else:
            b0, b1 = 1, 0  # the half twist
        f += [[a0, b0, a1], [a1, b0, b1]]
    with pytest.raises(ValueError, match="not orientable"):
        orient_faces(np.array(f))


def _grid_with_a_small_handle(n: int = 20, a: tuple[int, int] = (5, 5), b: tuple[int, int] = (5, 8), handle: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """A flat ``n`` x ``n`` grid of quads (two triangles each) with the
    cells ``a`` and ``b`` taken out and their rims joined by a tube of four
    quads: genus 1, one border, the handle a few rings across (``handle``
    False: the plain grid)."""
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    faces = []
    for i in range(n):
        for j in range(n):
            if handle and (i, j) in (a, b):
                continue
            v00, v10, v01, v11 = idx[i, j], idx[i + 1, j], idx[i, j + 1], idx[i + 1, j + 1]
            faces += [(v00, v10, v11), (v00, v11, v01)]

    def rim(c):
        i, j = c
        return [idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]]

    ra, rb = rim(a), rim(b)
    for s in range(4 if handle else 0):
        a0, a1, b0, b1 = ra[s], ra[(s + 1) % 4], rb[s], rb[(s + 1) % 4]
        faces += [(a0, b0, b1), (a0, b1, a1)]
    v = np.stack(np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij"), -1).reshape(-1, 2)
    return np.c_[v, np.zeros(len(v))], np.array(faces, np.int64)


def test_local_handles_finds_a_handle_a_few_rings_across():
    from topoest_cl.topology import local_handles

    v, f = _grid_with_a_small_handle()
    assert surface_shape(f) == (1, 1, 1)
    h = local_handles(f, len(v))
    idx = np.arange(21 * 21).reshape(21, 21)
    # round the tube, not far from it
    assert h[idx[5, 5]] and h[idx[6, 9]] and h[idx[5, 7]]
    assert not h[idx[0, 0]] and not h[idx[15, 15]] and not h[idx[5, 15]]
    # one ring round a rim vertex does not reach the other rim
    assert not local_handles(f, len(v), rings=1).any()
    # centres given: the same answers for those
    c = np.array([idx[5, 5], idx[0, 0], idx[6, 9]])
    assert local_handles(f, len(v), centres=c).tolist() == h[c].tolist()
    # none on the plain grid, nor on a small torus all within reach (the
    # handle is the whole surface's, not a neighbourhood's)
    v0, f0 = _grid_with_a_small_handle(handle=False)
    assert surface_shape(f0) == (0, 1, 1) and not local_handles(f0, len(v0)).any()
    ft = _torus_grid(6, 4)
    assert surface_shape(ft) == (1, 0, 1) and not local_handles(ft, 24).any()


def _torus_grid(n: int, m: int) -> np.ndarray:
    """Faces of an ``n`` x ``m`` quad grid closed both ways (a torus)."""
    idx = np.arange(n * m).reshape(n, m)
    f = []
    for i in range(n):
        for j in range(m):
            v00, v10, v01, v11 = idx[i, j], idx[(i + 1) % n, j], idx[i, (j + 1) % m], idx[(i + 1) % n, (j + 1) % m]
            f += [(v00, v10, v11), (v00, v11, v01)]
    return np.array(f, np.int64)


def test_no_local_handle_on_meshes_of_real_handles():
    """The rocker arm's handle and a torus's are not within a few rings of
    any patch centre, at K = 50 to 1,000 and 20 to 200."""
    import shapes

    from topoest_cl import estimate
    from topoest_cl.topology import local_handles

    pts = io.read_points(data_file("rocker-arm.obj"))
    for data, ks in ((pts, (50, 200, 1000)), (shapes.torus(), (20, 100)), (shapes.double_torus(), (100,))):
        for k in ks:
            r = estimate(data, k, adapt_iterations=0)
            assert r.stats["genus"] >= 1
            assert not local_handles(r.faces, len(r.vertices), 3, np.arange(r.stats["patches"])).any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_graph_components_number_them_as_scipy_does(seed):
    """Unsorted edges with repeats, self-loops and isolated vertices, and
    none at all: the same count and the same labels as scipy's
    connected_components on a COO matrix (components numbered by their
    lowest vertex, whatever the order of the edges)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from topoest_cl.topology import graph_components

    rng = np.random.default_rng(seed)
    n = 500
    a, b = rng.integers(0, n, 400), rng.integers(0, n, 400)
    a[:20], b[:20] = a[20:40], a[20:40]  # repeats (reversed) and self-loops below
    a[40:45] = b[40:45]
    want = connected_components(coo_matrix((np.ones(a.size), (a, b)), shape=(n, n)), directed=False)
    got = graph_components(a, b, n)
    assert got[0] == want[0] and np.array_equal(got[1], want[1])
    assert 1 < got[0] < n
    o = np.argsort(a, kind="stable")
    assert np.array_equal(graph_components(a[o], b[o], n)[1], want[1])
    none = graph_components(np.zeros(0, np.int64), np.zeros(0, np.int64), 7)
    assert none[0] == 7 and none[1].tolist() == list(range(7))
