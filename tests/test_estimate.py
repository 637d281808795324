"""The topology core: every output is a CTS with the topology of the sampled surface."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shapes
from conftest import data_file
from topoest_cl import estimate, io
from topoest_cl.topology import analyse, edges_of, vertex_fans


def assert_cts(r, genus=None, loops=None, components=1):
    """Check the CTS conditions with our own counting, then the expected topology."""
    v, f = r.vertices, r.faces
    assert v.dtype == np.float64 and f.dtype == np.int64 and f.shape[1] == 3
    e, c, _ = edges_of(f)
    assert c.max() <= 2, "an edge is shared by more than two faces"
    assert (vertex_fans(f, len(v)) == 1).all(), "a vertex is non-manifold or unreferenced"
    he = np.stack([f, np.roll(f, -1, 1)], 2).reshape(-1, 2)
    assert len(np.unique(he, axis=0)) == len(he), "inconsistent winding"
    assert len(np.unique(np.sort(f, 1), axis=0)) == len(f), "duplicate faces"
    a = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert a.min() > 0, "degenerate face"
    t = analyse(v, f)
    assert t.is_cts
    assert t.V - t.E + t.F == t.euler == r.stats["V"] - r.stats["E"] + r.stats["T"]
    if components is not None:
        assert t.components == components
    if genus is not None:
        assert t.genus == genus, t
    if loops is not None:
        assert t.boundary_loops == loops, t
    if t.boundary_loops == 0 and t.components == 1:
        vol = np.einsum("ij,ij->", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]]))
        assert vol > 0, "closed surface not oriented outward"
    # adaptation keeps the faces and folds none of them: a face may turn over
    # only where it was folded against the surface and got unfolded
    if r.initial_vertices is not None:
        w = r.initial_vertices
        n0 = np.cross(w[f[:, 1]] - w[f[:, 0]], w[f[:, 2]] - w[f[:, 0]])
        n1 = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        turned = int(((n0 * n1).sum(1) <= 0).sum())
        assert turned <= r.stats.get("adapt_unfolded_faces", 0), "a triangle folded over during adaptation"
    # the polyhedral model: polygon i is a chain of distinct junctions around
    # mesh vertex i (the centroid of patch i), each step a fan triangle
    assert len(r.polygons) == r.stats["patches"] == len(r.centroids)
    np.testing.assert_array_equal(r.initial_vertices[: len(r.centroids)], r.centroids)
    faces = set(map(tuple, np.sort(f, 1).tolist()))
    for i, poly in enumerate(r.polygons):
        assert len(poly) >= 2 and len(set(poly.tolist())) == len(poly)
        steps = np.sort(np.c_[np.full(len(poly) - 1, i), poly[:-1], poly[1:]], 1)
        assert all(tuple(x) in faces for x in steps.tolist())
    # every input point belongs to a patch, but for the counted outliers
    assert r.labels.max() < len(r.polygons)
    assert (r.labels < 0).sum() == r.stats["outliers_dropped"] + r.stats["unmeshed_points"] or r.stats["duplicates_merged"]
    return t


@pytest.mark.parametrize("k", [50, 200, 800])
def test_sphere(k):
    assert_cts(estimate(shapes.sphere(), k), genus=0, loops=0)


@pytest.mark.parametrize("k", [50, 200])
def test_torus(k):
    assert_cts(estimate(shapes.torus(), k), genus=1, loops=0)


@pytest.mark.parametrize("k", [50, 200, 800])
def test_double_torus(k):
    assert_cts(estimate(shapes.double_torus(), k), genus=2, loops=0)


@pytest.mark.parametrize("name, k, seed, genus, loops", [
    ("bun000.ply", 146, 523, 0, 1),
    ("bun000.ply", 260, 74987, 0, 1),
    ("rocker-arm.obj", 196, 87146, 1, 0),
    ("rocker-arm.obj", 567, 1663, 1, 0),
    ("rocker-arm.obj", 231, 5895, 1, 0),
    ("fandisk.obj", 538, 16727, 0, 0),
    ("fandisk.obj", 630, 71477, 0, 0),
])
def test_cases_found_exploring_random_k_and_seeds(name, k, seed, genus, loops):
    """Random K and seeds on the data files (670 draws): bun000 raised at 6
    of them (a piece of the data three patches large is one lone triangle of
    the dual; its rim was "filled" by the same face again, a duplicate);
    the rocker arm points kept a 7-patch hole open whose second fill lies
    on the data everywhere but over a crease (54 and 73 degrees from two
    patches' planes, over the 45 that a partial fill allows).  At K = 567
    the rocker arm's refined dual had a hole of 61 patches, long enough for
    the rim of a strip of data, and 59 % of them with a false border point
    (its rows of samples): kept open by the strip rule's 50 % then, filled
    now (:data:`~topoest_cl.polyhedron.STRIP_SHARE`).  At K = 231 a 10-patch
    hole over a sampling gap, 30 % of its patches with a border point, was
    kept as an opening; loops under half are refined now
    (:data:`~topoest_cl.pipeline.FALSE_OPENING_SHARE`).  The fandisk
    points made a handle at 2 of about 300 draws: the graph had an edge
    across a groove (0.2 long, 1.1 round by the surface), offset 0.46 and
    0.95 of its length along the two normals, under the 0.5 cut for one."""
    p = data_file(name)
    if name == "bun000.ply":
        r = estimate(io.read_points(p), k, seed=seed, adapt_iterations=0)
        t = assert_cts(r, genus=genus, components=None)
        assert t.boundary_loops >= loops and t.euler == 2 * t.components - t.boundary_loops
        assert_each_component_open(r.faces)
    else:
        assert_cts(estimate(io.read_mesh(p)[0], k, seed=seed, adapt_iterations=0), genus=genus, loops=loops)


@pytest.mark.parametrize("k, seed", [(642, 12843), (584, 2732)])
def test_a_handle_of_the_sampling_is_taken_out(k, seed, monkeypatch):
    """The fandisk points at 10 points a patch (found exploring, 2 of about
    1,700 random K and seeds): genus 1, by a handle about 80 faces round
    across a groove, with no reference shape to tell (too few points a
    patch).  Such a handle, within three rings of a patch centre, is the
    sampling's; the patches round it are laid out anew
    (:func:`~topoest_cl.pipeline._handle_rounds`): genus 0 after one round."""
    import topoest_cl.pipeline as P

    pts = io.read_points(data_file("fandisk.obj"))
    r = estimate(pts, k, seed=seed)
    assert_cts(r, genus=0, loops=0)
    assert r.stats["handle_rounds"] >= 1 and r.stats["faces_against"] == 0
    monkeypatch.setattr(P, "HANDLE_ROUNDS", 0)
    r0 = estimate(pts, k, seed=seed, adapt_iterations=0)
    assert r0.stats["genus"] == 1 and r0.stats["handle_rounds"] == 0


def test_a_hole_off_the_data_border_is_refined_not_kept():
    """Found exploring: a double torus at K = 34 (seed 76403), two patches
    round a tube, left a dual hole of 11 patches that the probes rightly
    found off the data, but none of its patches holds a border point: the
    data goes on round it.  Its patches are refined instead (genus 1 with
    a boundary loop before)."""
    r = estimate(shapes.double_torus(), 34, seed=76403, adapt_iterations=0)
    assert_cts(r, genus=2, loops=0)
    assert r.stats["patches_refined"] > 0



@pytest.mark.parametrize("name, n, sample, k, seed, genus", [
    ("torus", 16000, 2, 6, 90500, 1),
    ("double_torus", 24000, 3, 7, 54959, 2),
])
def test_patches_too_coarse_for_any_model_are_split_until_one_exists(name, n, sample, k, seed, genus):
    """Random K from 6 on the synthetic shapes (747 draws): a torus at K =
    6-8 raised "no junctions found", a double torus at K = 6-12 crashed in
    the orientation of an empty fan mesh.  Every patch is split in two now,
    up to three times, until the patches give a polyhedral model."""
    r = estimate(getattr(shapes, name)(n, seed=sample), k, seed=seed)
    assert_cts(r, genus=genus, loops=0)
    assert r.stats["patches"] > 2 * k and r.stats["patches_refined"] >= k

@pytest.mark.parametrize("k", [50, 200, 800])
def test_open_cylinder(k):
    assert_cts(estimate(shapes.open_cylinder(), k), genus=0, loops=2)


@pytest.mark.parametrize("s, seed", [(1, 5634), (0, 69922)])
def test_a_coarse_open_cylinder_keeps_both_rims(s, seed):
    """``bench/random_topology.py --shapes``: 2 of 1,294 draws wrong, the open
    cylinder at K = 6, both rims capped by a junction of the three patches
    round each (they meet pairwise on the rim, all three nowhere)."""
    r = estimate(shapes.open_cylinder(8000, seed=s), 6, seed=seed)
    assert_cts(r, genus=0, loops=2)
    assert r.stats["patches"] == 6


def test_a_four_patch_junction_cut_open_is_taken(monkeypatch):
    """``bench/random_topology.py --shapes --seed 3``: 1 of 1,878 draws
    wrong, the open cylinder (sample 1) at K = 6, seed 71583, with one loop.
    At the second round's 12 patches, four of them (a cycle in the PAT with
    neither diagonal) meet at a point of the band, no three of them form a
    junction, so no face covered it and the band was cut from rim to rim
    into the rims' loops, where no hole fill sees it.  The dual now takes
    such a cut-open four-patch junction (:func:`polyhedron.quad_junctions`);
    without it the old wrong answer comes back."""
    from topoest_cl import polyhedron

    p = shapes.open_cylinder(8000, seed=1)
    r = estimate(p, 6, seed=71583)
    assert_cts(r, genus=0, loops=2)
    monkeypatch.setattr(polyhedron, "QUADS", False)
    assert estimate(p, 6, seed=71583).stats["boundary_loops"] == 1


@pytest.mark.parametrize("k", [50, 200, 800])
def test_disk(k):
    assert_cts(estimate(shapes.disk(), k), genus=0, loops=1)


@pytest.mark.parametrize("s, k, seed", [(1, 14, 32284), (3, 15, 32284), (4, 14, 5874), (0, 14, 59906)])
def test_a_coarse_disk_keeps_its_rim_open(s, k, seed):
    """Random K and seeds on the tests' shapes: disks at K = 14-15 came out
    closed over at 10 of 30 seeds, the rim's hole (4 patches across) filled
    across the disk, where the fill's gap probes lie on the data.  The
    reference keeps the rim open, a hole at least WIDE_OPENING patches of K
    across: the mesh does too, with its own patches (holes of the dual as
    wide are kept open where their patches hold the data's border)."""
    r = estimate(shapes.disk(8000, seed=s), k, seed=seed)
    assert_cts(r, genus=0, loops=1)
    assert r.stats["patches"] == k and r.stats["shape_rounds"] == 0


def test_wide_openings_go_by_a_hole_s_area():
    """A hole's width is the diameter of a disc of its area (a long slit is
    narrow); an opening of the reference at least WIDE_OPENING patches of K
    across counts."""
    from topoest_cl.pipeline import WIDE_OPENING, _wide_openings
    from topoest_cl.polyhedron import _loop_width

    t = np.linspace(0.0, 2.0 * np.pi, 256, endpoint=False)
    assert abs(_loop_width(np.c_[np.cos(t), np.sin(t), np.zeros_like(t)] + [5.0, -3.0, 2.0]) - 2.0) < 1e-3
    assert abs(_loop_width(np.array([[0.0, 0, 0], [10, 0, 0], [10, 0.1, 0], [0, 0.1, 0]])) - 2.0 * np.sqrt(1.0 / np.pi)) < 1e-9
    # a 20 x 20 grid of unit squares with a 6 x 6 hole: widths 22.6 and 6.8
    n = 21
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x = np.stack([i.ravel(), j.ravel(), np.zeros(n * n)], axis=1).astype(np.float64)
    ci, cj = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    keep = ~((ci >= 7) & (ci < 13) & (cj >= 7) & (cj < 13))
    v0 = (ci * n + cj)[keep]
    f = np.concatenate([np.stack([v0, v0 + n, v0 + n + 1], 1), np.stack([v0, v0 + n + 1, v0 + 1], 1)])
    # a patch is sqrt(364 / k) across
    assert WIDE_OPENING == 1.5
    assert _wide_openings(x, f, 100)[0] == 2  # 1.9 across: both wide
    assert _wide_openings(x, f, 12)[0] == 1  # 5.5 across: the hole (6.8) is under 8.3
    assert _wide_openings(x, f, 1)[0] == 0  # 19.1 across: the outer border too (22.6 < 28.6)
    count, wide = _wide_openings(x, f, 100)
    assert abs(wide - 1.5 * np.sqrt(364 / 100)) < 1e-9
    # a mesh with fewer loops than the reference's wide openings differs
    from types import SimpleNamespace

    from topoest_cl.pipeline import _shape_differs

    mesh = lambda loops: SimpleNamespace(stats={"genus": 0, "boundary_loops": loops})  # noqa: E731
    assert _shape_differs(mesh(1), (0, False, 2)) and not _shape_differs(mesh(2), (0, False, 2)) and not _shape_differs(mesh(0), (0, False, 0))


@pytest.fixture(scope="module")
def plate():
    return shapes.thin_plate(200_000)


def test_thin_plate_rim_makes_no_spikes(plate):
    """Every vertex on the plate's box (within 3 % of its thickness), fan
    mesh and adapted, neither off it nor inside.  Quadrics fitted to the
    rim's points (a strip one unit wide, or a line of them) had
    coefficients of 100 on a radius of 0.7 and put a patch centre 25 units
    off the plate at K = 400; fits through both faces (patches wrapping the
    rim) put 182 fan vertices on the mid-plane, half the thickness inside."""
    for it in (0, 50):
        x = estimate(plate, 400, adapt_iterations=it).vertices
        off = np.maximum(np.abs(x[:, 2]) - 0.5, 0) + np.maximum(np.abs(x[:, :2]).max(axis=1) - 50, 0)
        inside = np.maximum(np.minimum(0.5 - np.abs(x[:, 2]), 50 - np.abs(x[:, :2]).max(axis=1)), 0)
        assert off.max() < 0.03 and inside.max() < 0.03, it


@pytest.mark.parametrize("k, seed", [(100, 0), (200, 0), (400, 2), (800, 0), (1500, 1)])
def test_thin_plate_faces_follow_the_box(plate, k, seed):
    """No face against the box's exact normals after adaptation.  Where
    patches wrap the rim, their centroids and junctions lie inside the
    plate, as near to one side as to the other: some were projected onto
    the side the mesh is not on there, and the faces round them turned over
    (K = 100 to 1,500, seeds 0-2: 3 faces at K = 400, seed 2, before the
    adaptation put such nodes back on their side, :func:`adapt._side_repair`;
    28 before the fold rounds, 74 before that; 0 now in all 24 runs)."""
    from test_adapt import faces_against

    d = np.stack([0.5 - plate[:, 2], plate[:, 2] + 0.5, plate[:, 0] + 50, 50 - plate[:, 0], plate[:, 1] + 50, 50 - plate[:, 1]], 1)
    dirs = np.array([[0, 0, 1], [0, 0, -1], [-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0]], float)
    r = estimate(plate, k, seed=seed)
    assert faces_against(r, plate, dirs[np.argmin(d, axis=1)]) == 0
    if (k, seed) == (400, 2):
        assert r.stats["adapt_side_nodes"] > 0


@pytest.mark.parametrize("k, seed", [(531, 17680), (578, 61280)])
def test_sparser_thin_plate_keeps_its_genus(k, seed):
    """The plate at 160,000 points (median spacing 0.57, under twice its
    thickness): PCA normals whose neighbours reached the other side tilted,
    and edges across the plate made a handle (genus 4 and 1 at these K and
    seeds, 3 of 12 random ones); with those points' normals taken from
    their 8 nearest (surface.local_normals), 12 of 12 closed, genus 0."""
    r = estimate(shapes.thin_plate(160_000), k, seed=seed, adapt_iterations=0)
    assert_cts(r, genus=0, loops=0)


@pytest.mark.parametrize("k", [100, 800])
def test_thin_plate_is_split_by_subclustering(plate, k):
    # patch radius (about 100 / sqrt(k / 2)) far above the thickness 1
    r = estimate(plate, k)
    assert_cts(r, genus=0, loops=0)
    assert r.stats["subclusters_split"] >= k // 4


@pytest.mark.parametrize(
    "name,k,genus,loops",
    [
        ("rocker-arm.obj", 50, 1, 0),
        ("rocker-arm.obj", 200, 1, 0),
        ("fandisk.obj", 50, 0, 0),
        ("fandisk.obj", 200, 0, 0),
        ("fandisk.obj", 400, 0, 0),
    ],
)
@pytest.mark.parametrize("as_mesh", [False, True], ids=["points", "mesh"])
def test_closed_reference_models(name, k, genus, loops, as_mesh):
    v, f = io.read_mesh(data_file(name))
    assert_cts(estimate((v, f) if as_mesh else v, k), genus=genus, loops=loops)


@pytest.mark.parametrize("k", [800, 1500, 3000])
def test_rocker_arm_mesh_input_high_resolution(k):
    v, f = io.read_mesh(data_file("rocker-arm.obj"))
    if len(v) < 10 * k:
        pytest.skip("fewer than 10 points per patch")
    assert_cts(estimate((v, f), k), genus=1, loops=0)


@pytest.mark.parametrize("k", [50, 200, 800])
def test_bunny_points_genus_0(bunny_points, k):
    r = estimate(bunny_points, k)
    assert_cts(r, genus=0)


def test_bunny_mesh_genus_0():
    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    r = estimate((v, f), 800)
    assert_cts(r, genus=0)
    assert r.stats["outliers_dropped"] == 1113  # the vertices no face uses


def assert_each_component_open(f: np.ndarray) -> None:
    """Every connected piece of the mesh ``f`` has a border."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from topoest_cl.topology import edges_of

    e, c, _ = edges_of(f)
    n = int(f.max()) + 1
    _, comp = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    used = np.unique(f)
    on_border = np.zeros(n, bool)
    on_border[e[c == 1].reshape(-1)] = True
    closed = set(comp[used].tolist()) - set(comp[on_border].tolist())
    assert not closed, f"{len(closed)} closed component(s) in one range view"


def _mesh_holes(v: np.ndarray, f: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """Centre and width (the diameter of the largest circle inside, in the
    hole's plane) of each border loop of a mesh."""
    from topoest_cl.polyhedron import boundary_loops

    out = []
    for loop in boundary_loops(f):
        P = v[loop]
        mu = P.mean(axis=0)
        uv = (P - mu) @ np.linalg.svd(P - mu)[2][:2].T
        a, b = uv, np.roll(uv, -1, axis=0)
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        g = np.stack(np.meshgrid(*(np.linspace(lo[i], hi[i], 120) for i in range(2))), -1).reshape(-1, 2)
        # even-odd rule: a ray to +x crosses the polygon an odd number of times
        cross = ((a[:, 1] > g[:, None, 1]) != (b[:, 1] > g[:, None, 1])) & (
            g[:, None, 0] < a[:, 0] + (g[:, None, 1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / np.where(b[:, 1] != a[:, 1], b[:, 1] - a[:, 1], 1.0)
        )
        inside = g[cross.sum(axis=1) % 2 == 1]
        ab = b - a
        t = np.clip(((inside[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
        d = np.linalg.norm(inside[:, None] - (a + t[..., None] * ab), axis=2).min(axis=1)
        out.append((mu, 2.0 * float(d.max()) if d.size else 0.0))
    return out


@pytest.mark.parametrize("k, seed", [(k, s) for k in (400, 800, 1500) for s in range(5)])
def test_bunny_points_keep_the_holes_wider_than_a_patch(k, seed):
    """The bunny's five base holes (from its mesh) are 0.64, 0.73, 0.77, 1.62
    and 1.86 patch diameters wide at K = 800 (x 0.71 at K = 400, x 1.37 at
    K = 1500).  From the points, each hole over 1.1 patches wide gives a
    border loop that passes within a patch of its rim (at K = 800 and 1500
    one centred on it), and no input point is farther from the fan mesh
    than 0.9 patches (K = 400) or 0.6 (K = 800).  Before the fills were
    probed on a grid (not at their centroids alone) and an opening's
    on-data part was filled, K = 800 kept both wide holes at 3 of 5 seeds,
    K = 400 none, and K = 400 and 800 left strips of data between holes
    unmeshed (up to 1.17 patches from the mesh).  Still closed: K = 1500's
    1.05-wide slot (its probes reach 0.43 mean edges, the bound is 0.45)."""
    from topoest_cl.metrics import point_to_mesh
    from topoest_cl.polyhedron import boundary_loops

    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    patch = 2.0 * np.sqrt(area / k / np.pi)
    holes = _mesh_holes(v, f)
    assert len(holes) == 5
    r = estimate(v, k, seed=seed, adapt_iterations=0)
    loops = [r.vertices[lp] for lp in boundary_loops(r.faces)]
    wide = [(mu, w) for mu, w in holes if w > 1.1 * patch]
    assert len(wide) == 2
    for mu, w in wide:
        assert any(np.linalg.norm(lp - mu, axis=1).min() < 0.5 * w + patch for lp in loops)
        if k >= 800:
            assert min(np.linalg.norm(lp.mean(axis=0) - mu) for lp in loops) < max(patch, w)
    if k <= 800:
        assert np.abs(point_to_mesh(v, r.vertices, r.faces)).max() < (0.9 if k == 400 else 0.6) * patch
    if k >= 800:
        assert len(loops) == 2


def test_refinement_keeps_the_input_meshs_genus():
    """Bunny mesh, K = 101: the third refinement round (ears narrower than
    a patch) made a handle where the first rounds had the bunny's genus 0;
    on an input mesh, whose genus is known, that round is not kept."""
    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    r = estimate((v, f), 101, adapt_iterations=0)
    assert_cts(r, genus=0)
    assert r.stats["patches_refined"] > 0


def test_no_region_is_left_out_where_a_round_of_the_right_shape_has_it():
    """Bunny mesh, K = 101: the refinement round of the bunny's genus kept
    12 patches round the ears without a junction (their regions missing:
    9.0 % of the diagonal off, 2,102 vertices over 2 %), the one after with
    none made a handle.  The shape rounds now also run where patches are
    left without a junction, until a round of the right shape has none:
    measured 6.1 % and 1,559 vertices (the ears at 990 faces)."""
    from topoest_cl.metrics import point_to_mesh

    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    r = estimate((v, f), 101)
    assert_cts(r, genus=0)
    assert r.stats["coarse_patches_left"] == 0 and r.stats["shape_rounds"] >= 1
    d = np.abs(point_to_mesh(v, r.vertices, r.faces)) / np.linalg.norm(np.ptp(v, axis=0))
    assert d.max() < 0.07 and (d > 0.02).sum() < 1800


def test_a_range_view_at_low_k_keeps_its_regions():
    """bun000 at K = 89, seed 17645 (found exploring): each refinement round
    left more patches without a junction (13, 18, 32, 59: rows of patches
    along strips of the view, each meeting two others), and the last was
    kept: 12.4 % of the points over 2 % of the diagonal from the mesh, 23.5
    % the farthest.  The shape round that followed split the farthest
    patches, and none was left: measured 4.4 % and 12.0 %, at 959 faces
    instead of 444.  Now the dual bridges the flaps it cut off to the rest
    and the cover round refines round what it still drops: 4.7 % and 8.0 %,
    at 512 faces."""
    from topoest_cl.metrics import point_to_mesh

    p = io.read_points(data_file("bun000.ply"))
    r = estimate(p, 89, seed=17645)
    t = assert_cts(r, genus=0, components=None)
    assert t.boundary_loops >= 1
    assert r.stats["coarse_patches_left"] == 0 and r.stats["shape_rounds"] + r.stats["cover_rounds"] >= 1
    d = np.abs(point_to_mesh(p, r.vertices, r.faces)) / np.linalg.norm(np.ptp(p, axis=0))
    assert (d > 0.02).mean() < 0.06 and d.max() < 0.1


def test_patches_too_small_to_split_are_laid_out_anew_in_the_topology_rounds():
    """bun000 at K = 1,028, seed 39535 (found exploring: 5 of 400 random K
    and seeds at K = 1,000-2,700 like it): the repairs cut the view's head
    off the dual, and two rounds of splitting left ever more patches without
    a junction (155, 262, 301; too small to split again): 8.3 % of the
    points over 2 % of the diagonal from the mesh, 23 % the farthest.  The
    round that cannot split lays them out anew
    (:func:`~topoest_cl.partition.reseed`): 0.4 % and 7.2 %, 3 components
    as the data has."""
    from topoest_cl.metrics import point_to_mesh

    p = io.read_points(data_file("bun000.ply"))
    r = estimate(p, 1028, seed=39535)
    t = assert_cts(r, genus=0, components=3)
    assert t.boundary_loops >= 3 and r.stats["faces_against"] == 0
    d = np.abs(point_to_mesh(p, r.vertices, r.faces)) / np.linalg.norm(np.ptp(p, axis=0))
    assert (d > 0.02).mean() < 0.01 and d.max() < 0.1
    assert r.stats["coarse_patches_left"] < 30


@pytest.mark.parametrize("k, far", [(100, 0.07), (400, 0.03)])
def test_a_small_separate_piece_of_the_data_is_meshed(k, far):
    """bun000 holds a separate piece of 388 points (2 % of a patch at K =
    100).  Its patches got no junction and, being on the data's border,
    were taken for a ragged edge and not refined: 388 points unmeshed at K
    = 100 and 400, 12.4 % of the diagonal from the mesh.  Now a piece with
    no meshed patch is refined: measured 6.3 % and 2.3 % of the diagonal."""
    from topoest_cl.metrics import point_to_mesh
    from topoest_cl.surface import PointSurface

    p = io.read_points(data_file("bun000.ply"))
    from topoest_cl.normals import point_normals

    _, comp = PointSurface(p, point_normals(p)).components()
    piece = comp == np.argmin(np.bincount(comp))
    assert piece.sum() == 388
    r = estimate(p, k)
    assert r.stats["unmeshed_points"] == 0 and r.stats["components"] == 3
    d = np.abs(point_to_mesh(p, r.vertices, r.faces)) / np.linalg.norm(np.ptp(p, axis=0))
    assert d[piece].max() < far


@pytest.mark.parametrize("k", [50, 200])
def test_single_range_view_stays_open(k):
    r = estimate(data_file("bun000.ply"), k)
    t = assert_cts(r, components=None)
    assert t.boundary_loops >= 1
    # every component is a genus-0 surface: chi = sum(2 - b_i) = 2 C - b
    assert t.euler == 2 * t.components - t.boundary_loops


def test_vertices_lie_on_the_sampled_surface():
    v, f = io.read_mesh(data_file("fandisk.obj"))
    import open3d as o3d

    r = estimate((v, f), 200)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(r.vertices.astype(np.float32))).numpy()
    diag = np.linalg.norm(np.ptp(v, axis=0))
    assert d.max() <= 1e-3 * diag


def test_point_cloud_vertices_near_the_bunny_surface(bunny_points):
    import open3d as o3d

    v, f = io.read_mesh(data_file("stanford-bunny.obj"))
    r = estimate(bunny_points, 800)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(r.vertices.astype(np.float32))).numpy()
    diag = np.linalg.norm(np.ptp(v, axis=0))
    assert np.median(d) <= 1e-3 * diag


def test_deterministic_under_seed(bunny_points):
    a = estimate(bunny_points, 200, seed=5)
    b = estimate(bunny_points, 200, seed=5)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_outliers_are_dropped_and_counted():
    p = shapes.sphere(12000)
    rng = np.random.default_rng(0)
    stray = rng.normal(size=(5, 3)) * 0.1 + [4.0, 0.0, 0.0]  # a few points far off the object
    r = estimate(np.r_[p, stray, [[0.0, -6.0, 0.0]]], 200)
    assert_cts(r, genus=0, loops=0)
    assert r.stats["outliers_dropped"] >= 6
    assert (r.labels[-6:] == -1).all()
    assert np.linalg.norm(r.vertices, axis=1).max() < 1.05


def test_two_objects_are_meshed_each():
    p = np.r_[shapes.sphere(10000), shapes.sphere(10000, seed=1) + [3.0, 0, 0]]
    t = assert_cts(estimate(p, 200), components=2)
    assert t.genus == 0 and t.boundary_loops == 0


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(k=st.integers(6, 600), seed=st.integers(0, 2**16))
def test_property_sphere_and_cylinder(k, seed):
    # from k = 6: the cylinder at K = 6-40, samples 0-4, seeds 0-2, 525 runs,
    # keeps both rims (a rim's cap is no junction: polyhedron._false_junctions)
    assert_cts(estimate(shapes.sphere(8000, seed=seed % 7), k, seed=seed), genus=0, loops=0)
    assert_cts(estimate(shapes.open_cylinder(8000, seed=seed % 5), k, seed=seed), genus=0, loops=2)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(k=st.integers(40, 800), seed=st.integers(0, 2**16))
def test_property_torus_and_disk(k, seed):
    assert_cts(estimate(shapes.torus(16000, seed=seed % 3), k, seed=seed), genus=1, loops=0)
    assert_cts(estimate(shapes.disk(8000, seed=seed % 3), min(k, 600), seed=seed), genus=0, loops=1)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(k=st.integers(40, 1000), seed=st.integers(0, 2**16))
def test_property_double_torus_and_thin_plate(k, seed, plate):
    """Genus 2, and the closed 100 x 100 x 1 plate of 200,000 points, where
    a patch (radius 2.5 at K = 1,000) is always wider than the plate is
    thick.  (Sampled sparser the plate fails: see the issue notes.)"""
    assert_cts(estimate(shapes.double_torus(), k, seed=seed, adapt_iterations=0), genus=2, loops=0)
    assert_cts(estimate(plate, k, seed=seed, adapt_iterations=0), genus=0, loops=0)


@pytest.mark.parametrize("k, seed", [(1130, 43326), (1129, 93664), (1173, 78139), (1237, 97745), (1281, 65332), (1161, 93913), (154, 54911)])
def test_sampling_gaps_of_a_sparse_torus_are_not_openings(k, seed):
    """A torus of 16,000 points at 12-14 points per patch: a probe of a
    fill came 1.13-1.26 median spacings from the data, and with the bound
    taken at each probe's nearest point (1.5 of its spacing) a dual hole
    was kept open (found exploring, 6 of 628 random draws; the first also
    before the grid probes).  Every case closed now; the bunny's real holes
    reach 2.67-3.91 median spacings.  The last case, at 104 points per
    patch: a 7-patch hole with 1 probe of 65 in a gap, too small for the
    partial fill that would have found its whole fill on the data."""
    assert_cts(estimate(shapes.torus(), k, seed=seed, adapt_iterations=0), genus=1, loops=0)


def test_a_local_twist_of_the_dual_costs_one_face():
    """Found by the property test above, exploring: the open cylinder at
    K = 530, seed 22995 (15 points per patch) had a dual with one twist by
    its rim (an orientation-reversing cycle of 14 faces).  Orienting it by
    growing fronts dropped two seams from rim to rim, which cut off half
    the cylinder (305 faces, one rim closed over); the least supported face
    of the short cycle is dropped instead."""
    r = estimate(shapes.open_cylinder(8000, seed=0), 530, seed=22995)
    assert_cts(r, genus=0, loops=2)
    assert r.stats["isolated_patches"] <= 5


def test_duplicate_points_are_merged():
    p = shapes.sphere(6000)
    r = estimate(np.r_[p, p[:2000]], 100)
    assert_cts(r, genus=0, loops=0)
    assert r.stats["duplicates_merged"] == 2000
    np.testing.assert_array_equal(r.labels[6000:], r.labels[:2000])


def test_subdivide_midpoints_keeps_the_surface():
    from topoest_cl.surface import subdivide_midpoints

    v, f = io.read_mesh(data_file("fandisk.obj"))
    v2, f2 = subdivide_midpoints(v, f)
    t, t2 = analyse(v, f), analyse(v2, f2)
    assert f2.shape == (4 * len(f), 3) and len(v2) == len(v) + t.E
    np.testing.assert_array_equal(v2[: len(v)], v)
    assert t2.is_cts and (t2.genus, t2.boundary_loops, t2.euler) == (t.genus, t.boundary_loops, t.euler)
    area = lambda x, g: np.linalg.norm(np.cross(x[g[:, 1]] - x[g[:, 0]], x[g[:, 2]] - x[g[:, 0]]), axis=1)  # noqa: E731
    np.testing.assert_allclose(area(v2, f2).sum(), area(v, f).sum(), rtol=1e-12)
    # the same winding: each new face's normal is its parent's
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n2 = np.cross(v2[f2[:, 1]] - v2[f2[:, 0]], v2[f2[:, 2]] - v2[f2[:, 0]])
    assert ((n2.reshape(4, len(f), 3) * n[None]).sum(axis=2) > 0).all()


def test_a_coarse_input_mesh_is_subdivided_for_a_large_k():
    """The rocker arm mesh has 10,044 vertices; T = 9,000 needs K = 1,513,
    6.6 vertices per patch: the mesh is subdivided once (its surface
    unchanged) instead of refused.  Its points alone are still refused."""
    import open3d as o3d

    v, f = io.read_mesh(data_file("rocker-arm.obj"))
    r = estimate((v, f), 1513)
    assert_cts(r, genus=1, loops=0)
    assert r.stats["input_subdivisions"] == 1 and r.stats["duplicates_merged"] == 0
    assert r.labels.shape == (len(v),) and (r.labels >= 0).all()
    assert 8500 < r.stats["T"] < 9500
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(r.vertices.astype(np.float32))).numpy()
    assert d.max() <= 1e-4 * np.linalg.norm(np.ptp(v, axis=0))
    with pytest.raises(ValueError, match="fewer than 8 points"):
        estimate(v, 1513)
    # a tetrahedron cannot hold 100 patches even after 3 subdivisions (130 vertices)
    tet = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]), np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    with pytest.raises(ValueError, match="4 vertices, 130 after 3 subdivisions"):
        estimate(tet, 100)


@pytest.mark.parametrize(
    "data,k,match",
    [
        (shapes.sphere(400), 100, "fewer than 8 points"),
        (shapes.sphere(400), 3, "at least 4 patches"),
        (np.c_[np.linspace(0, 1, 500), np.zeros(500), np.zeros(500)], 10, "on one line"),
        (np.zeros((500, 3)), 10, "distinct points"),
        (np.repeat(shapes.sphere(40), 25, axis=0), 50, "distinct points"),
    ],
)
def test_bad_input(data, k, match):
    with pytest.raises(ValueError, match=match):
        estimate(data, k)


def test_inputs_by_path_and_open3d(tmp_path):
    import open3d as o3d

    v, f = io.read_mesh(data_file("fandisk.obj"))
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f.astype(np.int32)))
    a = estimate(m, 100)
    b = estimate(data_file("fandisk.obj"), 100)
    assert a.stats["T"] == b.stats["T"]
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(v))
    assert_cts(estimate(pc, 100), genus=0, loops=0)
    with pytest.raises(ValueError, match="no such file"):
        estimate(tmp_path / "missing.ply", 100)
    bad = tmp_path / "bad.xyz"
    bad.write_text("1 2\nfoo\n")
    with pytest.raises(ValueError, match="bad.xyz"):
        estimate(bad, 10)


_MATRIX = [
    (name, mode, k)
    for name, n in [("stanford-bunny.obj", 35947), ("rocker-arm.obj", 10044), ("fandisk.obj", 6475)]
    for mode in ("points", "mesh")
    for k in (50, 100, 200, 400, 800, 1500, 3000)
    if n >= 10 * k
] + [("bun000.ply", "points", k) for k in (50, 100, 200, 400, 800, 1500, 3000) if 40256 >= 10 * k]
_EXPECT = {"stanford-bunny.obj": (0, None), "rocker-arm.obj": (1, 0), "fandisk.obj": (0, 0)}
_KNOWN_BAD: set[tuple[str, str, int]] = set()


@pytest.mark.parametrize(
    "name,mode,k",
    [pytest.param(*c, marks=pytest.mark.xfail(strict=True, reason="known: one hole left")) if c in _KNOWN_BAD else c for c in _MATRIX],
)
def test_every_data_file_at_every_resolution(name, mode, k):
    path = data_file(name)
    if name == "bun000.ply":
        r = estimate(path, k)
        t = assert_cts(r, components=None)
        assert t.boundary_loops >= 1 and t.euler == 2 * t.components - t.boundary_loops  # all genus 0
        # one view of the bunny: every piece of it is open (the ear strip
        # behind the head used to be closed into a flat pillow, folded
        # onto itself; at K = 100, four patches, into a flat tetrahedron)
        assert_each_component_open(r.faces)
        # and no pillow rim: neighbouring faces more than 120 degrees
        # apart (measured at seed 0: 0 pairs; 4-114 with the pillows)
        from topoest_cl.topology import face_adjacency

        x, f = r.vertices, r.faces
        nrm = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        _, _, fa, fb, _ = face_adjacency(f)
        assert ((nrm[fa] * nrm[fb]).sum(axis=1) < -0.5).sum() == 0
        return
    v, f = io.read_mesh(path)
    genus, loops = _EXPECT[name]
    assert_cts(estimate((v, f) if mode == "mesh" else v, k), genus=genus, loops=loops)


@pytest.mark.parametrize("name, genus", [("rocker-arm.obj", 1), ("fandisk.obj", 0)])
def test_closed_point_clouds_stay_closed_at_every_seed(name, genus):
    """The hole rules on closed data, K = 200 to 1000 (fandisk to 800),
    seeds 0-4: no border loop, the right genus (measured: all 40 closed;
    the rocker arm at K = 800, seed 3 had a false loop before the fills
    were probed on a grid; bounds of 0.38 mean edges, or 0.3 for holes on
    the data's border, opened false loops at up to 13 of the 20 rocker
    runs)."""
    v = io.read_points(data_file(name))
    for k in (200, 400, 800, 1000 if genus else 100):
        for seed in range(5):
            r = estimate(v, k, seed=seed, adapt_iterations=0)
            assert (r.stats["genus"], r.stats["boundary_loops"]) == (genus, 0), (k, seed)


def test_a_hole_of_the_dual_off_the_data_border_is_refined():
    """Fandisk points, K = 571, seed 74034 (found by random K and seeds): a
    hole of 5 patches in the dual, none with a point on a border of the
    data, was neither filled nor judged an opening, and the mesh came out
    of genus 1 with a border.  Every border loop of the dual is now judged
    by the data's border, and its patches refined."""
    v = io.read_points(data_file("fandisk.obj"))
    r = estimate(v, 571, seed=74034, adapt_iterations=0)
    assert_cts(r, genus=0, loops=0)
    assert r.stats["patches_refined"] > 0


@pytest.mark.parametrize("k, seed", [(800, 1), (800, 2), (1000, 0)])
def test_rocker_arm_points_closed_at_ten_points_per_patch(k, seed):
    """At K = 800 (12 points per patch, anisotropic sampling, sharp rims) the
    repairs of the dual used to leave holes of 8-125 edges, judged openings
    of the data; they are filled now (their fill lies on the loop's own
    points) and proposals removed by the repairs are put back.  At K = 1000,
    seed 0 (Table II's row) the top over the ring was hinged onto the rest by
    one folded face, inside out, with a 123-edge slit around it; the hinge
    was cut and the cap joined again by a strip; now the twist that the
    hinge closed is found as a short cycle and one face of it dropped, so
    neither is needed."""
    from topoest_cl.metrics import point_to_mesh

    v, _ = io.read_mesh(data_file("rocker-arm.obj"))
    r = estimate(v, k, seed=seed, adapt_iterations=0)
    assert_cts(r, genus=1, loops=0)
    d = np.abs(point_to_mesh(v, r.vertices, r.faces)) / np.linalg.norm(np.ptp(v, axis=0))
    assert d.max() < 0.02  # 4.1 % with the slit open; 0.8-1.1 % measured
    assert r.stats["isolated_patches"] == 0


@pytest.mark.parametrize("mode, k, seed, lone", [
    ("points", 50, 4, True), ("points", 50, 5, False), ("points", 60, 0, False), ("points", 60, 6, True), ("points", 70, 3, False),
    ("mesh", 50, 9, False), ("mesh", 60, 3, False), ("mesh", 60, 6, False), ("mesh", 60, 7, False),
])
def test_rocker_arm_keeps_its_handle_at_coarse_resolutions(mode, k, seed, lone, monkeypatch):
    """At K = 50-70 a patch of the rocker arm is wider than the bridge over its
    hole: at these seeds the dual lost the handle (genus 0) or opened a
    border (the 60/6 cases), although every local check passed.  The mesh
    is now held to the shape of a reference (the input mesh's own; for
    points the dual of the partition with every patch split twice), and
    the patches farthest from their points are split until it is met.
    (``lone``: the first mesh's hole is refined away now, its patches
    holding lone border points; with those counting, as when the case was
    found, the shape rounds meet the reference.)"""
    import topoest_cl.pipeline as P

    v, f = io.read_mesh(data_file("rocker-arm.obj"))
    r = estimate((v, f) if mode == "mesh" else v, k, seed=seed, adapt_iterations=0)
    assert_cts(r, genus=1, loops=0)
    if lone:
        assert r.stats["shape_rounds"] == 0 and r.stats["patches_refined"] > 0
        monkeypatch.setattr(P, "FALSE_OPENING_POINTS", 1)
        r = estimate((v, f) if mode == "mesh" else v, k, seed=seed, adapt_iterations=0)
        assert_cts(r, genus=1, loops=0)
    assert r.stats["reference_genus"] == 1
    assert 1 <= r.stats["shape_rounds"] <= 3
    assert r.stats["patches_refined"] > 0 and r.timings["reference"] > 0


def test_a_mesh_of_the_reference_shape_is_left_as_it_is():
    """Where the mesh already has the reference's shape no round runs and
    the result is the plain pipeline's: the same seeds at K = 50 meshed the
    handle before the shape check."""
    import topoest_cl.pipeline as P
    from topoest_cl.partition import partition

    v = io.read_points(data_file("rocker-arm.obj"))
    r = estimate(v, 50, seed=3, adapt_iterations=0)
    assert (r.stats["reference_genus"], r.stats["shape_rounds"]) == (1, 0)
    assert_cts(r, genus=1, loops=0)
    # no reference where 2 K patches would be too small (10,044 points)
    prep = P._prepare(v, [300])
    part = partition(prep.surface.points, 300)
    assert P._reference_shape(prep, part, 300, device=None, seed=0)[0] is None
    r800 = estimate(v, 800, adapt_iterations=0)
    assert (r800.stats["reference_genus"], r800.stats["shape_rounds"]) == (-1, 0)


def test_the_reference_doubles_once_past_its_patch_cap(monkeypatch):
    """The reference's patches double twice, once where 4 K would be over
    :data:`REF_MAX_PATCHES` (or have too few points each), and once more
    to check it where it is under :data:`REF_CHECK_PATCHES`: counted by the
    splits it asks for, at a cap lowered to the rocker arm's scale."""
    import importlib

    import topoest_cl.pipeline as P

    part_mod = importlib.import_module("topoest_cl.partition")
    v = io.read_points(data_file("rocker-arm.obj"))
    prep = P._prepare(v, [50])
    part = part_mod.partition(prep.surface.points, 50)
    sizes = []
    real = part_mod.refine

    def counting(points, p, patches, **kw):
        sizes.append(p.k)
        return real(points, p, patches, **kw)

    monkeypatch.setattr(part_mod, "refine", counting)
    # 200 patches are under REF_CHECK_PATCHES: checked once finer as well
    assert P._reference_shape(prep, part, 50, device=None, seed=0)[0] == (1, True, 0)
    assert sizes == [50, 100, 200]
    sizes.clear()
    monkeypatch.setattr(P, "REF_CHECK_PATCHES", 0)
    assert P._reference_shape(prep, part, 50, device=None, seed=0)[0] == (1, True, 0)
    assert sizes == [50, 100]
    sizes.clear()
    monkeypatch.setattr(P, "REF_MAX_PATCHES", 199)
    assert P._reference_shape(prep, part, 50, device=None, seed=0)[0] is not None
    assert sizes == [50]
    sizes.clear()
    monkeypatch.setattr(P, "REF_MAX_PATCHES", 200)
    P._reference_shape(prep, part, 50, device=None, seed=0)
    assert sizes == [50, 100]


def test_a_small_handle_of_the_reference_is_checked_finer(monkeypatch):
    """``bench/random_topology.py``: the rocker arm points at K = 38, seed
    54323, came out of genus 2, the reference's (154 patches, a handle two
    rings round); once finer (304 patches) the reference has genus 1.  With
    the check off (no handle counted as local, no reference coarse) the old
    result comes back."""
    import topoest_cl.pipeline as P

    v = io.read_points(data_file("rocker-arm.obj"))
    r = estimate(v, 38, seed=54323, adapt_iterations=0)
    assert_cts(r, genus=1, loops=0)
    assert r.stats["reference_genus"] == 1
    monkeypatch.setattr(P, "local_handles", lambda faces, nv, rings, centres=None: np.zeros(nv, bool))
    monkeypatch.setattr(P, "REF_CHECK_PATCHES", 0)
    old = estimate(v, 38, seed=54323, adapt_iterations=0)
    assert (old.stats["reference_genus"], old.stats["genus"]) == (2, 2)


@pytest.mark.parametrize("k, seed", [(8, 82560), (11, 86453)])
def test_a_border_of_a_coarse_reference_is_checked_finer(k, seed, monkeypatch):
    """``bench/random_topology.py``: the rocker arm points at K = 8 and 11
    kept a hole of 25 patches that their reference had too (128 and 176
    patches, 15 of the hole's with 2-6 border points each); once finer
    (256) the reference is closed, and so is the mesh.  With the check off
    (REF_CHECK_PATCHES = 0) the hole comes back."""
    import topoest_cl.pipeline as P

    v = io.read_points(data_file("rocker-arm.obj"))
    r = estimate(v, k, seed=seed, adapt_iterations=0)
    assert_cts(r, genus=1, loops=0)
    monkeypatch.setattr(P, "REF_CHECK_PATCHES", 0)
    old = estimate(v, k, seed=seed, adapt_iterations=0)
    assert (old.stats["genus"], old.stats["boundary_loops"]) == (1, 1)


def test_a_coarse_border_of_a_cut_handle_is_checked_finer(monkeypatch):
    """``bench/random_topology.py --seed 7``: the rocker arm points at K =
    21, seed 42922, came out with genus 0 and a loop, as their reference did
    (137 patches: the handle's bridge cut).  Once finer (264) the reference
    has genus 1 and no loop: where a coarse border asks, fewer loops win at
    any genus, and the mesh keeps the handle.  Without the border check the
    old answer comes back."""
    import topoest_cl.pipeline as P

    v = io.read_points(data_file("rocker-arm.obj"))
    r = estimate(v, 21, seed=42922, adapt_iterations=0)
    assert_cts(r, genus=1, loops=0)
    assert r.stats["reference_genus"] == 1
    monkeypatch.setattr(P, "REF_CHECK_PATCHES", 0)
    old = estimate(v, 21, seed=42922, adapt_iterations=0)
    assert (old.stats["genus"], old.stats["boundary_loops"]) == (0, 1)


def test_a_coarse_reference_that_lost_a_handle_is_checked_finer(monkeypatch):
    """``bench/random_topology.py --seed 8``: the rocker arm points at K =
    19, seed 59727, came out closed with genus 0, as their reference did
    (147 patches, the handle lost).  A reference under REF_CHECK_PATCHES is
    checked once finer, and a higher genus there is taken where none of its
    handles lies within REF_HANDLE_RINGS of a patch centre (294 patches:
    genus 1); without the check the old answer comes back."""
    import topoest_cl.pipeline as P

    v = io.read_points(data_file("rocker-arm.obj"))
    r = estimate(v, 19, seed=59727, adapt_iterations=0)
    assert_cts(r, genus=1, loops=0)
    assert r.stats["reference_genus"] == 1
    monkeypatch.setattr(P, "REF_CHECK_PATCHES", 0)
    assert estimate(v, 19, seed=59727, adapt_iterations=0).stats["genus"] == 0


def test_a_small_handle_is_checked_finer_at_fewer_points_a_patch(monkeypatch):
    """``bench/random_topology.py --seed 7``: the fandisk points at K = 79,
    seed 27835, came out with genus 1: their reference (158 patches of 41
    points) had a handle 2 rings round, and a finer check needed 25 points
    a patch (REF_POINTS_PER_PATCH), so 10 shape rounds made the mesh's too.
    The check runs from REF_CHECK_POINTS (16) a patch: at 316 patches of 20
    the reference has genus 0, and so has the mesh."""
    import topoest_cl.pipeline as P

    v = io.read_points(data_file("fandisk.obj"))
    r = estimate(v, 79, seed=27835, adapt_iterations=0)
    assert_cts(r, genus=0, loops=0)
    assert (r.stats["reference_genus"], r.stats["shape_rounds"]) == (0, 0)
    monkeypatch.setattr(P, "REF_CHECK_POINTS", P.REF_POINTS_PER_PATCH)
    old = estimate(v, 79, seed=27835, adapt_iterations=0)
    assert (old.stats["reference_genus"], old.stats["genus"]) == (1, 1)


def test_shape_rounds_give_up_on_an_unreachable_reference(monkeypatch):
    """A reference the refinement cannot meet (here a false genus 2 for the
    rocker arm) costs :data:`SHAPE_ROUNDS` rounds and leaves the first mesh."""
    import topoest_cl.pipeline as P

    v = io.read_points(data_file("rocker-arm.obj"))
    plain = estimate(v, 50, seed=3, adapt_iterations=0)
    monkeypatch.setattr(P, "_reference_shape", lambda *a, **kw: ((2, True, 0), 0.0))
    r = estimate(v, 50, seed=3, adapt_iterations=0)
    assert r.stats["shape_rounds"] == P.SHAPE_ROUNDS and r.stats["reference_genus"] == 2
    np.testing.assert_array_equal(r.faces, plain.faces)
    np.testing.assert_array_equal(r.vertices, plain.vertices)


def test_thin_parts_narrower_than_a_patch_are_refined_not_dropped():
    """At K = 200 the bunny's ears are narrower than a patch: the patches there
    got no junction and the ears were cut off (19 % of the diagonal from the
    mesh).  Local refinement splits them until the dual represents the ears."""
    from topoest_cl.metrics import point_to_mesh

    pts = io.read_points(io.sample_path())
    assert_cts(estimate(pts, 200, adapt_iterations=10), genus=0)
    r = estimate(pts, 200, adapt_iterations=0)  # the fan mesh: vertices exactly on the surface
    assert_cts(r, genus=0)
    assert r.stats["patches_refined"] > 0 and r.stats["coarse_patches_left"] == 0
    d = np.abs(point_to_mesh(pts, r.vertices, r.faces)) / np.linalg.norm(np.ptp(pts, axis=0))
    # before refinement 1,654 points were over 3 % away and the largest 19 %
    assert d.max() < 0.04 and (d > 0.03).mean() < 0.001
    # the tips of the ears (highest points) are on the mesh
    top = pts[:, 1] > np.quantile(pts[:, 1], 0.99)
    assert d[top].max() < 0.035  # chord error of a coarse mesh; they were 19 % away before
    # and adaptation keeps them: unfolding without a bound on the moves pulled
    # an ear into the body at K = 104 (16.8 % of the diagonal away; 7.7 % now)
    for kk in (100, 104):
        a = estimate(pts, kk)
        da = np.abs(point_to_mesh(pts, a.vertices, a.faces)) / np.linalg.norm(np.ptp(pts, axis=0))
        assert da.max() < 0.09, (kk, da.max())


def test_refine_splits_exactly_the_named_patches(bunny_points):
    from topoest_cl.partition import partition, refine

    p = partition(bunny_points, 100, seed=0)
    q = refine(bunny_points, p, np.array([3, 17, 42]), seed=0)
    assert q.k == 103
    assert np.bincount(q.labels, minlength=q.k).min() > 0
    assert q.inertia < p.inertia
    d = ((bunny_points[:, None, :] - q.centroids[None]) ** 2).sum(-1)
    assert (d[np.arange(len(d)), q.labels] <= d.min(1) * (1 + 1e-4) + 1e-12).all()
    assert refine(bunny_points, p, np.array([], np.int64)) is p


def test_refine_and_reseed_use_the_local_assignment_on_large_problems(bunny_points, monkeypatch):
    """Their Lloyd passes score each point against the centroids nearest its
    own only where a full pass would be large (the reference shape at 10^6
    points, K = 10,000: 20 -> 3 s); the partition is the same, up to
    points all but equally near two centroids (float32 sums in another
    order: 2 of 35,947 here)."""
    import sys

    from topoest_cl.partition import partition, refine, reseed

    pm = sys.modules["topoest_cl.partition"]
    p = partition(bunny_points, 200, seed=0)
    full_r = refine(bunny_points, p, np.arange(0, 200, 3), seed=1)
    full_s = reseed(bunny_points, p, np.arange(0, 200, 5), seed=1)
    calls = []
    real = pm.LocalAssigner.__call__
    monkeypatch.setattr(pm.LocalAssigner, "__call__", lambda self, c, lab: calls.append(len(c)) or real(self, c, lab))
    monkeypatch.setattr(pm, "LOCAL_MIN_PAIRS", 1e6)
    loc_r = refine(bunny_points, p, np.arange(0, 200, 3), seed=1)
    loc_s = reseed(bunny_points, p, np.arange(0, 200, 5), seed=1)
    assert len(calls) >= 4
    assert (loc_r.labels != full_r.labels).mean() < 1e-3
    assert (loc_s.labels != full_s.labels).mean() < 1e-3


def test_reseed_lays_the_named_patches_out_anew(bunny_points):
    from topoest_cl.partition import partition, reseed

    p = partition(bunny_points, 100, seed=0)
    named = np.array([3, 17, 42])
    q = reseed(bunny_points, p, named, seed=5)
    assert q.k == p.k and q is not p
    assert np.bincount(q.labels, minlength=q.k).min() > 0
    # every label is the nearest centroid, and the named patches moved
    d = ((bunny_points[:, None, :] - q.centroids[None]) ** 2).sum(-1)
    assert (d[np.arange(len(d)), q.labels] <= d.min(1) * (1 + 1e-4) + 1e-12).all()
    assert (q.labels != p.labels).any()
    assert np.linalg.norm(q.centroids[named] - p.centroids[named], axis=1).max() > 0
    # deterministic by seed, another seed another layout
    assert np.array_equal(reseed(bunny_points, p, named, seed=5).labels, q.labels)
    assert not np.array_equal(reseed(bunny_points, p, named, seed=6).labels, q.labels)
    assert reseed(bunny_points, p, np.array([], np.int64)) is p


def test_patches_too_small_to_split_are_laid_out_anew(monkeypatch):
    """bun000 at K = 2521 (16 points per patch; seed 77671, found exploring):
    33 faces against the data, round patches too small to split in two
    (:func:`refine` hands back the partition as it was).  The fold round
    lays them out anew (:func:`~topoest_cl.partition.reseed`) instead: a
    round at the same K, none left against."""
    import sys

    import topoest_cl.pipeline as P

    part_mod = sys.modules["topoest_cl.partition"]
    calls, reseeds = [], []
    real, real_reseed = P._mesh, part_mod.reseed
    monkeypatch.setattr(P, "_mesh", lambda *a, **kw: calls.append(a[1].k) or real(*a, **kw))
    monkeypatch.setattr(part_mod, "reseed", lambda *a, **kw: reseeds.append(len(a[2])) or real_reseed(*a, **kw))
    pts = io.read_points(data_file("bun000.ply"))
    r = estimate(pts, 2521, seed=77671)
    # (21 patches without a junction, too small to split, are laid out anew
    # first, then those round the faces against: every round at K = 2521)
    assert set(calls) == {2521} and len(calls) >= 3
    assert len(reseeds) >= 2 and r.stats["fold_rounds"] == 1
    assert r.stats["faces_against"] == 0
    t = assert_cts(r, genus=0, components=None)
    assert t.boundary_loops >= 1


def test_no_round_is_run_again_where_nothing_changes(monkeypatch):
    """Where not even :func:`~topoest_cl.partition.reseed` changes a label,
    the fold rounds stop: before, that same meshing and adaptation ran 5
    more times (bun000, K = 2521: 2.3 s for nothing)."""
    import sys

    import topoest_cl.pipeline as P

    calls = []
    real = P._mesh
    monkeypatch.setattr(P, "_mesh", lambda *a, **kw: calls.append((a[1].k, kw.get("flaps", False))) or real(*a, **kw))
    monkeypatch.setattr(sys.modules["topoest_cl.partition"], "reseed", lambda points, part, patches, **kw: part)
    pts = io.read_points(data_file("bun000.ply"))
    r = estimate(pts, 2521, seed=77671)
    # (and once with flaps kept: a region is left off the mesh here)
    assert calls == [(2521, False), (2521, True)] and r.stats["fold_rounds"] == 0 and r.stats["faces_against"] > 0
    t = assert_cts(r, genus=0, components=None)
    assert t.boundary_loops >= 1


@pytest.mark.parametrize("kind", ["scattered", "grid", "single"])
def test_unique_rows_is_a_lexicographic_unique(kind):
    """The distinct rows in lexicographic order and each row's distinct
    row, as numpy's unique over rows gives them, with ties on the first
    coordinate (a grid) and exact duplicates."""
    from topoest_cl.pipeline import _unique_rows

    rng = np.random.default_rng(7)
    if kind == "scattered":
        p = rng.normal(size=(2000, 3))
        p = np.concatenate([p, p[::9], p[::13]])
    elif kind == "grid":
        g = np.stack(np.meshgrid(np.arange(6.0), np.arange(5.0), np.arange(4.0)), -1).reshape(-1, 3)
        p = np.concatenate([g, g[::3]])
    else:
        p = np.array([[1.0, 2.0, 3.0]])
    p = p[rng.permutation(len(p))]
    rows, inverse = _unique_rows(p)
    want, want_inv = np.unique(p, axis=0, return_inverse=True)
    assert np.array_equal(rows, want) and np.array_equal(inverse, want_inv.reshape(-1))
    assert np.array_equal(rows[inverse], p)


@pytest.mark.parametrize("k, seed", [(400, 0), (1500, 0), (400, 3)])
def test_a_flap_joined_by_necks_narrower_than_a_patch_is_meshed(k, seed):
    """bun000 holds a flap at the view's silhouette (x = -0.093, y 0.12 to
    0.15: a sheet about 4 samples wide, joined to the rest only at its two
    ends, by necks narrower than a patch, a gap of about 1 cm between).  The
    dual's junctions on it formed a piece cut off from the rest, and it was
    dropped: the flap's points up to 7.1 % (K = 400) and 6.9 % (K = 1,500) of
    the diagonal from the mesh.  Now the piece is bridged to the rest at its
    necks and the patches round what is still dropped are refined: measured
    0.8 % and 2.4 %.  At K = 400, seed 3 (3 of 30 runs at K = 100-1,500,
    seeds 0-5, left a region) the piece was cut off again after its bridge
    and dropped, 76 points 5.2 % of the diagonal off (median; 7.2 % the
    most): a piece on the data's border that nothing joins to the rest now
    stands as a piece of its own (``stats["flaps"]``; 0.14 %, 1.9 %)."""
    from topoest_cl.metrics import point_to_mesh

    p = io.read_points(data_file("bun000.ply"))
    flap = (np.abs(p[:, 0] + 0.0925) < 0.006) & (p[:, 1] > 0.12) & (p[:, 1] < 0.15) & (np.abs(p[:, 2] - 0.022) < 0.01)
    assert 150 < flap.sum() < 250
    r = estimate(p, k, seed=seed)
    t = assert_cts(r, genus=0, components=None)
    assert t.euler == 2 * t.components - t.boundary_loops
    d = np.abs(point_to_mesh(p[flap], r.vertices, r.faces)) / np.linalg.norm(np.ptp(p, axis=0))
    assert d.max() < 0.03
    if seed == 3:
        assert r.stats["flaps"] >= 1


def test_open_flaps_are_pieces_on_the_data_border():
    """:func:`polyhedron._open_flaps` keeps a piece cut off from the dual
    where it has FLAP_MIN_FACES faces or more and half its patches hold two
    border points of the data or more; elsewhere (closed data: a piece a
    repair cut off) it goes."""
    from topoest_cl.polyhedron import FLAP_MIN_FACES, _open_flaps

    # a fan of 4 faces round patch 0 (patches 0-5), and a lone face (6, 7, 8)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5], [6, 7, 8]])
    drop = np.ones(len(faces), bool)
    labels = np.repeat(np.arange(9), 3)  # three points a patch
    on = np.zeros(27, bool)
    on[[3, 4, 6, 7, 9, 10, 12, 13, 18, 19, 21, 22]] = True  # two in patches 1-4, 6, 7
    got = _open_flaps(faces, drop, labels, lambda idx: on[idx], 9)
    assert FLAP_MIN_FACES == 4 and got.tolist() == [True] * 4 + [False]
    assert not _open_flaps(faces, drop, labels, lambda idx: np.zeros(len(idx), bool), 9).any()
    # one border point a patch is not enough
    one = on.copy()
    one[[4, 7, 10, 13]] = False
    assert not _open_flaps(faces, drop, labels, lambda idx: one[idx], 9)[:4].any()
    # only dropped faces are judged
    assert not _open_flaps(faces, np.zeros(len(faces), bool), labels, lambda idx: on[idx], 9).any()


def test_a_fold_round_of_the_reference_shape_beats_the_first_mesh(monkeypatch):
    """Random K and seeds on the data files (795 draws): the rocker arm
    points at K = 32, seed 15069, came out of genus 1 with a hole.  Its
    reference is closed; the shape rounds did not close the first mesh, and
    the second fold round's, closed and with no face against the data, was
    passed over for having another shape than the first.  A round of the
    reference's shape now beats every round not of it.  (Here without the
    reference's partition, which the shape rounds now mesh first, as an
    input mesh has none.)"""
    import topoest_cl.pipeline as P

    v = io.read_mesh(data_file("rocker-arm.obj"))[0]
    orig = P._reference_shape
    monkeypatch.setattr(P, "_reference_shape", lambda *a, keep=None, **kw: orig(*a, **kw))
    # (the first mesh's hole is refined away now, its patches holding lone
    # border points: with those counting, as when the case was found)
    assert_cts(estimate(v, 32, seed=15069), genus=1, loops=0)
    monkeypatch.setattr(P, "FALSE_OPENING_POINTS", 1)
    r = estimate(v, 32, seed=15069)
    assert_cts(r, genus=1, loops=0)
    assert r.stats["reference_genus"] == 1 and r.stats["fold_rounds"] >= 1 and r.stats["faces_against"] == 0


def test_a_lone_border_point_per_patch_does_not_keep_a_hole_open():
    """bench/random_topology.py: the rocker arm points at K = 228, seed
    62526, came out with a hole of 3 patches, 2 of which held one point the
    border test took for the data's border (of 53 each; the test finds 1.2 %
    of the rocker arm's points so).  A patch counts as on the border with
    two such points (:data:`~topoest_cl.pipeline.FALSE_OPENING_POINTS`):
    the hole is false and its patches are refined."""
    r = estimate(io.read_mesh(data_file("rocker-arm.obj"))[0], 228, seed=62526)
    assert_cts(r, genus=1, loops=0)


@pytest.mark.parametrize("mode, k, seed, lone", [("points", 19, 5719, True), ("points", 9, 93270, False), ("points", 8, 71785, False), ("mesh", 8, 56347, False)])
def test_the_reference_partition_is_meshed_where_no_shape_round_reaches_its_shape(mode, k, seed, lone, monkeypatch):
    """Random K from 8 up (164 draws): the rocker arm points at K = 9 and
    19 came out of genus 0 with a hole, or genus 1 with one, after every
    shape round (up to 1.7 K patches).  The reference's own partition (4 K
    patches), whose dual has the reference's shape, is meshed then.  At K =
    8 the reference itself had lost the handle, at 32 patches and at 64: it
    has at least 128 (:data:`~topoest_cl.pipeline.REF_MIN_PATCHES`) now.
    The rocker arm mesh at K = 8 (1,856 more draws) kept genus 0: an input
    mesh's reference has no partition, and its patches are doubled instead.
    (``lone``: one shape round does it now, lone border points no longer
    keeping a hole open; with them counting, as when the case was found,
    the reference's partition is meshed.)"""
    import topoest_cl.pipeline as P

    v, f = io.read_mesh(data_file("rocker-arm.obj"))
    r = estimate(v if mode == "points" else (v, f), k, seed=seed)
    assert_cts(r, genus=1, loops=0)
    if lone:
        monkeypatch.setattr(P, "FALSE_OPENING_POINTS", 1)
        r = estimate(v if mode == "points" else (v, f), k, seed=seed)
        assert_cts(r, genus=1, loops=0)
    assert r.stats["reference_genus"] == 1
    assert r.stats["shape_rounds"] > P.SHAPE_ROUNDS and r.stats["patches"] >= P.REF_MIN_PATCHES


def test_a_fold_round_does_not_drop_a_region_again():
    """bun000 at K = 200, seed 0: the cover rounds left no region off the
    mesh, then a fold round's finer patches cut one off again (20 points
    at (-0.067, 0.040, 0.035) over 2 mean edges from the mesh, none of
    them meshed).  The fold rounds run the cover rounds too: measured 4.55
    % of the diagonal the farthest there, 1.8 mean edges."""
    from topoest_cl.metrics import point_to_mesh

    p = io.read_points(data_file("bun000.ply"))
    r = estimate(p, 200, seed=0)
    t = assert_cts(r, genus=0, components=None)
    assert t.euler == 2 * t.components - t.boundary_loops
    assert r.stats["fold_rounds"] >= 1 and r.stats["cover_rounds"] >= 1
    e = edges_of(r.faces)[0]
    edge = np.linalg.norm(r.initial_vertices[e[:, 0]] - r.initial_vertices[e[:, 1]], axis=1).mean()
    box = np.all((p >= [-0.0695, 0.035, 0.0302]) & (p <= [-0.0635, 0.0451, 0.0405]), axis=1)
    assert 40 < box.sum() < 90
    d = np.abs(point_to_mesh(p[box], r.vertices, r.faces))
    assert d.max() < 2.0 * edge


def test_dropped_regions_are_the_same_with_the_own_patch_prefilter(monkeypatch):
    """The dropped-region test skips the points within reach of their own
    patch's centroid before it asks the KD-tree (bunny points, K = 807: 13-15
    -> 4 ms a check): the same points, round by round, on bun000 at K = 400
    (measured: 107, 108 and 91 points, then none)."""
    import topoest_cl.pipeline as P

    orig = P._dropped_regions
    seen = []

    def both(prep, res, k, labels=None):
        assert labels is not None and labels.shape == (prep.surface.points.shape[0],)
        # the gate off (a patch left out), so that every round is compared
        gated = type("R", (), {"stats": {**res.stats, "isolated_patches": 1}, "initial_vertices": res.initial_vertices, "faces": res.faces})
        a, b = orig(prep, gated, k, labels), orig(prep, gated, k)
        np.testing.assert_array_equal(a, b)
        seen.append(int(a.sum()))
        return orig(prep, res, k, labels)

    monkeypatch.setattr(P, "_dropped_regions", both)
    estimate(data_file("bun000.ply"), 400)
    assert len(seen) >= 2 and max(seen) > 50
