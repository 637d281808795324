"""Stage: the patch adjacency table (PAT, paper §IV-A), sparse and O(n).

Two patches are adjacent when at least ``min_edges`` edges of the surface
graph join their points; the table is the list of such pairs with the number
of joining edges as its support.
"""

from __future__ import annotations

import numpy as np

from .topology import row_keys


def patch_adjacency(labels: np.ndarray, edges: np.ndarray, min_edges: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """labels ``(n,)`` (-1 ignored), graph edges ``(m, 2)`` -> adjacent patch pairs
    ``(P, 2)`` (i < j, sorted) and their support ``(P,)`` (joining edge count)."""
    la, lb = labels[edges[:, 0]], labels[edges[:, 1]]
    m = (la != lb) & (la >= 0) & (lb >= 0)
    p = np.sort(np.stack([la[m], lb[m]], 1), axis=1)
    if p.size == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    _, first, cnt = np.unique(row_keys(p), return_index=True, return_counts=True)
    pairs = p[first]
    keep = cnt >= min_edges
    return pairs[keep].astype(np.int64), cnt[keep].astype(np.int64)


def neighbour_lists(pairs: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR form of the PAT: ``indptr (k + 1,)``, ``indices`` (neighbours of patch i
    are ``indices[indptr[i]:indptr[i + 1]]``)."""
    a = np.concatenate([pairs[:, 0], pairs[:, 1]])
    b = np.concatenate([pairs[:, 1], pairs[:, 0]])
    o = np.lexsort((b, a))
    a, b = a[o], b[o]
    indptr = np.zeros(k + 1, np.int64)
    np.add.at(indptr, a + 1, 1)
    return np.cumsum(indptr), b
