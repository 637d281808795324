// The input sample nearest each query point (PointSurface.nearest: the
// adaptation's projections, its refreshes and its last checks ask it tens of
// times a call), over a uniform grid of the samples: one work-item per
// query, float64 throughout, no contraction into fused multiply-adds, so
// that a squared distance is the one a KD-tree computes.
//
// The samples come sorted by cell (x, y, z in cells, z fastest); cell_start
// holds each cell's first slot (gx gy gz + 1 entries) and order each slot's
// sample index.  A query searches the 3 x 3 x 3 cells round its own (cell
// coordinates clamped to the grid: no sample lies outside it) and keeps the
// nearest, the lowest index among equally near ones.  The answer is exact
// where no sample outside that block can be nearer: the nearest squared
// distance is at most that to the block's faces that border more cells,
// less a margin for the rounding of the cell coordinates.  Elsewhere out[j]
// = -1, and the host asks its KD-tree.

#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#pragma OPENCL FP_CONTRACT OFF

__kernel void nearest_sample(__global const double *restrict px,
                             __global const double *restrict py,
                             __global const double *restrict pz,
                             __global const int *restrict order,
                             __global const int *restrict cell_start,
                             const int gx,
                             const int gy,
                             const int gz,
                             const double ox,
                             const double oy,
                             const double oz,
                             const double cell,
                             const double inv_cell,
                             __global const double *restrict q,
                             const int nq,
                             __global int *restrict out)
{
    const int j = get_global_id(0);
    if (j >= nq)
        return;
    const double qx = q[3 * j], qy = q[3 * j + 1], qz = q[3 * j + 2];
    // (a NaN query converts to some cell and finds no sample: -1)
    const int cx = clamp((int)floor((qx - ox) * inv_cell), 0, gx - 1);
    const int cy = clamp((int)floor((qy - oy) * inv_cell), 0, gy - 1);
    const int cz = clamp((int)floor((qz - oz) * inv_cell), 0, gz - 1);
    const int z0 = max(cz - 1, 0), z1 = min(cz + 1, gz - 1);
    double best = INFINITY;
    int bi = -1;
    for (int x = max(cx - 1, 0); x <= min(cx + 1, gx - 1); ++x)
        for (int y = max(cy - 1, 0); y <= min(cy + 1, gy - 1); ++y) {
            // the block's cells along z are consecutive slots
            const int row = (x * gy + y) * gz;
            const int end = cell_start[row + z1 + 1];
            for (int s = cell_start[row + z0]; s < end; ++s) {
                const double dx = px[s] - qx, dy = py[s] - qy, dz = pz[s] - qz;
                const double d = dx * dx + dy * dy + dz * dz;
                const int id = order[s];
                if (d < best || (d == best && id < bi)) {
                    best = d;
                    bi = id;
                }
            }
        }
    // distance to the nearest face of the block beyond which cells lie
    double m = INFINITY;
    if (cx > 1)
        m = fmin(m, qx - (ox + (cx - 1) * cell));
    if (cx + 2 < gx)
        m = fmin(m, (ox + (cx + 2) * cell) - qx);
    if (cy > 1)
        m = fmin(m, qy - (oy + (cy - 1) * cell));
    if (cy + 2 < gy)
        m = fmin(m, (oy + (cy + 2) * cell) - qy);
    if (cz > 1)
        m = fmin(m, qz - (oz + (cz - 1) * cell));
    if (cz + 2 < gz)
        m = fmin(m, (oz + (cz + 2) * cell) - qz);
    m -= 1e-9 * cell;
    out[j] = (bi >= 0 && (m == INFINITY || (m > 0.0 && best <= m * m))) ? bi : -1;
}
