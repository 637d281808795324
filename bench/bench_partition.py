"""The whole LBG partition against scikit-learn KMeans (lloyd, n_init=1, same k).

    python bench/bench_partition.py [--quick] [--no-large] [--device SUBSTRING]

Cases: the bunny vertices at k = 800 (warm, best of 3), and 1,000,000 points
sampled evenly on the rocker-arm surface at k = 10,000 (run in a child process
so that its peak memory is its own).  scikit-learn runs to convergence on the
bunny; on the 1M case it is capped at a few iterations and its time is given
per iteration as well, since a full run takes many minutes here.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

from _common import DATA, best_of, peak_rss_mb, rocker_arm, sample_surface
from topoest_cl import io, partition


def large_case(device: str | None, n: int, k: int, sk_iters: int) -> dict:
    v, f = rocker_arm()
    pts = sample_surface(v, f, n, seed=0)
    t0 = time.perf_counter()
    r = partition(pts, k, device=device)
    t = time.perf_counter() - t0
    out = {"n": n, "k": k, "seconds": t, "inertia": r.inertia, "passes": r.timings["lloyd_passes"],
           "peak_mb": peak_rss_mb(), "split": r.timings["split"], "lloyd": r.timings["lloyd"]}
    if sk_iters:
        from sklearn.cluster import KMeans

        t0 = time.perf_counter()
        km = KMeans(n_clusters=k, n_init=1, random_state=0, algorithm="lloyd", max_iter=sk_iters).fit(pts)
        out.update(sk_seconds=time.perf_counter() - t0, sk_iters=int(km.n_iter_), sk_inertia=float(km.inertia_))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default=None)
    ap.add_argument("--quick", action="store_true", help="small sizes only (smoke test)")
    ap.add_argument("--no-large", action="store_true", help="skip the 1M-point case")
    ap.add_argument("--large-child", nargs=3, type=int, metavar=("N", "K", "SKITERS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.large_child:
        print(json.dumps(large_case(args.device, *args.large_child)))
        return

    pts = io.read_points(DATA / "stanford-bunny.obj")
    k = 800
    if args.quick:
        pts, k = pts[::10], 50
    partition(pts, k, device=args.device)  # build kernels
    t_ours, ours = best_of(lambda: partition(pts, k, device=args.device), 3)
    print(f"device: {ours.device}")
    print("| case | topoest_cl s | sklearn s | time ratio (sklearn / ours) | inertia ratio (ours / sklearn) | Lloyd passes |")
    print("|---|---:|---:|---:|---:|---:|")
    try:
        from sklearn.cluster import KMeans
    except ImportError:
        print(f"| bunny n={len(pts)} k={k} | {t_ours:.3f} | (scikit-learn not installed) | | | {ours.timings['lloyd_passes']:.0f} |")
        KMeans = None
    if KMeans is not None:
        t_sk, km = best_of(lambda: KMeans(n_clusters=k, n_init=1, random_state=0, algorithm="lloyd").fit(pts), 1 if args.quick else 2)
        print(f"| bunny n={len(pts):,} k={k} | {t_ours:.3f} | {t_sk:.3f} | {t_sk / t_ours:.1f}x | {ours.inertia / km.inertia_:.4f} | {ours.timings['lloyd_passes']:.0f} |")
    if args.no_large:
        return
    n, kl, it = (20_000, 500, 3) if args.quick else (1_000_000, 10_000, 3)
    cmd = [sys.executable, __file__, "--large-child", str(n), str(kl), str(it if KMeans else 0)]
    if args.device:
        cmd += ["--device", args.device]
    res = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
    line = f"| rocker-arm surface n={n:,} k={kl:,} | {res['seconds']:.2f} |"
    if "sk_seconds" in res:
        per = res["sk_seconds"] / max(res["sk_iters"], 1)
        line += (f" {res['sk_seconds']:.1f} for {res['sk_iters']} iterations ({per:.1f} s/iter) | per-iteration: {per * res['passes'] / res['seconds']:.1f}x at equal passes |"
                 f" {res['inertia'] / res['sk_inertia']:.4f} (sklearn capped) | {res['passes']:.0f} |")
    else:
        line += " | | | |"
    print(line)
    print(f"1M case: split {res['split']:.2f} s, Lloyd {res['lloyd']:.2f} s, peak RSS of the child process {res['peak_mb']:.0f} MiB")


if __name__ == "__main__":
    main()
