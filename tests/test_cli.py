from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


def topoest(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("topoest")
    assert exe.exists(), f"console script not installed next to {sys.executable}"
    env = dict(os.environ)
    return subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


def test_devices_marks_the_default():
    r = topoest("devices")
    assert r.returncode == 0, r.stderr
    assert any(line.startswith("*") for line in r.stdout.splitlines())


def test_demo_writes_mesh_report_and_pictures(tmp_path):
    r = topoest("demo", "--out", str(tmp_path / "demo"), "-k", "200")
    assert r.returncode == 0, r.stderr
    assert "timings:" in r.stdout and "partition" in r.stdout and "USiAD" in r.stdout
    out = tmp_path / "demo" / "bunny_patches_k200.ply"
    from topoest_cl import io
    import open3d as o3d

    pts = io.read_points(out)
    assert pts.shape == (35947, 3)
    cols = np.asarray(o3d.io.read_point_cloud(str(out)).colors)
    ncol = len(np.unique(np.round(cols, 3), axis=0))
    v, f = io.read_mesh(tmp_path / "demo" / "bunny_mesh_k200.ply")
    from topoest_cl.topology import analyse

    t = analyse(v, f)
    assert t.is_cts and t.genus == 0 and f"T={t.F}" in r.stdout
    assert "angles in [45, 75]" in r.stdout
    rep = json.loads((tmp_path / "demo" / "bunny_k200_report.json").read_text())
    # one colour per patch (K = 200 plus the local refinement), grey for dropped outliers
    assert 200 <= rep["patches"] - 2 <= ncol <= rep["patches"] + 1
    assert rep["T"] == t.F and rep["cts"] and 0 < rep["usiad"] < 1.5
    assert "| triangles |" in (tmp_path / "demo" / "bunny_k200_report.md").read_text()
    pngs = sorted(p.name for p in (tmp_path / "demo").glob("*.png"))
    assert len(pngs) == 7 and "bunny_k200_angles.png" in pngs and "bunny_k200_6_adapted.png" in pngs
    assert all((tmp_path / "demo" / p).stat().st_size > 5000 for p in pngs)


def test_mesh_command_with_report_and_snapshots(tmp_path, bunny_obj):
    out = tmp_path / "m.obj"
    r = topoest("mesh", str(bunny_obj), "-k", "300", "-o", str(out), "--report", str(tmp_path / "r.md"), "--snapshots", str(tmp_path / "snap"), "--iterations", "10")
    assert r.returncode == 0, r.stderr
    from topoest_cl import io
    from topoest_cl.topology import analyse

    v, f = io.read_mesh(out)
    t = analyse(v, f)
    assert t.is_cts and t.genus == 0
    md = (tmp_path / "r.md").read_text()
    assert f"| triangles | {t.F} |" in md and "Hausdorff" in md
    assert len(list((tmp_path / "snap").glob("m_*.png"))) == 7
    assert "timings:" in r.stdout


def test_multires_command(tmp_path, bunny_obj):
    r = topoest("multires", str(bunny_obj), "-k", "100,300", "-o", str(tmp_path / "out_{k}.ply"), "--report", str(tmp_path / "r_{k}.json"), "--iterations", "5")
    assert r.returncode == 0, r.stderr
    from topoest_cl import io

    t100 = io.read_mesh(tmp_path / "out_100.ply")[1].shape[0]
    t300 = io.read_mesh(tmp_path / "out_300.ply")[1].shape[0]
    assert t100 < t300
    assert json.loads((tmp_path / "r_300.json").read_text())["T"] == t300
    assert "one splitting run" in r.stdout


def test_merge_command(tmp_path):
    from topoest_cl import io

    a = np.random.default_rng(0).random((100, 3))
    io.write_points(tmp_path / "a.ply", a)
    io.write_points(tmp_path / "b.ply", a)
    (tmp_path / "s.conf").write_text("bmesh a.ply 0 0 0 0 0 0 1\nbmesh b.ply 1 0 0 0 0 1 0\n")  # b: 180 deg about z, then +x
    r = topoest("merge", str(tmp_path / "s.conf"), "-o", str(tmp_path / "m.ply"))
    assert r.returncode == 0, r.stderr
    m = io.read_points(tmp_path / "m.ply")
    assert m.shape == (200, 3)
    np.testing.assert_allclose(m[100:], np.c_[1 - a[:, 0], -a[:, 1], a[:, 2]], atol=1e-6)
    assert "200 points from 2 scans" in r.stdout


def test_quiet_prints_nothing(tmp_path):
    r = topoest("mesh", "--quiet", str(_sample()), "-k", "100", "-o", str(tmp_path / "q.ply"), "--iterations", "0")
    assert r.returncode == 0 and r.stdout == "" and r.stderr == ""


def _sample() -> Path:
    from topoest_cl import io

    return io.sample_path()


@pytest.fixture(scope="module")
def bunny_obj() -> Path:
    from conftest import data_file

    return data_file("stanford-bunny.obj")


@pytest.mark.parametrize(
    "args, message",
    [
        (["demo", "-k", "0"], "topoest: error: k must be at least 1, got 0"),
        (["mesh", "missing.ply", "-k", "100", "-o", "x.ply"], "topoest: error: missing.ply: no such file"),
        (["mesh", "SAMPLE", "-k", "100", "-o", "x.stl"], "topoest: error: x.stl: unsupported mesh format '.stl'; use one of .obj, .off, .ply"),
        (["mesh", "SAMPLE", "-k", "100", "-o", "x.ply", "--report", "r.txt"], "topoest: error: r.txt: unsupported report format '.txt'; use one of .json, .md"),
        (["mesh", "SAMPLE", "-k", "99999999", "-o", "x.ply"], None),
        (["multires", "SAMPLE", "-k", "100,x", "-o", "o_{k}.ply"], "topoest: error: -k must be a comma-separated list of integers, got '100,x'"),
        (["multires", "SAMPLE", "-k", "100,200", "-o", "o.ply"], "topoest: error: -o 'o.ply' must contain '{k}' to name one file per resolution"),
        (["merge", "none.conf", "-o", "m.ply"], "topoest: error: none.conf: no such file"),
    ],
)
def test_errors_are_one_line_and_nonzero(tmp_path, args, message):
    args = [str(_sample()) if a == "SAMPLE" else a for a in args]
    r = topoest(*args, cwd=tmp_path)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("topoest: error: "), r.stderr
    if message:
        assert lines[0] == message
    assert "Traceback" not in r.stderr


def test_debug_shows_the_traceback_and_bad_device_is_named(tmp_path):
    r = topoest("--debug", "demo", "--out", str(tmp_path), "-k", "0")
    assert r.returncode == 1 and "Traceback" in r.stderr
    r = topoest("demo", "--device", "no-such-device", "--out", str(tmp_path), "--no-pictures")
    assert r.returncode == 1 and "no OpenCL device matches 'no-such-device'" in r.stderr


def test_bench_scripts_run_on_tiny_inputs(tmp_path):
    bench = Path(__file__).resolve().parents[1] / "bench"
    out = tmp_path
    for script in ("bench_assign.py", "bench_partition.py", "bench_topology.py", "bench_adapt.py", "bench_multires.py", "bench_shape.py", "table2.py", "scaling.py", "peers.py",
                   "random_topology.py"):
        extra = ["--out", str(out)] if script in ("table2.py", "scaling.py", "peers.py", "random_topology.py") else []
        r = subprocess.run([sys.executable, str(bench / script), "--quick", *extra], capture_output=True, text=True, timeout=600, cwd=bench)
        assert r.returncode == 0, (script, r.stderr[-2000:])
        assert "|" in r.stdout
    for name in ("table2", "scaling", "peers", "random_topology"):
        assert (out / f"{name}.md").read_text().count("\n|") >= 3, name
        assert json.loads((out / f"{name}.json").read_text())
    # three draws, each checked against the fandisk's topology, none failed
    draws = json.loads((out / "random_topology.json").read_text())
    assert len(draws) == 3 and all(d["input"] == "fandisk.obj" and d["problems"] == [] for d in draws)
    # and on the tests' shapes: three disks, each of genus 0 with one loop
    r = subprocess.run([sys.executable, str(bench / "random_topology.py"), "--quick", "--shapes", "--out", str(out)], capture_output=True, text=True, timeout=600, cwd=bench)
    assert r.returncode == 0, r.stderr[-2000:]
    draws = json.loads((out / "random_topology_shapes.json").read_text())
    assert len(draws) == 3 and all(d["input"] == "disk" and d["problems"] == [] and d["k"] >= 6 for d in draws)
    assert "| disk | samples 0-4 | 3 |" in (out / "random_topology_shapes.md").read_text()
    assert (out / "scaling.png").stat().st_size > 5000 and (out / "peers.png").stat().st_size > 5000
    peers = json.loads((out / "peers.json").read_text())
    ours = [r for r in peers if r["method"] == "topoest_cl"]
    assert ours and all(r["manifold"] and r["oriented"] for r in ours)
    # our k is set for the target's face count, and the table says which
    assert all(isinstance(r["k"], int) for r in ours)
    assert all(f"topoest_cl (k = {r['k']})" in (out / "peers.md").read_text() for r in ours)
    # a peer that refuses the input says why (Instant Meshes' wheel reads no
    # point cloud), instead of a crash of its child process
    im = [r for r in peers if r["method"] == "Instant Meshes" and r["input"] == "bunny points"]
    assert all("failed" not in r or "crashed" not in r["failed"] for r in im)
    assert all("No faces found" in r["failed"] for r in im if "failed" in r)
