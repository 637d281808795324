"""The ``topoest`` command line."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def patch_colors(labels: np.ndarray, seed: int = 0) -> np.ndarray:
    """A distinct-looking colour ``(n, 3)`` in [0, 1] per patch label."""
    rng = np.random.default_rng(seed)
    table = rng.uniform(0.15, 0.95, size=(int(labels.max()) + 1, 3))
    return table[labels]


def _cmd_devices(args: argparse.Namespace) -> int:
    from .device import describe_devices

    print(describe_devices())
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from . import io
    from .partition import partition
    from .pipeline import estimate

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    pts = io.read_points(io.sample_path())
    t_read = time.perf_counter() - t0
    part = partition(pts, args.k, seed=args.seed, device=args.device)
    if args.warm:
        part = partition(pts, args.k, seed=args.seed, device=args.device)
    patches = io.write_points(out / f"bunny_patches_k{args.k}.ply", pts, patch_colors(part.labels))
    res = estimate(pts, args.k, seed=args.seed, device=args.device, adapt_iterations=args.iterations)
    mesh = io.write_mesh(out / f"bunny_mesh_k{args.k}.ply", res.vertices, res.faces)
    before = io.write_mesh(out / f"bunny_mesh_k{args.k}_before_adaptation.ply", res.initial_vertices, res.faces)
    t, s = part.timings, res.stats
    q0, q1 = res.quality(before=True), res.quality()
    print(f"wrote {patches} ({pts.shape[0]} points, {part.k} patches, device {part.device})")
    print(f"wrote {mesh} and {before.name}: V={s['V']} E={s['E']} T={s['T']} genus={s['genus']} boundary loops={s['boundary_loops']}")
    print(
        f"timings: read {t_read * 1e3:.0f} ms, partition {t['total'] * 1e3:.0f} ms "
        f"(split {t['split'] * 1e3:.0f} ms, Lloyd {t['lloyd'] * 1e3:.0f} ms in {int(t['lloyd_passes'])} passes); "
        + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in res.timings.items() if k not in ("load", "partition", "total"))
    )
    print(
        f"angles in [45, 75] deg: {q0['angles_45_75']:.1%} -> {q1['angles_45_75']:.1%}; "
        f"mean Q {q0['mean_q']:.3f} -> {q1['mean_q']:.3f}; smallest angle {q0['min_angle']:.1f} -> {q1['min_angle']:.1f} deg"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="topoest", description="Multiresolution topology estimation of 3-D range data on OpenCL.")
    ap.add_argument("--debug", action="store_true", help="show a traceback on errors")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("devices", help="list OpenCL platforms and devices; * marks the one used")
    p.set_defaults(func=_cmd_devices)

    p = sub.add_parser("demo", help="run the pipeline on the bunny sample shipped with the package")
    p.add_argument("--out", default="topoest-demo", help="output folder (default: ./topoest-demo)")
    p.add_argument("-k", type=int, default=800, help="number of patches (default 800)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None, help="OpenCL device name substring (else TOPOEST_DEVICE, else the default)")
    p.add_argument("--iterations", type=int, default=50, help="mesh adaptation iterations (default 50)")
    p.add_argument("--warm", action="store_true", help="partition twice and report the warm (kernels built) timings")
    p.set_defaults(func=_cmd_demo)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("topoest: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # one clear line unless --debug
        if args.debug:
            raise
        print(f"topoest: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
