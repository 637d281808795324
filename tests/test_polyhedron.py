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
