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


_PLY_SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
    "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8,
}


def _check_ply(p: Path) -> dict[str, int]:
    """Header and size checks that open3d does not report: it returns the
    header's vertex count even when the data is truncated or malformed."""
    with open(p, "rb") as fh:
        head = fh.read(1 << 16)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise InputFileError(f"{p}: corrupt PLY (no 'ply ... end_header' header)")
    nl = head.find(b"\n", end)
    body_start = (nl + 1) if nl >= 0 else len(head)
    try:
        lines = head[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise InputFileError(f"{p}: corrupt PLY header (not ASCII)") from None
    fmt = None
    elements: list[list] = []  # [name, count, [(type, is_list, count_type)]]
    for ln in lines[1:]:
        tok = ln.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        try:
            if tok[0] == "format":
                fmt = tok[1]
            elif tok[0] == "element":
                elements.append([tok[1], int(tok[2]), []])
            elif tok[0] == "property":
                if tok[1] == "list":
                    elements[-1][2].append((tok[3], True, tok[2]))
                else:
                    elements[-1][2].append((tok[1], False, None))
        except (IndexError, ValueError):
            raise InputFileError(f"{p}: corrupt PLY header line {ln!r}") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputFileError(f"{p}: corrupt PLY header (format {fmt!r})")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise InputFileError(f"{p}: PLY file has no vertex element")
    size = p.stat().st_size - body_start
    if fmt == "ascii":
        # every element row is one line; the vertex rows need all their properties
        with open(p, "rb") as fh:
            fh.seek(body_start)
            rows = fh.read().split(b"\n")
        rows = [r for r in rows if r.strip()]
        need = sum(e[1] for e in elements)
        if len(rows) < need:
            raise InputFileError(f"{p}: truncated PLY: {len(rows)} data lines, the header announces {need}")
        first = names.index("vertex")
        off = sum(e[1] for e in elements[:first])
        nprop = len(elements[first][2])
        vrows = rows[off : off + elements[first][1]]
        short = [i for i, r in enumerate(vrows) if len(r.split()) < nprop]
        if short:
            raise InputFileError(f"{p}: corrupt PLY: vertex {short[0]} has fewer than {nprop} values")
    else:
        need = 0
        for _, count, props in elements:
            for typ, is_list, ctype in props:
                if typ not in _PLY_SIZES or (ctype is not None and ctype not in _PLY_SIZES):
                    raise InputFileError(f"{p}: corrupt PLY header (unknown property type {typ!r})")
                # a list holds at least its count
                need += count * (_PLY_SIZES[ctype] if is_list else _PLY_SIZES[typ])
        if size < need:
            raise InputFileError(f"{p}: truncated PLY: {size} bytes of data, the header needs at least {need}")
    return {e[0]: e[1] for e in elements}


def _quiet_open3d():
    """open3d's own warnings go to stdout; the errors raised here say it better."""
    import open3d as o3d

    return o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error)


def _merge_coincident(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """STL stores three corners per triangle: coincident vertices are merged
    so that the mesh has its real connectivity."""
    uniq, inverse = np.unique(v, axis=0, return_inverse=True)
    return uniq, inverse.reshape(-1)[f]


def _finite(p: Path, v: np.ndarray) -> np.ndarray:
    if v.shape[0] == 0:
        raise InputFileError(f"{p}: contains no points")
    if not np.isfinite(v).all():
        raise InputFileError(f"{p}: contains NaN or infinite coordinates")
    return v


def read_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3) float64`` and triangles ``(F, 3) int64`` of a mesh file."""
    p = _check_path(path, MESH_FORMATS)
    ext = p.suffix.lower()
    if ext == ".obj":
        v, f = _read_obj(p)
    else:
        import open3d as o3d

        if ext == ".ply" and not _check_ply(p).get("face"):
            raise InputFileError(f"{p}: has no faces (read it as a point cloud instead)")
        with _quiet_open3d():
            m = o3d.io.read_triangle_mesh(str(p))
        v = np.asarray(m.vertices, dtype=np.float64)
        f = np.asarray(m.triangles, dtype=np.int64)
        if v.shape[0] == 0:
            raise InputFileError(f"{p}: no vertices could be read (empty or corrupt {ext[1:].upper()} file)")
        if ext == ".stl":
            v, f = _merge_coincident(v, f)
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

    if ext == ".off":
        with _quiet_open3d():
            v = np.asarray(o3d.io.read_triangle_mesh(str(p)).vertices, dtype=np.float64)
    elif ext == ".stl":
        with _quiet_open3d():
            m = o3d.io.read_triangle_mesh(str(p))
        v = np.asarray(m.vertices, dtype=np.float64)
        if v.shape[0]:
            v = _merge_coincident(v, np.asarray(m.triangles, np.int64))[0]
    else:
        if ext == ".ply":
            _check_ply(p)
        with _quiet_open3d():
            pc = o3d.io.read_point_cloud(str(p), format="auto")
        v = np.asarray(pc.points, dtype=np.float64)
    if v.shape[0] == 0:
        raise InputFileError(f"{p}: no points could be read (empty or corrupt {ext[1:].upper()} file)")
    if ext in (".xyz", ".xyzn"):
        _check_text_rows(p, v.shape[0])
    return _finite(p, v)


def _check_text_rows(p: Path, n_read: int) -> None:
    """Every data line of a text point file (not blank, not a ``#``
    comment) read as a point: open3d skips a line it cannot parse without
    a word.  Raises naming the first such line."""
    data = p.read_bytes()
    # (one point a line, none blank: the count alone tells)
    if data.count(b"\n") + (not data.endswith(b"\n")) == n_read:
        return
    for i, line in enumerate(data.splitlines(), 1):
        t = line.split()
        if not t or t[0].startswith(b"#"):
            continue
        try:
            if len(t) < 3:
                raise ValueError
            [float(x) for x in t[:3]]
        except ValueError:
            text = line.decode("utf-8", "replace").strip()[:40]
            raise InputFileError(f"{p}: corrupt {p.suffix[1:].upper()} file: line {i} is not three coordinates ({text!r})") from None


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


def _quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation ``(3, 3)`` of the quaternion ``(qx, qy, qz, qw)`` (normalised)."""
    x, y, z, w = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def read_conf(path: str | os.PathLike) -> list[tuple[Path, np.ndarray, np.ndarray]]:
    """The scans of a Stanford ``.conf`` file: ``(file, R (3, 3), t (3,))`` per
    ``bmesh FILE tx ty tz qx qy qz qw`` line (file relative to the .conf),
    with ``p_common = R @ p_scan + t`` (``qw`` is the real part, last).
    ``camera`` and other lines are ignored."""
    p = _check_path(path, {".conf"})
    out = []
    try:
        text = p.read_text()
    except UnicodeDecodeError:
        raise InputFileError(f"{p}: corrupt .conf (not text)") from None
    for no, line in enumerate(text.splitlines(), 1):
        tok = line.split()
        if not tok or tok[0] != "bmesh":
            continue
        if len(tok) != 9:
            raise InputFileError(f"{p}: line {no}: expected 'bmesh FILE tx ty tz qx qy qz qw', got {line.strip()!r}")
        try:
            vals = np.array([float(t) for t in tok[2:]])
        except ValueError:
            raise InputFileError(f"{p}: line {no}: non-numeric transform in {line.strip()!r}") from None
        if not np.isfinite(vals).all() or np.linalg.norm(vals[3:]) == 0:
            raise InputFileError(f"{p}: line {no}: invalid transform (NaN or zero quaternion)")
        out.append((p.parent / tok[1], _quaternion_matrix(vals[3:]), vals[:3]))
    if not out:
        raise InputFileError(f"{p}: no 'bmesh' lines: it lists no scans")
    return out


def merge_scans(path: str | os.PathLike) -> np.ndarray:
    """All points ``(n, 3)`` of the scans a ``.conf`` lists, in its common frame."""
    parts = []
    for scan, rot, t in read_conf(path):
        try:
            pts = read_points(scan)
        except InputFileError as exc:
            raise InputFileError(f"{path}: scan {exc}") from None
        parts.append(pts @ rot.T + t)
    return np.concatenate(parts)


def sample_path() -> Path:
    """The bunny point sample shipped with the package (binary PLY)."""
    from importlib import resources

    return Path(str(resources.files("topoest_cl.data").joinpath("bunny.ply")))
