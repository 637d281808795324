"""File formats, range scans and registered views (.conf), and the errors of bad files."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from topoest_cl import io
from topoest_cl.io import InputFileError

from conftest import data_file
from shapes import torus


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    return np.random.default_rng(3).uniform(-1, 1, size=(200, 3))


def _write_text(path, rows, head=""):
    path.write_text(head + "\n".join(" ".join(f"{x:.9g}" for x in r) for r in rows) + "\n")
    return path


@pytest.mark.parametrize("fmt", ["xyz", "xyzn", "pts", "pcd", "ply_ascii", "ply_binary"])
def test_point_formats_round_trip(tmp_path, cloud, fmt):
    if fmt == "xyz":
        p = _write_text(tmp_path / "c.xyz", cloud)
    elif fmt == "xyzn":
        p = _write_text(tmp_path / "c.xyzn", np.c_[cloud, np.tile([0.0, 0.0, 1.0], (len(cloud), 1))])
    elif fmt == "pts":
        p = _write_text(tmp_path / "c.pts", cloud, head=f"{len(cloud)}\n")
    else:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
        p = tmp_path / ("c.pcd" if fmt == "pcd" else "c.ply")
        assert o3d.io.write_point_cloud(str(p), pc, write_ascii=fmt == "ply_ascii")
    got = io.read_points(p)
    assert got.shape == cloud.shape and got.dtype == np.float64
    np.testing.assert_allclose(got, cloud, atol=1e-6)


@pytest.mark.parametrize("ext", ["ply", "obj", "off"])
def test_mesh_write_read_round_trip(tmp_path, ext):
    m = o3d.geometry.TriangleMesh.create_torus(1.0, 0.3, 24, 12)
    v, f = np.asarray(m.vertices), np.asarray(m.triangles)
    p = io.write_mesh(tmp_path / f"t.{ext}", v, f)
    v2, f2 = io.read_mesh(p)
    assert f2.dtype == np.int64 and v2.shape == v.shape
    np.testing.assert_allclose(v2, v, atol=1e-5)
    np.testing.assert_array_equal(f2, f)
    np.testing.assert_allclose(io.read_points(p), v, atol=1e-5)


def test_stl_vertices_are_merged_into_real_connectivity(tmp_path):
    m = o3d.geometry.TriangleMesh.create_box()
    m.compute_triangle_normals()
    p = tmp_path / "box.stl"
    assert o3d.io.write_triangle_mesh(str(p), m)
    v, f = io.read_mesh(p)
    assert v.shape == (8, 3) and f.shape == (12, 3)
    from topoest_cl.topology import analyse

    t = analyse(v, f)
    assert (t.genus, t.boundary_loops, t.non_manifold_edges) == (0, 0, 0)
    assert io.read_points(p).shape == (8, 3)


def test_stanford_range_scan_with_range_grid():
    pts = io.read_points(data_file("bun000.ply"))
    assert pts.shape == (40256, 3)
    bunny = io.read_points(data_file("stanford-bunny.obj"))
    # one view of the bunny, in the bunny's frame (bun000 is the reference view)
    lo, hi = bunny.min(0), bunny.max(0)
    assert (pts >= lo - 0.01).all() and (pts <= hi + 0.01).all()


def test_obj_keeps_vertices_no_face_uses():
    # the bunny OBJ has 35,947 vertex lines, 34,834 of them used by faces
    assert io.read_points(data_file("stanford-bunny.obj")).shape == (35947, 3)


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("missing.ply", None, "no such file"),
        ("empty.ply", b"", "file is empty"),
        ("cloud.las", b"xyz", "unsupported format '.las'"),
        ("noext", b"xyz", "unsupported format '\\(no extension\\)'"),
        ("short.ply", b"ply\nformat ascii 1.0\nelement vertex 10\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n", "truncated PLY"),
        ("fewvals.ply", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5\n", "vertex 1 has fewer than 3"),
        ("bin.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\nproperty float y\nproperty float z\nend_header\n" + b"\0" * 40, "truncated PLY"),
        ("nohead.ply", b"this is not a ply file\n", "corrupt PLY"),
        ("bad.obj", b"v 1 2 3\nv 1 x 3\n", "corrupt OBJ"),
        ("noverts.obj", b"# nothing\n", "no vertices in OBJ"),
        ("bad.pcd", b"garbage\n", "no points could be read"),
        ("bad.off", b"garbage\n", "no points could be read"),
        ("nan.xyz", b"1 2 3\nnan 1 2\n", "NaN or infinite"),
        ("part.xyz", b"1 2 3\n4 5 6\nfoo bar\n7 8 9\n", "line 3 is not three coordinates"),
        ("short.xyz", b"1 2 3\n4 5\n7 8 9\n", "line 2 is not three coordinates"),
    ],
)
def test_bad_files_get_one_clear_error(tmp_path, name, content, match):
    p = tmp_path / name
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(InputFileError, match=match) as exc:
        io.read_points(p)
    msg = str(exc.value)
    assert str(p) in msg and "\n" not in msg


def test_an_xyz_file_may_hold_blank_lines_and_comments(tmp_path):
    p = tmp_path / "c.xyz"
    p.write_bytes(b"# scanner export\n1 2 3\n\n4 5 6 0 0 1\n7 8 9")
    assert io.read_points(p).tolist() == [[1, 2, 3], [4, 5, 6], [7, 8, 9]]


def test_directory_and_mesh_without_faces(tmp_path, cloud):
    with pytest.raises(InputFileError, match="is a directory"):
        io.read_points(tmp_path)
    p = tmp_path / "pts.ply"
    io.write_points(p, cloud)
    with pytest.raises(InputFileError, match="has no faces"):
        io.read_mesh(p)
    with pytest.raises(InputFileError, match="unsupported output format"):
        io.write_mesh(tmp_path / "m.stl", cloud[:3], np.array([[0, 1, 2]]))


def test_write_points_binary_float32_with_colours(tmp_path, cloud):
    p = io.write_points(tmp_path / "c.ply", cloud, colors=np.full((len(cloud), 3), 0.5))
    assert p.stat().st_size < 400 + len(cloud) * 15
    np.testing.assert_allclose(io.read_points(p), cloud, atol=1e-6)
    pc = o3d.io.read_point_cloud(str(p))
    np.testing.assert_allclose(np.asarray(pc.colors), 128 / 255, atol=1e-6)


# ---------------------------------------------------------------- registered views


def _rot(axis: np.ndarray, angle: float) -> tuple[np.ndarray, np.ndarray]:
    axis = axis / np.linalg.norm(axis)
    q = np.r_[axis * np.sin(angle / 2), np.cos(angle / 2)]  # (qx, qy, qz, qw)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    r = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k  # Rodrigues
    return q, r


def test_quaternion_matrix_matches_rodrigues():
    q, r = _rot(np.array([0.3, -1.0, 0.5]), 1.1)
    np.testing.assert_allclose(io._quaternion_matrix(q), r, atol=1e-12)
    np.testing.assert_allclose(io._quaternion_matrix(2.5 * q), r, atol=1e-12)  # normalised


def test_conf_merges_two_views_into_the_common_frame(tmp_path):
    """Two views of a torus, each stored in its own scan frame (p_scan =
    R^T (p - t)); the .conf gives (t, q) with p = R p_scan + t."""
    pts = torus(4000, seed=5)
    front, back = pts[pts[:, 2] >= 0], pts[pts[:, 2] < 0]
    (sub := tmp_path / "scans").mkdir()
    lines = ["camera 0 0 -1 0 0 0 1"]
    for name, view, axis, angle, t in [
        ("front.ply", front, np.array([0.0, 1.0, 0.0]), 0.7, np.array([0.1, -0.2, 0.3])),
        ("back.xyz", back, np.array([1.0, 1.0, 0.0]), -2.0, np.array([-0.5, 0.0, 0.25])),
    ]:
        q, r = _rot(axis, angle)
        local = (view - t) @ r  # row form of R^T (p - t)
        assert np.abs(local - view).max() > 0.1  # the views really are in other frames
        if name.endswith(".ply"):
            io.write_points(sub / name, local)
        else:
            _write_text(sub / name, local)
        lines.append(f"bmesh scans/{name} " + " ".join(f"{x:.12g}" for x in np.r_[t, q]))
    conf = tmp_path / "views.conf"
    conf.write_text("\n".join(lines) + "\n")
    scans = io.read_conf(conf)
    assert [s[0].name for s in scans] == ["front.ply", "back.xyz"]
    merged = io.merge_scans(conf)
    np.testing.assert_allclose(merged, np.concatenate([front, back]), atol=2e-6)


@pytest.mark.parametrize(
    "text, match",
    [
        ("camera 0 0 0 0 0 0 1\n", "no 'bmesh' lines"),
        ("bmesh a.ply 0 0 0 0 0 1\n", "line 1: expected"),
        ("\nbmesh a.ply 0 0 x 0 0 0 1\n", "line 2: non-numeric"),
        ("bmesh a.ply 0 0 0 0 0 0 0\n", "zero quaternion"),
        ("bmesh missing.ply 0 0 0 0 0 0 1\n", "scan .*missing.ply: no such file"),
    ],
)
def test_bad_conf_is_named(tmp_path, text, match):
    conf = tmp_path / "bad.conf"
    conf.write_text(text)
    with pytest.raises(InputFileError, match=match) as exc:
        io.merge_scans(conf)
    assert "bad.conf" in str(exc.value)
