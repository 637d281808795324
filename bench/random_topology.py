"""The topology guarantee under random K and seeds, on the data files.

    python bench/random_topology.py [--quick] [--shapes] [--seconds 600] [--seed 0] [--kmin 8] [--out DIR]

Draws an input (each file of ../shared/data as points, and as a mesh where it
has faces), K log-uniform from --kmin to a tenth of its points and a seed, runs
``estimate`` and checks the result against the surface the data samples: the
rocker arm closed of genus 1, the fandisk closed of genus 0, the bunny of genus
0 in one piece, bun000 of genus 0 with a border.  Counts per input the draws,
the wrong shapes and the exceptions, and lists each failure with its K and
seed so that it can be run again.  Writes ``random_topology.md`` and
``random_topology.json`` into DIR (default bench/results).  This is a search
for bugs, not a timing: it stops after --seconds (--quick: 3 small draws).
--shapes draws the tests' synthetic surfaces instead (tests/shapes.py: a
sphere, a torus, a double torus, an open cylinder and a disk, each from one
of 5 samples; K from --kmin, default 6 there, to a tenth of the points),
each checked for its exact genus, loops and one component, into
``random_topology_shapes.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from _common import DATA
from topoest_cl import estimate, io

#: file -> (genus, closed or None: either, components or None: any)
EXPECTED = {
    "rocker-arm.obj": (1, True, 1),
    "fandisk.obj": (0, True, 1),
    "stanford-bunny.obj": (0, None, 1),
    "bun000.ply": (0, False, None),
}


#: shape -> (sampler name in tests/shapes.py, points, genus, loops)
SHAPES = {
    "sphere": ("sphere", 8000, 0, 0),
    "torus": ("torus", 16000, 1, 0),
    "double torus": ("double_torus", 24000, 2, 0),
    "open cylinder": ("open_cylinder", 8000, 0, 2),
    "disk": ("disk", 8000, 0, 1),
}


def shape_inputs() -> list[tuple[str, str, object, int]]:
    """(shape, sample, points, count) for each shape and sampler seed 0-4."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import shapes

    out = []
    for name, (fn, n, _, _) in SHAPES.items():
        for s in range(5):
            out.append((name, f"sample {s}", getattr(shapes, fn)(n, seed=s), n))
    return out


def shape_problems(name: str, stats: dict) -> list[str]:
    """What differs from the shape's exact topology."""
    _, _, genus, loops = SHAPES[name]
    bad = []
    if stats["genus"] != genus:
        bad.append(f"genus {stats['genus']}")
    if stats["boundary_loops"] != loops:
        bad.append(f"{stats['boundary_loops']} loops")
    if stats["components"] != 1:
        bad.append(f"{stats['components']} components")
    return bad


def inputs() -> list[tuple[str, str, object, int]]:
    """(file, mode, data, points) for every file and mode."""
    out = []
    for name in EXPECTED:
        if name.endswith(".ply"):
            pts = io.read_points(DATA / name)
            out.append((name, "points", pts, len(pts)))
        else:
            v, f = io.read_mesh(DATA / name)
            out += [(name, "points", v, len(v)), (name, "mesh", (v, f), len(v))]
    return out


def problems(name: str, stats: dict) -> list[str]:
    """What differs from the surface the file samples."""
    genus, closed, comps = EXPECTED[name]
    bad = []
    if stats["genus"] != genus:
        bad.append(f"genus {stats['genus']}")
    if closed is True and stats["boundary_loops"] != 0:
        bad.append(f"{stats['boundary_loops']} loops")
    if closed is False and stats["boundary_loops"] == 0:
        bad.append("closed")
    if comps is not None and stats["components"] != comps:
        bad.append(f"{stats['components']} components")
    return bad


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="three small draws on the fandisk (smoke test)")
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shapes", action="store_true", help="the tests' synthetic surfaces instead of the data files")
    ap.add_argument("--kmin", type=int, default=None, help="smallest K (default 8, 6 with --shapes)")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = ap.parse_args()
    if args.kmin is None:
        args.kmin = 6 if args.shapes else 8
    rng = np.random.default_rng(args.seed)
    cases = shape_inputs() if args.shapes else inputs()
    judge = shape_problems if args.shapes else problems
    if args.quick:
        cases = [c for c in cases if c[0] in ("fandisk.obj", "disk")]
    rows, t_end = [], time.time() + args.seconds
    while (len(rows) < 3) if args.quick else (time.time() < t_end):
        name, mode, data, n = cases[rng.integers(len(cases))]
        kmax = 60 if args.quick else n // 10
        k = int(np.exp(rng.uniform(np.log(args.kmin), np.log(kmax))))
        seed = int(rng.integers(100_000))
        row = {"input": name, "mode": mode, "k": k, "seed": seed}
        t0 = time.perf_counter()
        try:
            r = estimate(data, k, seed=seed)
            row.update(problems=judge(name, r.stats), patches=int(r.stats["patches"]))
        except Exception as exc:  # a bug to report, with its K and seed
            row["error"] = f"{type(exc).__name__}: {exc}"[:300]
        row["seconds"] = round(time.perf_counter() - t0, 3)
        rows.append(row)
        print(json.dumps(row), flush=True)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = "random_topology_shapes" if args.shapes else "random_topology"
    (out / f"{stem}.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "# The topology guarantee under random K and seeds" + (", on the tests' synthetic shapes" if args.shapes else ""),
        "",
        f"K log-uniform from {args.kmin} to a tenth of the points, seeds at random (draw seed {args.seed}); "
        + ("each result checked for its shape's exact genus, loops and one component." if args.shapes else "each result checked against the surface its file samples."),
        "",
        "| input | mode | draws | K range | wrong shape | exceptions |",
        "|---|---|---|---|---|---|",
    ]
    groups = list(dict.fromkeys((c[0], "samples 0-4" if args.shapes else c[1]) for c in cases))
    for name, mode in groups:
        mine = [r for r in rows if r["input"] == name and (args.shapes or r["mode"] == mode)]
        if mine:
            ks = [r["k"] for r in mine]
            wrong = sum(1 for r in mine if r.get("problems"))
            errs = sum(1 for r in mine if "error" in r)
            lines.append(f"| {name} | {mode} | {len(mine)} | {min(ks)}-{max(ks)} | {wrong} | {errs} |")
    failed = [r for r in rows if r.get("problems") or "error" in r]
    lines += ["", f"{len(failed)} of {len(rows)} draws failed" + (":" if failed else ".")]
    lines += [f"- {r['input']} ({r['mode']}), K = {r['k']}, seed {r['seed']}: {r.get('error') or ', '.join(r['problems'])}" for r in failed]
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
