"""Pairs/s of the OpenCL nearest-centroid assignment kernel against a NumPy brute force.

    python bench/bench_assign.py [--device SUBSTRING] [--quick]

The NumPy baseline (float32 |c|^2 - 2 x.c with a BLAS matrix product, then
argmin; the fastest brute force NumPy offers) is timed in the same run on a
slice of the points, and its rate extrapolated.  Then the pruned pass
(``assign_pruned``, with the last Lloyd pass's labels as hints, as the
partition runs it) against the full one, on a converged partition of the
bunny's points in the pipeline's space-filling order, same run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import DATA, best_of
from topoest_cl import device as D
from topoest_cl import io
from topoest_cl.partition import Assigner, _frame, partition
from topoest_cl.pipeline import _morton_order


def numpy_assign(x32: np.ndarray, c32: np.ndarray) -> np.ndarray:
    cn = (c32 * c32).sum(1)
    return np.argmin(cn[None, :] - 2.0 * (x32 @ c32.T), axis=1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default=None)
    ap.add_argument("--quick", action="store_true", help="small sizes only (smoke test)")
    args = ap.parse_args()
    dev = D.get_device(args.device)
    print(f"device: {dev.info.label} ({dev.info.platform_version})")
    cases = [(35_947, 800), (134_345, 1_500), (1_000_000, 10_000)]
    if args.quick:
        cases = [(5_000, 100)]
    rng = np.random.default_rng(0)
    print("| n | k | kernel G pairs/s | NumPy G pairs/s | ratio |")
    print("|---:|---:|---:|---:|---:|")
    for n, k in cases:
        x = rng.uniform(-1, 1, size=(n, 3)).astype(np.float32)
        c = x[rng.choice(n, k, replace=False)]
        t_up = time.perf_counter()
        a = Assigner(x, dev)
        a(c)  # build + warm
        t_up = time.perf_counter() - t_up
        t_k, lab = best_of(lambda: a(c), 5 if n * k < 1e10 else 3)
        m = min(n, max(2_000, int(2e8 // k)))  # NumPy on a slice (memory: m x k floats)
        t_np, ref = best_of(lambda: numpy_assign(x[:m], c), 2)
        agree = float(np.mean(ref == lab[:m]))
        g_k, g_np = n * k / t_k / 1e9, m * k / t_np / 1e9
        print(f"| {n:,} | {k:,} | {g_k:.2f} | {g_np:.3f} | {g_k / g_np:.1f}x |  (agree {agree:.5f}, first call {t_up:.2f} s)")
    bunny = DATA / "stanford-bunny.obj"
    if not bunny.exists():
        print(f"(no {bunny}: the pruned pass is not measured)")
        return
    pts = io.read_points(bunny)
    pts = pts[_morton_order(pts)]
    centre, scale = _frame(pts)
    x = ((pts - centre) / scale).astype(np.float32)
    a = Assigner(x, dev)
    print()
    print("| bunny points, k | full pass ms | pruned pass ms | ratio | same labels |")
    print("|---:|---:|---:|---:|---|")
    for k in ([200] if args.quick else [200, 800, 1500, 3000]):
        part = partition(pts, k, device=dev)
        c = (part.centroids - centre) / scale
        t_full, full = best_of(lambda: a(c), 7)
        t_pr, pr = best_of(lambda: a(c, part.labels), 7)
        print(f"| {len(pts):,}, {k:,} | {t_full * 1e3:.2f} | {t_pr * 1e3:.2f} | {t_full / t_pr:.1f}x | {np.array_equal(full, pr)} |")


if __name__ == "__main__":
    main()
