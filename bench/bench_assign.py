"""Pairs/s of the OpenCL nearest-centroid assignment kernel against a NumPy brute force.

    python bench/bench_assign.py [--device SUBSTRING] [--quick]

The NumPy baseline (float32 |c|^2 - 2 x.c with a BLAS matrix product, then
argmin; the fastest brute force NumPy offers) is timed in the same run on a
slice of the points, and its rate extrapolated.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import best_of
from topoest_cl import device as D
from topoest_cl.partition import Assigner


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


if __name__ == "__main__":
    main()
