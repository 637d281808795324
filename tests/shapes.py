"""Synthetic surfaces with known topology, sampled evenly (for tests)."""

from __future__ import annotations

import numpy as np


def sphere(n: int = 12000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def torus(n: int = 16000, seed: int = 0, R: float = 1.0, r: float = 0.4) -> np.ndarray:
    """Area-uniform samples of a torus (rejection on the area element)."""
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o) for o in out) < n:
        u, v = rng.uniform(0, 2 * np.pi, (2, 2 * n))
        keep = rng.uniform(0, R + r, 2 * n) < R + r * np.cos(v)
        u, v = u[keep], v[keep]
        out.append(np.c_[(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)])
    return np.concatenate(out)[:n]


def open_cylinder(n: int = 12000, seed: int = 0, h: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 2 * np.pi, n)
    return np.c_[np.cos(t), np.sin(t), rng.uniform(-h / 2, h / 2, n)]


def disk(n: int = 8000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r = np.sqrt(rng.uniform(0, 1, n))
    t = rng.uniform(0, 2 * np.pi, n)
    return np.c_[r * np.cos(t), r * np.sin(t), np.zeros(n)]


def thin_plate(n: int = 24000, seed: int = 0, size: float = 100.0, thickness: float = 1.0) -> np.ndarray:
    """Closed box size x size x thickness, sampled by area."""
    rng = np.random.default_rng(seed)
    a_big, a_side = size * size, size * thickness
    areas = np.array([a_big, a_big, a_side, a_side, a_side, a_side])
    face = rng.choice(6, n, p=areas / areas.sum())
    u, v = rng.uniform(0, 1, (2, n))
    p = np.empty((n, 3))
    s, t = size, thickness
    for f, (x, y, z) in enumerate(
        [(u * s, v * s, 0 * u + t), (u * s, v * s, 0 * u), (0 * u, u * s, v * t), (0 * u + s, u * s, v * t), (u * s, 0 * u, v * t), (u * s, 0 * u + s, v * t)]
    ):
        m = face == f
        p[m] = np.c_[x[m], y[m], z[m]]
    return p - [s / 2, s / 2, t / 2]


def double_torus(n: int = 24000, seed: int = 0) -> np.ndarray:
    """Genus 2: the level set f_a * f_b = 0.02 of two touching tori's implicit
    functions (a smoothed union), sampled by Newton-projecting random points
    and thinned to one point per small voxel for a roughly even density."""
    rng = np.random.default_rng(seed)

    def f_and_grad(p):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        # two tori of major radius 1 centred at x = -1, +1 merged through a product
        def torus_f(cx):
            q = np.sqrt((x - cx) ** 2 + y * y)
            val = (q - 1.0) ** 2 + z * z - 0.35 ** 2
            dq = np.stack([(x - cx) / np.maximum(q, 1e-12), y / np.maximum(q, 1e-12), 0 * z], 1)
            g = 2 * (q - 1.0)[:, None] * dq + np.stack([0 * z, 0 * z, 2 * z], 1)
            return val, g
        fa, ga = torus_f(-1.0)
        fb, gb = torus_f(1.0)
        val = fa * fb - 0.02
        g = ga * fb[:, None] + gb * fa[:, None]
        return val, g

    pts = []
    while sum(len(p) for p in pts) < 3 * n:
        p = rng.uniform([-2.5, -1.5, -0.5], [2.5, 1.5, 0.5], size=(6 * n, 3))
        for _ in range(30):
            val, g = f_and_grad(p)
            p = p - (val / np.maximum((g * g).sum(1), 1e-12))[:, None] * g
        val, g = f_and_grad(p)
        ok = np.abs(val) < 1e-9
        pts.append(p[ok])
    p = np.concatenate(pts)
    # thin to roughly even density: keep one point per small voxel
    h = 0.04
    key = np.floor(p / h).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    p = p[np.sort(first)]
    return p[rng.permutation(len(p))[:n]]
