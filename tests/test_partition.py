from __future__ import annotations

import importlib

import numpy as np
import pytest

from topoest_cl import partition
from topoest_cl.partition import assign_nearest, assign_nearest_reference

# (the package's `partition` is the function; its module, for the kernels' classes)
_pm = importlib.import_module("topoest_cl.partition")


def _check_assignment(points, centroids, labels):
    """Labels equal the float64 brute force except at float32 near-ties, where
    the chosen centroid must be as close as the best one to float32 accuracy."""
    ref = assign_nearest_reference(points, centroids)
    assert labels.shape == ref.shape and labels.dtype == np.int32
    diff = np.flatnonzero(labels != ref)
    assert diff.size <= max(2, 1e-4 * points.shape[0])
    if diff.size:
        p = points[diff]
        d_got = ((p - centroids[labels[diff]]) ** 2).sum(1)
        d_ref = ((p - centroids[ref[diff]]) ** 2).sum(1)
        scale = np.ptp(points, axis=0).max() ** 2
        assert np.all(d_got - d_ref <= 1e-5 * scale)


@pytest.mark.parametrize("n,k", [(1, 1), (17, 5), (1000, 3), (5003, 257), (20000, 1001)])
def test_assign_kernel_matches_numpy_reference(cl_device, n, k):
    rng = np.random.default_rng(n + k)
    pts = rng.normal(size=(n, 3)) * [3.0, 1.0, 0.2] + [100.0, -5.0, 7.0]
    cents = pts[rng.choice(n, size=min(k, n), replace=False)] + rng.normal(scale=0.01, size=(min(k, n), 3))
    _check_assignment(pts, cents, assign_nearest(pts, cents, device=cl_device))


def test_assign_kernel_on_the_bunny(cl_device, bunny_points):
    rng = np.random.default_rng(1)
    cents = bunny_points[rng.choice(len(bunny_points), 800, replace=False)]
    _check_assignment(bunny_points, cents, assign_nearest(bunny_points, cents, device=cl_device))


def _morton_frame(points):
    from topoest_cl.pipeline import _morton_order

    pts = points[_morton_order(points)]
    centre, scale = _pm._frame(pts)
    return pts, ((pts - centre) / scale).astype(np.float32)


@pytest.mark.parametrize("k", [200, 807, 2000])
def test_pruned_assign_kernel_gives_the_full_kernels_labels(cl_device, bunny_points, k, monkeypatch):
    """``assign_pruned`` (with hints): the labels of ``assign_nearest`` bit for
    bit, whatever the hints (the nearest, random centroids, one for all),
    and the float64 reference's up to float32 near-ties."""
    monkeypatch.setattr(_pm, "PRUNE_MIN_K", 1)
    monkeypatch.setattr(_pm, "PRUNE_MIN_PAIRS", 0)
    _, x32 = _morton_frame(bunny_points)
    rng = np.random.default_rng(k)
    c = x32[rng.choice(len(x32), k, replace=False)].astype(np.float64) + rng.normal(scale=0.01, size=(k, 3))
    a = _pm.Assigner(x32, cl_device)
    full = a(c)
    assert not a.pruned
    for hint in (full, rng.integers(0, k, len(x32)), np.zeros(len(x32), np.int64)):
        got = a(c, hint)
        assert a.pruned
        np.testing.assert_array_equal(got, full)
    _check_assignment(x32.astype(np.float64), c.astype(np.float32).astype(np.float64), got)


def test_pruned_assign_kernel_breaks_ties_as_the_full_kernel(cl_device, monkeypatch):
    """Points exactly equidistant from two to eight centroids (eighths, exact
    in float32; centroids in shuffled order): both kernels take the lowest
    index, as the reference does; so do points in no spatial order."""
    monkeypatch.setattr(_pm, "PRUNE_MIN_K", 1)
    monkeypatch.setattr(_pm, "PRUNE_MIN_PAIRS", 0)
    g = np.arange(-8, 8) / 8.0
    pts = np.stack(np.meshgrid(g, g, g[::4], indexing="ij"), -1).reshape(-1, 3)
    cg = (2 * np.arange(-4, 4) + 1) / 8.0
    cents = np.stack(np.meshgrid(cg, cg, cg[::2], indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(0)
    cents = cents[rng.permutation(len(cents))]
    ref = assign_nearest_reference(pts, cents)
    d = ((pts[:, None] - cents[None]) ** 2).sum(axis=2)
    assert ((d == d.min(axis=1, keepdims=True)).sum(axis=1) >= 2).mean() > 0.5  # ties at most points
    for order in (np.arange(len(pts)), rng.permutation(len(pts))):
        a = _pm.Assigner(pts[order].astype(np.float32), cl_device)
        full = a(cents)
        np.testing.assert_array_equal(full, ref[order])
        np.testing.assert_array_equal(a(cents, rng.integers(0, len(cents), len(pts))), full)
        assert a.pruned


def test_partition_is_the_same_with_and_without_pruning(cl_device, bunny_points, monkeypatch):
    """The Lloyd passes with the pruned kernel give the partition of the full
    one, labels and centroids bit for bit (here, and in every run of the
    pipeline: the assignment is exact either way)."""
    pts, _ = _morton_frame(bunny_points)
    assert 400 >= _pm.PRUNE_MIN_K and len(pts) * 400 >= _pm.PRUNE_MIN_PAIRS  # the pruned pass runs
    on = partition(pts, 400, seed=3, device=cl_device)
    monkeypatch.setattr(_pm, "PRUNE_MIN_K", 10**9)
    off = partition(pts, 400, seed=3, device=cl_device)
    np.testing.assert_array_equal(on.labels, off.labels)
    np.testing.assert_array_equal(on.centroids, off.centroids)
    assert on.inertia == off.inertia


def test_refine_keeps_the_frame_of_its_points_while_they_live_unchanged(cl_device, bunny_points):
    """refine and reseed share one frame, cloud and upload per point array
    (the same results as a fresh one); a change in place is seen, and the
    frame goes with its array."""
    import gc

    pts = bunny_points.copy()
    part = partition(pts, 50, device=cl_device)
    a = _pm.refine(pts, part, [0, 1], device=cl_device)
    fr = _pm._frame_of(pts, cl_device)
    b = _pm.refine(pts, part, [0, 1], device=cl_device)
    assert _pm._frame_of(pts, cl_device) is fr
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.labels, _pm.refine(pts.copy(), part, [0, 1], device=cl_device).labels)
    pts[:, 0] = 2.0 * pts[:, 0] + 1.0
    again = _pm.refine(pts, part, [0, 1], device=cl_device)
    assert _pm._frame_of(pts, cl_device) is not fr
    np.testing.assert_array_equal(again.labels, _pm.refine(pts.copy(), part, [0, 1], device=cl_device).labels)
    assert not np.array_equal(again.labels, a.labels)
    key = (id(pts), id(cl_device))
    assert key in _pm._FRAMES
    del pts, fr
    gc.collect()
    assert key not in _pm._FRAMES


def _blobs(n=6000, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.uniform(0, 2 * np.pi, n)
    v = rng.uniform(-1, 1, n)
    r = np.sqrt(1 - v * v)
    return np.c_[r * np.cos(u), r * np.sin(u), v] * [2.0, 1.0, 0.5]


@pytest.mark.parametrize("k", [1, 2, 7, 64, 500])
def test_exactly_k_nonempty_patches_and_nearest_labels(cl_device, k):
    pts = _blobs()
    r = partition(pts, k, device=cl_device)
    assert r.k == k and r.centroids.shape == (k, 3) and r.centroids.dtype == np.float64
    counts = np.bincount(r.labels, minlength=k)
    assert counts.shape == (k,) and counts.min() >= 1
    _check_assignment(pts, r.centroids, r.labels)
    d2 = ((pts - r.centroids[r.labels]) ** 2).sum()
    assert r.inertia == pytest.approx(d2, rel=1e-9)
    assert set(r.timings) >= {"split", "lloyd", "total"}


def test_deterministic_under_seed(cl_device, bunny_points):
    a = partition(bunny_points, 300, seed=3, device=cl_device)
    b = partition(bunny_points, 300, seed=3, device=cl_device)
    c = partition(bunny_points, 300, seed=4, device=cl_device)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.centroids, b.centroids)
    assert not np.array_equal(a.labels, c.labels)  # the seed drives the split perturbations
    assert c.inertia == pytest.approx(a.inertia, rel=0.03)


def test_inertia_never_increases_across_lloyd_passes(bunny_points):
    r = partition(bunny_points, 400, tol=0.0, max_iter=30)
    h = np.asarray(r.history)
    assert len(h) >= 5
    assert np.all(np.diff(h) <= 1e-9 * h[0]), np.diff(h).max()
    assert r.inertia == pytest.approx(h[-1], rel=1e-6)


def test_bunny_k800_inertia_within_3_percent_of_sklearn(bunny_points):
    sk = pytest.importorskip("sklearn.cluster", reason="scikit-learn is not installed (pip install .[dev])")
    ours = partition(bunny_points, 800, seed=0)
    km = sk.KMeans(n_clusters=800, n_init=1, random_state=0, algorithm="lloyd").fit(bunny_points)
    assert ours.inertia <= 1.03 * km.inertia_, (ours.inertia, km.inertia_)


@pytest.mark.parametrize(
    "bad,match",
    [
        (np.zeros((0, 3)), "empty"),
        (np.array([[0.0, 0.0, np.nan]] * 20), "NaN or infinite"),
        (np.array([[0.0, np.inf, 0.0]] * 20), "NaN or infinite"),
        (np.zeros((20, 2)), r"shape \(n, 3\), got \(20, 2\)"),
        (np.zeros((20, 3, 1)), r"shape \(n, 3\), got \(20, 3, 1\)"),
        (np.zeros(60), r"shape \(n, 3\), got \(60,\)"),
        (np.array([["a", "b", "c"]] * 20), "must be numeric"),
        (np.array([[1 + 1j, 0, 0]] * 20), "real numbers"),
        ([[0, 0], [1]], "cannot be read"),
    ],
)
def test_bad_points_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        partition(bad, 1)


@pytest.mark.parametrize("k,match", [(0, "at least 1"), (-3, "at least 1"), (2.5, "integer"), ("4", "integer"), (True, "integer")])
def test_bad_k_is_named(k, match):
    with pytest.raises(ValueError, match=match):
        partition(_blobs(200), k)


def test_k_too_large():
    pts = _blobs(200)
    with pytest.raises(ValueError, match="larger than the number of points"):
        partition(pts, 201)
    with pytest.raises(ValueError, match="fewer than 8 points.*k <= 25"):
        partition(pts, 26)


def test_k_larger_than_distinct_points():
    pts = np.repeat(_blobs(30), 20, axis=0)  # 600 points, 30 distinct
    assert partition(pts, 30).k == 30
    with pytest.raises(ValueError, match="number of distinct points"):
        partition(pts, 31)


def test_integer_and_float32_input_accepted():
    rng = np.random.default_rng(0)
    pts = rng.integers(0, 1000, size=(800, 3))
    r = partition(pts, 20)
    assert r.k == 20 and np.bincount(r.labels).min() >= 1
    r32 = partition(pts.astype(np.float32), 20)
    np.testing.assert_array_equal(r.labels, r32.labels)


def _local_case(n=20000, k=600, seed=0):
    """Points, centroids and current labels as in a Lloyd pass: the labels
    are the nearest of the centroids before they moved a little."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3)) * [1.0, 0.6, 0.05]
    c0 = pts[rng.choice(n, k, replace=False)]
    labels = assign_nearest_reference(pts, c0)
    cents = c0 + rng.normal(scale=0.02, size=c0.shape)
    return pts, cents, labels


def test_local_assign_kernel_matches_numpy_reference(cl_device):
    from topoest_cl.partition import LocalAssigner, _frame, assign_candidates_reference

    pts, cents, labels = _local_case()
    centre, scale = _frame(pts)
    x, c = (pts - centre) / scale, (cents - centre) / scale
    la = LocalAssigner(x.astype(np.float32), cl_device)
    got, unsure = la.raw(c, labels)
    ref, ref_unsure = assign_candidates_reference(x.astype(np.float32).astype(np.float64), labels, c)
    # float32 against float64: a handful of near-ties and near-threshold flags
    assert (got != ref).sum() <= 5 and (unsure != ref_unsure).sum() <= 5
    assert 0 < unsure.sum() < 0.2 * len(pts)  # some points are unsure, most are proven (7 % here)


def test_local_assignment_is_exact(cl_device):
    """After the host re-assigns the unsure points, every label is the
    nearest centroid, as with the O(nK) kernel, including centroids moved
    far (an empty patch relocated)."""
    from topoest_cl.partition import LocalAssigner, _frame

    pts, cents, labels = _local_case(seed=1)
    cents[:20] = pts[np.random.default_rng(2).choice(len(pts), 20)]  # far jumps
    centre, scale = _frame(pts)
    la = LocalAssigner(((pts - centre) / scale).astype(np.float32), cl_device)
    got = la((cents - centre) / scale, labels)
    _check_assignment(pts, cents, got)
    assert la.unsure > 0


def test_partition_with_local_passes(bunny_points):
    """Forced on the bunny at K = 800 (by default they start at 5e8 pairs per
    pass): exact nearest labels at the end, and an inertia within 0.5 % of
    the full passes' (the trajectories part at float32 near-ties)."""
    full = partition(bunny_points, 800, seed=0, local=False)
    loc = partition(bunny_points, 800, seed=0, local=True)
    _check_assignment(bunny_points, loc.centroids, loc.labels)
    assert np.bincount(loc.labels, minlength=800).min() > 0
    assert abs(loc.inertia / full.inertia - 1) < 0.005


def test_split_kernels_match_the_numpy_split_bit_for_bit(cl_device, bunny_points):
    """kernels/split.cl (principal axes, then the local 2-means) against
    partition._split's NumPy steps on every device: the same labels and
    centroids to the last bit, for all patches or some split, with 0 and 4
    passes, from one patch (one work-item over every point) to 800; a device
    without float64 takes the NumPy steps."""
    from topoest_cl.partition import _centroids, _Cloud, _frame, _principal_axes, _split, _SplitKernels

    if not cl_device.has_fp64:
        pytest.skip(f"{cl_device.info.label} has no float64: the NumPy split runs there")
    centre, scale = _frame(bunny_points)
    cl = _Cloud((bunny_points - centre) / scale)
    for k in (1, 9, 800):
        labels = np.random.default_rng(k).integers(0, k, len(bunny_points))
        c, counts, sse = _centroids(cl, labels, k)
        for n_new, iters in ((k, 4), (max(1, k // 3), 4), (k, 0)):
            want = _split(cl, labels, c.copy(), counts, sse, n_new, np.random.default_rng(5), iters)
            got = _split(cl, labels, c.copy(), counts, sse, n_new, np.random.default_rng(5), iters, device=cl_device)
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])
            assert got[2] == want[2] == min(n_new, k)
            if iters:
                assert (got[0] != labels).sum() > 0.2 * len(labels) * min(n_new, k) / k  # the splits took points
        # the axes alone
        slot = np.full(k, -1, np.int64)
        which = np.arange(0, k, 2)
        slot[which] = np.arange(which.size)
        axes = _SplitKernels(cl_device, cl, labels, slot, which.size).axes(c[which])
        np.testing.assert_array_equal(axes, _principal_axes(cl, labels, c, which))


def test_partition_without_float64_splits_in_numpy(bunny_points, monkeypatch):
    """The same partition where the device lacks float64 (the NumPy split)."""
    from topoest_cl import device as _device
    from topoest_cl.partition import partition as partition_of

    want = partition_of(bunny_points[::3], 60, seed=2)
    monkeypatch.setattr(_device.Device, "has_fp64", property(lambda self: False))
    got = partition_of(bunny_points[::3], 60, seed=2)
    np.testing.assert_array_equal(got.labels, want.labels)
    np.testing.assert_array_equal(got.centroids, want.centroids)
