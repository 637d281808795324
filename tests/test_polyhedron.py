"""Hole fills of the dual (polyhedron stage) in isolation."""

from __future__ import annotations

import numpy as np
import pytest

from topoest_cl.polyhedron import _fill_loop, _folded


def _l_shaped_hole():
    """An L-shaped hole (area 3, reflex corner at vertex 3) in the plane
    z = 0, with one existing triangle outside each of its edges."""
    p2 = np.array([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)], float)
    n = len(p2)
    apex_pts = []
    for i in range(n):
        a, b = p2[i], p2[(i + 1) % n]
        d = b - a
        out = np.array([d[1], -d[0]]) / np.linalg.norm(d)  # the loop runs counter-clockwise
        apex_pts.append(0.5 * (a + b) + 0.5 * out)
    c = np.c_[np.r_[p2, apex_pts], np.zeros(2 * n)]
    apex = {(min(i, (i + 1) % n), max(i, (i + 1) % n)): n + i for i in range(n)}
    edges = set(apex) | {(i, n + i) for i in range(n)} | {((i + 1) % n, n + i) for i in range(n)}
    return c, n, apex, {(min(a, b), max(a, b)) for a, b in edges}


def _signed_areas(c: np.ndarray, tris) -> np.ndarray:
    x = c[np.asarray(tris)][:, :, :2]
    u, v = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]
    return 0.5 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])


def test_folded_tells_a_fold_from_a_continuation():
    a, b = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]])
    below, above = np.array([[0.5, -1.0, 0]]), np.array([[0.5, 1.0, 0]])
    crease = np.array([[0.5, 0.0, 1.0]])  # a 90 degree edge, as on fandisk
    assert not _folded(a, b, below, above)[0]
    assert _folded(a, b, below, below + [[0.2, 0.1, 0.0]])[0]
    assert not _folded(a, b, below, crease)[0]


@pytest.mark.parametrize("start", range(6))
def test_fill_into_the_mesh_never_folds(start):
    """From every start of the loop the fill that goes into the mesh covers
    the hole exactly (all triangles counter-clockwise, areas summing to 3);
    the probe fill, ears in loop order, overlaps itself from 4 of the 6."""
    c, n, apex, edges = _l_shaped_hole()
    loop = [int(x) for x in np.roll(np.arange(n), -start)]
    fill = _fill_loop(loop, c, edges, set(), apex)
    sa = _signed_areas(c, fill)
    assert len(fill) == n - 2 and (sa > 0).all() and np.isclose(sa.sum(), 3.0)
    probe = _signed_areas(c, _fill_loop(loop, c, edges, set()))
    assert np.isclose(probe.sum(), 3.0)  # a triangulation of the loop all the same
    if start in (0, 2, 3, 5):
        assert (probe < 0).any()


def test_a_weak_face_folded_onto_a_strong_one_is_the_hinge():
    from topoest_cl.polyhedron import _hinge_faces

    c = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.5, 1.0, 0], [0.5, 0.8, 0.05], [0.5, -1.0, 0]])
    faces = np.array([[0, 1, 2], [0, 1, 3]])  # apexes 2 and 3 on the same side: folded
    assert _hinge_faces(faces, np.array([3, 1]), c).tolist() == [False, True]
    assert _hinge_faces(faces, np.array([1, 3]), c).tolist() == [True, False]
    assert not _hinge_faces(faces, np.array([3, 3]), c).any()  # no side to prefer
    assert not _hinge_faces(faces, np.array([0, 3]), c).any()  # fills are never hinges
    flat = np.array([[0, 1, 2], [0, 1, 4]])  # a flat continuation
    assert not _hinge_faces(flat, np.array([3, 1]), c).any()
    # a partial fold (45 degrees between the half-planes) is folded, but no hinge
    c45 = np.r_[c, [[0.5, np.cos(np.pi / 4), np.sin(np.pi / 4)]]]
    assert _folded(c45[[0]], c45[[1]], c45[[2]], c45[[5]])[0]
    assert not _hinge_faces(np.array([[0, 1, 2], [0, 1, 5]]), np.array([3, 1]), c45).any()


@pytest.mark.parametrize("reverse", [False, True])
def test_zip_joins_two_loops_into_an_annulus(reverse):
    """Two concentric loops of 12 and 17 vertices, the inner one given in
    either direction: the strip has 29 triangles, uses every loop edge once
    and no diagonal twice, and closes the annulus without a twist (its
    triangles all face the same way)."""
    from topoest_cl.polyhedron import _zip
    from topoest_cl.topology import analyse

    t_in, t_out = np.linspace(0, 2 * np.pi, 12, endpoint=False), np.linspace(0, 2 * np.pi, 17, endpoint=False) + 0.1
    c = np.r_[np.c_[np.cos(t_in), np.sin(t_in), np.zeros(12)], np.c_[2 * np.cos(t_out), 2 * np.sin(t_out), np.zeros(17)]]
    a = list(range(12))[:: -1 if reverse else 1]
    b = list(range(12, 29))
    tris, mean_diag = _zip(a, b, c)
    assert len(tris) == 29 and 1.0 < mean_diag < 1.6
    topo = analyse(c, np.array(tris))
    assert topo.is_cts and topo.boundary_loops == 2 and topo.euler == 0
    n = np.cross(*(c[np.array(tris)[:, j]] - c[np.array(tris)[:, 0]] for j in (1, 2)))
    assert (np.sign(n[:, 2]) == np.sign(n[0, 2])).all()


def test_valence_flips_make_hexagons_on_pat_diagonals(bunny_points):
    """Flipping dual edges to the other diagonal of a four-patch junction
    (only where those two patches touch in the data) brings patch valences
    to 6: bunny K = 800, seed 0, hexagonal patches 51.7 % -> about 60 %, the
    same genus and border, every new dual edge a PAT pair or inside a hole fill."""
    from topoest_cl import pipeline as P
    from topoest_cl.adjacency import patch_adjacency
    from topoest_cl.partition import partition
    from topoest_cl.polyhedron import build_dual
    from topoest_cl.subcluster import subcluster
    from topoest_cl.topology import analyse, edges_of

    prep = P._prepare(bunny_points, [800])
    sp = prep.surface.points
    part = partition(sp, 800, seed=0)
    labels, _ = subcluster(part.labels, prep.surface.edges, min_size=10)
    kk = int(labels.max()) + 1
    cents, normals, _ = P._patch_geometry(sp, labels, kk)
    pairs, _ = patch_adjacency(labels, prep.surface.edges, min_edges=1)
    plain = build_dual(cents, normals, pairs, sp, labels, flip_valence=False)
    flipped = build_dual(cents, normals, pairs, sp, labels)
    assert flipped.stats["valence_flips"] > 20
    ta, tb = analyse(cents, plain.faces), analyse(cents, flipped.faces)
    # (an isolated patch is unreferenced in both; the pipeline merges it)
    assert tb.non_manifold_edges == tb.non_manifold_vertices == tb.duplicate_faces == tb.degenerate_faces == 0 and tb.oriented
    assert (tb.genus, tb.boundary_loops, tb.euler, tb.unreferenced_vertices) == (ta.genus, ta.boundary_loops, ta.euler, ta.unreferenced_vertices)
    ea, eb = (edges_of(d.faces)[0] for d in (plain, flipped))
    new = {tuple(x) for x in eb.tolist()} - {tuple(x) for x in ea.tolist()}
    pat = {tuple(x) for x in np.sort(pairs, axis=1).tolist()}
    # a new dual edge joins adjacent patches, or lies inside a hole fill
    # (both its triangles fill faces: no data decides that diagonal)
    fill = flipped.faces[flipped.votes == 0]
    in_fill = {tuple(x) for t in np.sort(fill, axis=1).tolist() for x in ((t[0], t[1]), (t[1], t[2]), (t[0], t[2]))}
    assert new and new <= pat | in_fill and new & pat
    assert all(sum(set(e) <= set(t) for t in fill.tolist()) == 2 for e in new - pat)

    def hexagons(faces):
        deg = np.bincount(edges_of(faces)[0].reshape(-1), minlength=kk)
        return (deg[deg > 0] == 6).mean()

    assert hexagons(flipped.faces) > hexagons(plain.faces) + 0.05


def test_spacing_tree_keeps_each_samples_spacing():
    """The hole probes' spacing (8th of 16 neighbours) is the same through
    the caching tree as by a plain search, and each point is searched once."""
    from scipy.spatial import cKDTree

    from topoest_cl.polyhedron import _SpacingTree

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(500, 3))
    plain = cKDTree(pts)
    cached = _SpacingTree(plain)
    idx = rng.integers(0, 500, 200)
    want = plain.query(pts[idx], 17)[0][:, 8]
    assert np.array_equal(cached.spacing(idx), want)
    assert (cached.known >= 0).sum() == np.unique(idx).size
    cached.tree = None  # a second ask for the same points needs no search
    assert np.array_equal(cached.spacing(idx[::-1]), want[::-1])
    # a tree of fewer than 17 points: its farthest neighbour's middle, as before
    few = cKDTree(pts[:9])
    assert np.array_equal(_SpacingTree(few).spacing(np.arange(9)), few.query(pts[:9], 9)[0][:, 4])


def _moebius(n: int) -> np.ndarray:
    """Faces of a Moebius strip of ``n`` quads (vertices 0..2n-1, top i and
    bottom n + i), each quad as two triangles wound one way."""
    f = []
    for i in range(n):
        a, b = i, n + i
        if i < n - 1:
            c, d = i + 1, n + i + 1
        else:
            c, d = n, 0  # the half twist: top joins bottom
        f += [(a, b, c), (b, d, c)]
    return np.array(f, np.int64)


@pytest.mark.parametrize("n", [6, 25])
def test_local_twist_drops_the_least_supported_face_of_a_short_twist(n):
    """A Moebius strip is one orientation-reversing cycle of 2 n faces: at
    up to TWIST_CYCLE_MAX faces its least supported face goes (and only
    it), a longer one is left to the global orientation; an orientable
    strip (no twist) loses nothing, whatever its votes."""
    from topoest_cl.polyhedron import TWIST_CYCLE_MAX, _local_twist

    f = _moebius(n)
    votes = np.arange(len(f))[::-1] + 3
    weak = 2 * n // 2 + 1
    votes[weak] = 1
    drop = _local_twist(f, votes)
    if 2 * n <= TWIST_CYCLE_MAX:
        assert np.flatnonzero(drop).tolist() == [weak]
    else:
        assert not drop.any()
    # the same strip without the twist (its last quad closes top to top)
    g = f.copy()
    g[-2:] = [(n - 1, 2 * n - 1, 0), (2 * n - 1, n, 0)]
    assert not _local_twist(g, votes).any()
    # both, as two pieces of one dual: the twisted one's face goes
    both = _local_twist(np.concatenate([g, f + 2 * n]), np.r_[votes, votes])
    assert np.flatnonzero(both).tolist() == ([len(g) + weak] if 2 * n <= TWIST_CYCLE_MAX else [])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_umbrella_candidates_are_the_delaunay_triangles_of_a_plane(seed):
    """Each patch's local Delaunay star in its tangent plane: on a jittered
    12 x 12 grid of centroids in a tilted plane whose PAT holds the
    Delaunay edges plus a third of the two-hop pairs (spokes the star must
    drop), the junctions proposed by the interior patches are exactly the
    Delaunay triangles round them (checked with scipy.spatial.Delaunay;
    the stars settle in rounds of fewer and fewer patches)."""
    from scipy.spatial import ConvexHull, Delaunay

    from topoest_cl.polyhedron import umbrella_candidates

    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(12), np.arange(12)), -1).reshape(-1, 2).astype(float)
    p2 = g + rng.uniform(-0.35, 0.35, g.shape)
    s = Delaunay(p2).simplices
    e = np.unique(np.sort(np.r_[s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]], axis=1), axis=0)
    n = len(p2)
    adj = np.zeros((n, n), bool)
    adj[e[:, 0], e[:, 1]] = adj[e[:, 1], e[:, 0]] = True
    two = np.argwhere(np.triu((adj.astype(int) @ adj.astype(int)) > 0, 1) & ~adj)
    pairs = np.unique(np.r_[e, two[rng.random(len(two)) < 0.3]], axis=0)
    # the plane tilted: the stars are judged in the patches' own tangent frames
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    c = np.c_[p2, np.zeros(n)] @ q.T + rng.normal(size=3)
    normals = np.tile(q[:, 2], (n, 1))
    cand = umbrella_candidates(c, normals, pairs)
    assert cand.shape[1] == 3 and len(pairs) > len(e) + 50
    interior = set(np.setdiff1d(np.arange(n), ConvexHull(p2).simplices).tolist())
    got = {tuple(sorted(r)) for r in cand.tolist() if r[0] in interior}
    want = {tuple(sorted(t)) for t in s.tolist() if interior & set(t)}
    assert got == want


def test_quad_junctions_are_four_patches_met_at_a_point():
    """Four patches round a point in a plane (the quadrants of a square),
    each adjacent to the two beside it and not to the one across: every
    star sees its two neighbours next to each other, so the cycle is a
    four-patch junction, split along the shorter diagonal.  The link of a
    valence-4 patch (a fifth patch in the middle, adjacent to all four) is
    the same cycle without a diagonal, and is none: there the centre lies
    between the two in every star."""
    from topoest_cl.polyhedron import quad_junctions, umbrella_candidates

    c = np.array([[1.0, 1.2, 0], [-1.0, 1.2, 0], [-1.0, -1.2, 0], [1.0, -1.2, 0]])
    ring = np.array([[0, 1], [1, 2], [2, 3], [0, 3]])
    normals = np.tile([0.0, 0, 1], (4, 1))
    tri, gaps = umbrella_candidates(c, normals, ring, gaps=True)
    assert len(tri) == 0 and len(gaps) == 4
    q = quad_junctions(gaps, c)
    assert q.shape == (1, 4)
    # a cycle of the four, its first and third corners the shorter diagonal
    assert sorted(q[0].tolist()) == [0, 1, 2, 3]
    assert all(tuple(sorted((q[0][i], q[0][(i + 1) % 4]))) in {tuple(x) for x in ring.tolist()} for i in range(4))
    assert {q[0][0], q[0][2]} in ({0, 2}, {1, 3})
    # the diagonals 0-2 and 1-3 are equally long: stretch it, the other wins
    c2 = c * [1.0, 3.0, 1.0]
    c2[0] += [0.3, 0, 0]
    q2 = quad_junctions(umbrella_candidates(c2, normals, ring, gaps=True)[1], c2)
    d = lambda a, b: np.linalg.norm(c2[a] - c2[b])  # noqa: E731
    assert d(q2[0][0], q2[0][2]) <= d(q2[0][1], q2[0][3])
    centre = np.r_[c, [[0.0, 0, 0]]]
    spokes = np.r_[ring, [[0, 4], [1, 4], [2, 4], [3, 4]]]
    tri5, gaps5 = umbrella_candidates(centre, np.tile([0.0, 0, 1], (5, 1)), spokes, gaps=True)
    assert len(tri5) == 4 * 3 and len(quad_junctions(gaps5, centre)) == 0


def _grid(nx: int, ny: int, x0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A planar grid of unit squares, two triangles each, from x = x0:
    vertices ``(nx ny, 3)``, faces, and the vertex ids ``(nx, ny)``."""
    xs, ys = np.meshgrid(np.arange(nx) + x0, np.arange(ny), indexing="ij")
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(nx * ny)]
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return v, np.r_[np.c_[a, b, c], np.c_[a, c, d]], idx


def _flap(gap: float, necks: tuple[int, ...], lift: float = 0.0):
    """A 6 x 6 grid (the rest) and a 3 x 6 grid beside it, ``gap`` away
    (the piece cut off), joined in the PAT only by pairs across the gap at
    the rows ``necks``; the piece turned up by ``lift`` radians about its
    near edge.  Returns centroids, faces, PAT pairs, the piece's faces, and
    labels and a border test under which every patch is on the data's
    border."""
    from topoest_cl.polyhedron import _spurious_components

    v1, f1, i1 = _grid(6, 6, 0.0)
    v2, f2, i2 = _grid(3, 6, 0.0)
    x = v2[:, 0]
    v2 = np.c_[5.0 + gap + x * np.cos(lift), v2[:, 1], x * np.sin(lift)]
    i2 = i2 + len(v1)
    c, f = np.r_[v1, v2], np.r_[f1, f2 + len(v1)]
    grid_pairs = [np.c_[i[:-1].ravel(), i[1:].ravel()] for i in (i1, i2)] + [np.c_[i[:, :-1].ravel(), i[:, 1:].ravel()] for i in (i1, i2)]
    pairs = np.concatenate(grid_pairs + [np.array([[i1[5, r], i2[0, r]] for r in necks], np.int64).reshape(-1, 2)])
    drop = _spurious_components(f, pairs, len(c))
    labels = np.arange(len(c))
    return c, f, pairs, drop, labels, lambda idx: np.ones(len(idx), bool)


@pytest.mark.parametrize("necks, loops", [((1, 4), 2), ((2,), 1)])
def test_a_piece_cut_off_is_bridged_to_the_rest_at_its_necks(necks, loops):
    """A piece of the dual joined to the rest only by PAT pairs across a gap
    (a flap of data at a range view's silhouette: bun000 dropped one, 7 %
    of the diagonal off the mesh) gets one bridge of two triangles per
    neck: one component, manifold, orientable; two necks make an annulus
    (the gap is an opening), one a disk.  A piece is tried once."""
    from topoest_cl.polyhedron import BRIDGE_RUNG, _bridge_cut_off
    from topoest_cl.topology import analyse, edges_of

    c, f, pairs, drop, labels, border = _flap(1.0, necks)
    assert drop.sum() == 20  # the piece's faces
    tried: set = set()
    tris = _bridge_cut_off(f, drop, c, pairs, tried, labels, border)
    assert len(tris) == 2 * len(necks)
    from topoest_cl.topology import orient_faces

    g = orient_faces(np.r_[f, np.array(tris)], c)
    t = analyse(c, g)
    assert t.is_cts, t.problems()
    assert (t.components, t.boundary_loops, t.euler) == (1, loops, 2 - loops)
    e = edges_of(np.array(tris))[0]
    assert np.linalg.norm(c[e[:, 0]] - c[e[:, 1]], axis=1).max() <= BRIDGE_RUNG * 1.0 + 1e-9
    assert _bridge_cut_off(f, drop, c, pairs, tried, labels, border) == []


@pytest.mark.parametrize("gap, lift, on_border", [(4.0, 0.0, True), (1.0, np.radians(170.0), True), (1.0, 0.0, False)])
def test_no_bridge_across_a_wide_gap_a_fold_or_off_the_border(gap, lift, on_border):
    """No bridge where the gap is wider than twice the loops' edges, where
    the piece is folded back over the rest (170 degrees), or where the
    patches of the pair hold no point on the data's border (a piece that a
    repair cut off inside the data: the bunny's ear at K = 100, which the
    topology rounds refine instead)."""
    from topoest_cl.polyhedron import _bridge_cut_off

    c, f, pairs, drop, labels, border = _flap(gap, (1, 4), lift)
    test = border if on_border else (lambda idx: np.zeros(len(idx), bool))
    assert _bridge_cut_off(f, drop, c, pairs, set(), labels, test) == []


def _sectors(pts: np.ndarray, m: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labels of ``pts (n, 3)`` by angle round the z axis in ``m`` sectors,
    their centroids ``(m, 3)`` and a 12-nearest graph ``(E, 2)``."""
    from scipy.spatial import cKDTree

    labels = ((np.arctan2(pts[:, 1], pts[:, 0]) + np.pi) / (2 * np.pi) * m).astype(np.int64) % m
    cents = np.stack([pts[labels == i].mean(axis=0) for i in range(m)])
    nb = cKDTree(pts).query(pts, 13)[1][:, 1:]
    edges = np.c_[np.repeat(np.arange(len(pts)), 12), nb.reshape(-1)]
    return labels, cents, edges


@pytest.mark.parametrize("shape", ["rim", "disk", "cone"])
def test_a_cap_over_a_rim_is_no_junction(shape):
    """Three patches round an open cylinder's rim each meet the next, and
    all three nowhere: the junction they propose (an open cylinder at K =
    6, 2 of 234 random draws: both rims capped, genus 0 with no loop) is
    false.  Three sectors of a disk, or of a cone sharp enough that the
    mid-point of their centroids lies well off the data, meet at the centre
    (the apex): a junction."""
    from scipy.spatial import cKDTree

    from topoest_cl.polyhedron import JUNCTION_GAP, _false_junctions

    rng = np.random.default_rng(0)
    t = rng.uniform(0, 2 * np.pi, 3000)
    if shape == "rim":
        r, z = np.ones(3000), rng.uniform(0, 1, 3000)
    else:
        r = np.sqrt(rng.uniform(0, 1, 3000))
        z = -3.0 * r if shape == "cone" else np.zeros(3000)
    pts = np.c_[r * np.cos(t), r * np.sin(t), z]
    labels, cents, edges = _sectors(pts)
    tri = np.array([[0, 1, 2]])
    c = cents[tri[0]]
    gap = cKDTree(pts).query(c.mean(axis=0))[0] / np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1).mean()
    # the rim's and the cone's mid-points are off the data, the disk's on it
    assert (gap >= JUNCTION_GAP) == (shape != "disk")
    assert _false_junctions(tri, cents, cKDTree(pts), labels, edges).tolist() == [shape == "rim"]
