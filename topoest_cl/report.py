"""Stage: the report.  Mesh quality measures (angles, Q, valence) as plain arrays and numbers."""

from __future__ import annotations

import numpy as np

#: Bin edges of the angle histograms (degrees), as in the paper's Fig. 10.
ANGLE_BINS = np.arange(0.0, 181.0, 5.0)


def triangle_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Interior angles ``(T, 3)`` in degrees (angle at each corner)."""
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    p = np.take(v, f, axis=0)
    e0, e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 1], p[:, 0] - p[:, 2]
    # |a x b| is twice the area at every corner: one cross product, not three
    cr = np.cross(e0, e2)
    cr = np.sqrt(np.einsum("ij,ij->i", cr, cr))
    # 0 - x, not -x: a zero-length edge gives +0 (an angle of 0, not 180)
    dots = 0.0 - np.stack([np.einsum("ij,ij->i", e0, e2), np.einsum("ij,ij->i", e1, e0), np.einsum("ij,ij->i", e2, e1)], axis=1)
    return np.degrees(np.arctan2(cr[:, None], dots))


def triangle_quality(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Q = 4 sqrt(3) A / (l1^2 + l2^2 + l3^2) per face ``(T,)`` (1 for an
    equilateral triangle, 0 for a degenerate one)."""
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    p = v[f]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    l2 = ((p[:, 1] - p[:, 0]) ** 2).sum(1) + ((p[:, 2] - p[:, 1]) ** 2).sum(1) + ((p[:, 0] - p[:, 2]) ** 2).sum(1)
    return np.where(l2 > 0, 4.0 * np.sqrt(3.0) * area / np.where(l2 > 0, l2, 1.0), 0.0)


def quality(vertices: np.ndarray, faces: np.ndarray) -> dict[str, float]:
    """Angle statistics: share of angles in [45, 75] degrees, smallest and
    largest angle, mean Q = 4 sqrt(3) A / (l1^2 + l2^2 + l3^2) (1 for an
    equilateral triangle), and the share of interior vertices of valence 6."""
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    ang = triangle_angles(v, f)
    q = triangle_quality(v, f)
    from .topology import edges_of

    e, c, _ = edges_of(f)
    border = np.zeros(len(v), bool)
    border[e[c == 1].reshape(-1)] = True
    valence = np.bincount(e.reshape(-1), minlength=len(v))
    used = valence > 0
    inner = used & ~border
    return {
        "angles_45_75": float(((ang >= 45) & (ang <= 75)).mean()),
        "min_angle": float(ang.min()),
        "max_angle": float(ang.max()),
        "mean_q": float(q.mean()),
        "valence6": float((valence[inner] == 6).mean()) if inner.any() else 0.0,
    }


def angle_histogram(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Counts of triangle angles per 5-degree bin of :data:`ANGLE_BINS` ``(36,)``."""
    return np.histogram(triangle_angles(vertices, faces), bins=ANGLE_BINS)[0]
