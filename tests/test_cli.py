from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np


def topoest(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("topoest")
    assert exe.exists(), f"console script not installed next to {sys.executable}"
    env = dict(os.environ)
    return subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


def test_devices_marks_the_default():
    r = topoest("devices")
    assert r.returncode == 0, r.stderr
    assert any(line.startswith("*") for line in r.stdout.splitlines())


def test_demo_writes_coloured_patches(tmp_path):
    r = topoest("demo", "--out", str(tmp_path / "demo"), "-k", "200")
    assert r.returncode == 0, r.stderr
    assert "timings:" in r.stdout and "partition" in r.stdout
    out = tmp_path / "demo" / "bunny_patches_k200.ply"
    from topoest_cl import io
    import open3d as o3d

    pts = io.read_points(out)
    assert pts.shape == (35947, 3)
    cols = np.asarray(o3d.io.read_point_cloud(str(out)).colors)
    assert 150 <= len(np.unique(np.round(cols, 3), axis=0)) <= 200
    v, f = io.read_mesh(tmp_path / "demo" / "bunny_mesh_k200.ply")
    from topoest_cl.topology import analyse

    t = analyse(v, f)
    assert t.is_cts and t.genus == 0 and f"T={t.F}" in r.stdout
    assert "angles in [45, 75]" in r.stdout


def test_errors_are_one_line_and_nonzero(tmp_path):
    r = topoest("demo", "--out", str(tmp_path), "-k", "0")
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == ["topoest: error: k must be at least 1, got 0"]
    r = topoest("--debug", "demo", "--out", str(tmp_path), "-k", "0")
    assert r.returncode == 1 and "Traceback" in r.stderr
    r = topoest("demo", "--device", "no-such-device", "--out", str(tmp_path))
    assert r.returncode == 1 and "no OpenCL device matches 'no-such-device'" in r.stderr


def test_bench_scripts_run_on_tiny_inputs():
    bench = Path(__file__).resolve().parents[1] / "bench"
    for script in ("bench_assign.py", "bench_partition.py", "bench_topology.py", "bench_adapt.py"):
        r = subprocess.run([sys.executable, str(bench / script), "--quick"], capture_output=True, text=True, timeout=600, cwd=bench)
        assert r.returncode == 0, (script, r.stderr[-2000:])
        assert "|" in r.stdout
