// The splitting initialisation's local 2-means (partition._split), in
// float64 with the NumPy steps' own order of operations, so that the result
// is theirs bit for bit: one work-item per patch to split, over its points
// x0, x1, x2, which come grouped by patch (patch j's from start[j] to
// start[j + 1]), each group in the points' order.  Sums run over a group in
// that order, as np.bincount adds; no contraction into fused multiply-adds.

#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#pragma OPENCL FP_CONTRACT OFF

// Second moments about each patch's centroid c[j] (its principal axis comes
// from them): cov[6 j ..] = xx, xy, xz, yy, yz, zz.
__kernel void patch_covariance(__global const double *restrict x0,
                               __global const double *restrict x1,
                               __global const double *restrict x2,
                               __global const long *restrict start,
                               __global const double *restrict c,
                               const int m,
                               __global double *restrict cov)
{
    const int j = get_global_id(0);
    if (j >= m)
        return;
    const double c0 = c[3 * j], c1 = c[3 * j + 1], c2 = c[3 * j + 2];
    double s00 = 0.0, s01 = 0.0, s02 = 0.0, s11 = 0.0, s12 = 0.0, s22 = 0.0;
    for (long p = start[j]; p < start[j + 1]; ++p) {
        const double a = x0[p] - c0, b = x1[p] - c1, d = x2[p] - c2;
        s00 += a * a;
        s01 += a * b;
        s02 += a * d;
        s11 += b * b;
        s12 += b * d;
        s22 += d * d;
    }
    __global double *o = cov + 6 * j;
    o[0] = s00;
    o[1] = s01;
    o[2] = s02;
    o[3] = s11;
    o[4] = s12;
    o[5] = s22;
}

// iters passes of 2-means between centroids ca[j] and cb[j] (updated in
// place): each point goes to b where |x - a|^2 - |x - b|^2 = 2 x.(b - a) +
// |a|^2 - |b|^2 > 0, then each centroid that got points becomes their mean.
// to_b[p]: the last pass's choice.
__kernel void two_means(__global const double *restrict x0,
                        __global const double *restrict x1,
                        __global const double *restrict x2,
                        __global const long *restrict start,
                        __global double *restrict ca,
                        __global double *restrict cb,
                        const int m,
                        const int iters,
                        __global uchar *restrict to_b)
{
    const int j = get_global_id(0);
    if (j >= m)
        return;
    double a0 = ca[3 * j], a1 = ca[3 * j + 1], a2 = ca[3 * j + 2];
    double b0 = cb[3 * j], b1 = cb[3 * j + 1], b2 = cb[3 * j + 2];
    const long lo = start[j], hi = start[j + 1];
    for (int it = 0; it < iters; ++it) {
        const double w0 = 2.0 * (b0 - a0), w1 = 2.0 * (b1 - a1), w2 = 2.0 * (b2 - a2);
        const double cst = (a0 * a0 + a1 * a1 + a2 * a2) - (b0 * b0 + b1 * b1 + b2 * b2);
        long na = 0, nb = 0;
        double sa0 = 0.0, sa1 = 0.0, sa2 = 0.0, sb0 = 0.0, sb1 = 0.0, sb2 = 0.0;
        for (long p = lo; p < hi; ++p) {
            const double v0 = x0[p], v1 = x1[p], v2 = x2[p];
            const int b = v0 * w0 + v1 * w1 + v2 * w2 + cst > 0.0;
            to_b[p] = (uchar)b;
            if (b) {
                ++nb;
                sb0 += v0;
                sb1 += v1;
                sb2 += v2;
            } else {
                ++na;
                sa0 += v0;
                sa1 += v1;
                sa2 += v2;
            }
        }
        if (na > 0) {
            a0 = sa0 / (double)na;
            a1 = sa1 / (double)na;
            a2 = sa2 / (double)na;
        }
        if (nb > 0) {
            b0 = sb0 / (double)nb;
            b1 = sb1 / (double)nb;
            b2 = sb2 / (double)nb;
        }
    }
    ca[3 * j] = a0;
    ca[3 * j + 1] = a1;
    ca[3 * j + 2] = a2;
    cb[3 * j] = b0;
    cb[3 * j + 1] = b1;
    cb[3 * j + 2] = b2;
}
