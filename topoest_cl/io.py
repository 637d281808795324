"""Reading and writing point clouds and meshes (open3d at the edge, NumPy arrays out).

Every failure is an :class:`InputFileError` whose message names the file and
the problem (missing, unreadable, empty, corrupt, unsupported format).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

POINT_FORMATS = {".ply", ".obj", ".off", ".stl", ".xyz", ".xyzn", ".pts", ".pcd"}
MESH_FORMATS = {".ply", ".obj", ".off", ".stl"}
WRITE_FORMATS = {".ply", ".obj", ".off"}


class InputFileError(ValueError):
    """A data file that cannot be used; the message names the file and why."""


def _check_path(path: str | os.PathLike, formats: set[str]) -> Path:
    p = Path(path)
    if not p.exists():
        raise InputFileError(f"{p}: no such file")
    if p.is_dir():
        raise InputFileError(f"{p}: is a directory, not a data file")
    if not os.access(p, os.R_OK):
        raise InputFileError(f"{p}: not readable (permission denied)")
    ext = p.suffix.lower()
    if ext not in formats:
        raise InputFileError(f"{p}: unsupported format {ext or '(no extension)'!r}; supported: {', '.join(sorted(formats))}")
    if p.stat().st_size == 0:
        raise InputFileError(f"{p}: file is empty")
    return p


def _read_obj(p: Path) -> tuple[np.ndarray, np.ndarray]:
    """All ``v`` lines (also those no face uses) and the faces, fan-triangulated."""
    verts: list[str] = []
    faces: list[list[int]] = []
    try:
        with open(p, "r", errors="strict") as fh:
            for line in fh:
                if line.startswith("v "):
                    verts.append(line[2:])
                elif line.startswith("f "):
                    idx = [int(tok.split("/")[0]) for tok in line[2:].split()]
                    for j in range(1, len(idx) - 1):
                        faces.append([idx[0], idx[j], idx[j + 1]])
    except (UnicodeDecodeError, ValueError) as exc:
        raise InputFileError(f"{p}: corrupt OBJ ({exc})") from None
    if not verts:
        raise InputFileError(f"{p}: no vertices in OBJ file")
    try:
        v = np.array([list(map(float, s.split()[:3])) for s in verts], dtype=np.float64)
    except ValueError as exc:
        raise InputFileError(f"{p}: corrupt OBJ vertex line ({exc})") from None
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputFileError(f"{p}: corrupt OBJ: vertex lines need three coordinates")
    f = np.array(faces, dtype=np.int64).reshape(-1, 3)
    if f.size:
        f = np.where(f > 0, f - 1, f + v.shape[0])  # OBJ is 1-based; negatives count from the end
        if f.min() < 0 or f.max() >= v.shape[0]:
            raise InputFileError(f"{p}: corrupt OBJ: a face refers to a vertex that does not exist")
    return v, f


def _finite(p: Path, v: np.ndarray) -> np.ndarray:
    if v.shape[0] == 0:
        raise InputFileError(f"{p}: contains no points")
    if not np.isfinite(v).all():
        raise InputFileError(f"{p}: contains NaN or infinite coordinates")
    return v


def read_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3) float64`` and triangles ``(F, 3) int64`` of a mesh file."""
    p = _check_path(path, MESH_FORMATS)
    if p.suffix.lower() == ".obj":
        v, f = _read_obj(p)
    else:
        import open3d as o3d

        m = o3d.io.read_triangle_mesh(str(p))
        v = np.asarray(m.vertices, dtype=np.float64)
        f = np.asarray(m.triangles, dtype=np.int64)
    _finite(p, v)
    if f.shape[0] == 0:
        raise InputFileError(f"{p}: has no faces (read it as a point cloud instead)")
    return v, f


def read_points(path: str | os.PathLike) -> np.ndarray:
    """Points ``(n, 3) float64`` of a point-cloud or mesh file (a mesh gives its vertices)."""
    p = _check_path(path, POINT_FORMATS)
    ext = p.suffix.lower()
    if ext == ".obj":
        return _finite(p, _read_obj(p)[0])
    import open3d as o3d

    if ext in {".off", ".stl"}:
        v = np.asarray(o3d.io.read_triangle_mesh(str(p)).vertices, dtype=np.float64)
    else:
        pc = o3d.io.read_point_cloud(str(p), format="auto")
        v = np.asarray(pc.points, dtype=np.float64)
    if v.shape[0] == 0:
        raise InputFileError(f"{p}: no points could be read (empty or corrupt {ext[1:].upper()} file)")
    return _finite(p, v)


def write_points(path: str | os.PathLike, points: np.ndarray, colors: np.ndarray | None = None) -> Path:
    """Write points ``(n, 3)`` as a compact binary PLY (float32 xyz; optional
    colours ``(n, 3)`` in [0, 1] as uchar rgb)."""
    p = Path(path)
    if p.suffix.lower() != ".ply":
        raise InputFileError(f"{p}: point clouds are written as .ply")
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(pts.shape[0], dtype=fields)
    rec["x"], rec["y"], rec["z"] = pts.T
    header = ["ply", "format binary_little_endian 1.0", "comment written by topoest_cl", f"element vertex {pts.shape[0]}"]
    header += ["property float x", "property float y", "property float z"]
    if colors is not None:
        rgb = np.clip(np.round(np.asarray(colors, np.float64).reshape(-1, 3) * 255), 0, 255).astype(np.uint8)
        rec["red"], rec["green"], rec["blue"] = rgb.T
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header.append("end_header")
    try:
        with open(p, "wb") as fh:
            fh.write(("\n".join(header) + "\n").encode("ascii"))
            fh.write(rec.tobytes())
    except OSError as exc:
        raise InputFileError(f"{p}: could not be written ({exc.strerror})") from None
    return p


def write_mesh(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """Write a triangle mesh as PLY (binary), OBJ or OFF, chosen by the extension."""
    import open3d as o3d

    p = Path(path)
    if p.suffix.lower() not in WRITE_FORMATS:
        raise InputFileError(f"{p}: unsupported output format {p.suffix!r}; use one of {sorted(WRITE_FORMATS)}")
    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(vertices, np.float64)),
        o3d.utility.Vector3iVector(np.asarray(faces, np.int32)),
    )
    if not o3d.io.write_triangle_mesh(str(p), m, write_ascii=p.suffix.lower() != ".ply", write_vertex_normals=False):
        raise InputFileError(f"{p}: could not be written")
    return p


def sample_path() -> Path:
    """The bunny point sample shipped with the package (binary PLY)."""
    from importlib import resources

    return Path(str(resources.files("topoest_cl.data").joinpath("bunny.ply")))
