"""Stage: subclustering of point patches (paper §III-B, Fig. 2).

A K-means patch is Euclidean, so on a part thinner than a patch it can hold
points of both sides.  The neighbourhood graph of :mod:`surface` does not
connect the two sides, so such a patch falls apart into several connected
pieces: each large piece becomes a patch of its own (Fig. 2b) and a small one
is merged into the neighbouring patch it touches most (Fig. 2c).  The same
rule repairs any patch that is not one connected piece of the surface.
"""

from __future__ import annotations

import numpy as np

from .topology import graph_components, row_keys, unique1d


def subcluster(labels: np.ndarray, edges: np.ndarray, min_size: int, max_rounds: int = 8) -> tuple[np.ndarray, dict]:
    """Split patches into their connected pieces of the graph ``edges (m, 2)``.

    labels ``(n,)`` (-1 = ignored point) -> new labels ``(n,)`` numbered
    0..K'-1 (-1 where a piece touches no other patch and is too small to stand
    alone), and counts ``{"split": ..., "merged": ..., "dropped": ...}``.
    """
    lab = np.asarray(labels, np.int64).copy()
    n = lab.shape[0]
    stats = {"split": 0, "merged": 0, "dropped": 0}
    e = np.asarray(edges, np.int64)
    # after the first round only the patches that took in a small piece can
    # be in pieces again: later rounds look at their points alone (with row
    # gathers: bunny points, K = 800, 24.5 -> 10.5 ms; bun000, K = 400,
    # 46 -> 28 ms)
    active: np.ndarray | None = None
    for _ in range(max_rounds):
        le = lab[e]
        eo, lo = e, le
        if (lab < 0).any():
            # np.take on rows: 2-D fancy indexing costs several times as much
            ok = np.flatnonzero((le[:, 0] >= 0) & (le[:, 1] >= 0))
            eo, lo = np.take(e, ok, axis=0), np.take(le, ok, axis=0)
        a, b, la, lb = eo[:, 0], eo[:, 1], lo[:, 0], lo[:, 1]
        inside = la == lb
        if active is not None:
            inside &= active[la]
        _, comp = graph_components(a[inside], b[inside], n)
        comp = np.where(lab >= 0, comp, -1)
        if active is not None:
            comp = np.where(active[np.maximum(lab, 0)], comp, -1)
        valid = comp >= 0
        csize = np.bincount(comp[valid], minlength=comp.max() + 1)
        # the largest piece of each patch keeps the patch
        cl = np.full(csize.size, -1, np.int64)
        cl[comp[valid]] = lab[valid]
        pieces = np.flatnonzero(csize > 0)
        order = np.lexsort((-csize[pieces], cl[pieces]))
        pieces = pieces[order]
        first = np.r_[True, cl[pieces][1:] != cl[pieces][:-1]]
        extra = pieces[~first]
        if extra.size == 0:
            break
        big = extra[csize[extra] >= min_size]
        small = extra[csize[extra] < min_size]
        new_lab = lab.copy()
        if big.size:
            nid = np.full(csize.size, -1, np.int64)
            nid[big] = lab.max() + 1 + np.arange(big.size)
            sel = valid & (nid[np.maximum(comp, 0)] >= 0)
            new_lab[sel] = nid[comp[sel]]
            stats["split"] += int(big.size)
        if small.size:
            is_small = np.zeros(csize.size, bool)
            is_small[small] = True
            # cross edges from a small piece to other patches: vote for the target
            ca, cb = comp[a], comp[b]
            cross = la != lb
            src = np.concatenate([ca[cross], cb[cross]])
            tgt = np.concatenate([lb[cross], la[cross]])
            # (comp is -1 off the active patches: never a small piece)
            keep = src >= 0
            src, tgt = src[keep], tgt[keep]
            m = is_small[src]
            src, tgt = src[m], tgt[m]
            target = np.full(csize.size, -1, np.int64)
            if src.size:
                st = np.stack([src, tgt], 1)
                _, first, cnt = np.unique(row_keys(st), return_index=True, return_counts=True)
                pairs = st[first]
                o = np.lexsort((-cnt, pairs[:, 0]))
                pairs = pairs[o]
                f = np.r_[True, pairs[1:, 0] != pairs[:-1, 0]]
                target[pairs[f, 0]] = pairs[f, 1]
            sel = valid & is_small[np.maximum(comp, 0)]
            new_lab[sel] = target[comp[sel]]
            stats["merged"] += int((target[small] >= 0).sum())
            stats["dropped"] += int(csize[small][target[small] < 0].sum())
        took = target[small][target[small] >= 0] if small.size else np.zeros(0, np.int64)
        lab = new_lab
        if took.size == 0:
            break
        active = np.zeros(int(lab.max()) + 1, bool)
        active[took] = True
    # renumber 0..K'-1
    used = unique1d(lab[lab >= 0])
    remap = np.full(lab.max() + 2, -1, np.int64)
    remap[used] = np.arange(used.size)
    out = np.where(lab >= 0, remap[np.maximum(lab, 0)], -1)
    return out, stats
