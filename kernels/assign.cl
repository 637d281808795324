// Nearest-centroid assignment for LBG / Lloyd K-means (paper eq. 1-2).
//
// Points are stored structure-of-arrays in LANES-wide vectors, so one work-item
// scores LANES points against each centroid with three FMAs: this explicit
// vectorisation is what makes PoCL's CPU backend fast (a scalar
// one-point-per-work-item loop is an order of magnitude slower).
//
// The score is |c|^2 - 2 x.c, which orders centroids exactly like |x - c|^2
// (the |x|^2 term is common); the host passes -2x and c = (cx, cy, cz, |c|^2).
// Centroids are padded to a multiple of 4 with |c|^2 = FLT_MAX so that the
// unrolled loop needs no tail; padded points are ignored by the host.
//
// assign_pruned gives the same labels and scores for a fraction of the
// pairs, from a hint per point (any centroid; its label of the last pass
// serves best).  A work-item's LANES points lie in a sphere (centre o,
// radius r, from the host), and the nearest centroid of each is no farther
// than its hint's, at most u: so only centroids within u + r of o can be
// the nearest of any of them.  One sweep (LANES centroids at a time,
// structure of arrays) scores those alone, in ascending index order as
// assign_nearest does (the same three FMAs: ties go the same way).  The
// reach is rounded up for float32, and widened by `margin`, within which
// two scores' rounding could order two distances wrongly.
//
// Build options: -DLANES=8 or -DLANES=16.

#ifndef LANES
#define LANES 16
#endif

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define floatN CAT(float, LANES)
#define intN CAT(int, LANES)

#define STEP(c, idx)                                                        \
    {                                                                       \
        floatN d = fma(x, (floatN)(c.x), fma(y, (floatN)(c.y),              \
                       fma(z, (floatN)(c.z), (floatN)(c.w))));              \
        intN better = isless(d, best);                                      \
        best = select(best, d, better);                                     \
        label = select(label, (intN)(idx), better);                         \
    }

__kernel void assign_nearest(__global const floatN *restrict m2x,
                             __global const floatN *restrict m2y,
                             __global const floatN *restrict m2z,
                             __global const float4 *restrict centroids,
                             const int k_padded,
                             __global intN *restrict labels,
                             __global floatN *restrict scores)
{
    const size_t i = get_global_id(0);
    const floatN x = m2x[i];
    const floatN y = m2y[i];
    const floatN z = m2z[i];
    floatN best = (floatN)(FLT_MAX);
    intN label = (intN)(0);
    for (int j = 0; j < k_padded; j += 4) {
        const float4 c0 = centroids[j];
        const float4 c1 = centroids[j + 1];
        const float4 c2 = centroids[j + 2];
        const float4 c3 = centroids[j + 3];
        STEP(c0, j);
        STEP(c1, j + 1);
        STEP(c2, j + 2);
        STEP(c3, j + 3);
    }
    labels[i] = label;
    scores[i] = best;
}

__kernel void assign_pruned(__global const floatN *restrict m2x,
                            __global const floatN *restrict m2y,
                            __global const floatN *restrict m2z,
                            __global const float4 *restrict spheres,
                            __global const float4 *restrict centroids,
                            __global const floatN *restrict cx,
                            __global const floatN *restrict cy,
                            __global const floatN *restrict cz,
                            const int k_chunks,
                            const float margin,
                            __global const intN *restrict hints,
                            __global intN *restrict labels,
                            __global floatN *restrict scores)
{
    const size_t i = get_global_id(0);
    const floatN x = m2x[i];
    const floatN y = m2y[i];
    const floatN z = m2z[i];
    const float4 s = spheres[i];
    // (-0.5 * -2x is x exactly)
    float px[LANES], py[LANES], pz[LANES];
    int hint[LANES];
    CAT(vstore, LANES)(x * -0.5f, 0, px);
    CAT(vstore, LANES)(y * -0.5f, 0, py);
    CAT(vstore, LANES)(z * -0.5f, 0, pz);
    CAT(vstore, LANES)(hints[i], 0, hint);
    float u = 0.0f;
    for (int l = 0; l < LANES; ++l) {
        const float4 c = centroids[hint[l]];
        const float dx = px[l] - c.x, dy = py[l] - c.y, dz = pz[l] - c.z;
        u = fmax(u, dx * dx + dy * dy + dz * dz);
    }
    // (rounded up: float32 squared distances are off by under 1e-6 of
    // themselves, far inside the 1e-5 relative and absolute slack)
    const float reach = (sqrt(u + 1e-5f) + s.w + margin) * 1.00001f;
    const float reach2 = reach * reach + 1e-5f;
    floatN best = (floatN)(FLT_MAX);
    intN label = (intN)(0);
    int near[LANES];
    for (int t = 0; t < k_chunks; ++t) {
        const floatN dx = cx[t] - (floatN)(s.x);
        const floatN dy = cy[t] - (floatN)(s.y);
        const floatN dz = cz[t] - (floatN)(s.z);
        const intN in = islessequal(fma(dx, dx, fma(dy, dy, dz * dz)), (floatN)(reach2));
        if (!any(in))
            continue;
        CAT(vstore, LANES)(in, 0, near);
        for (int l = 0; l < LANES; ++l) {
            if (near[l]) {
                const int j = t * LANES + l;
                const float4 c = centroids[j];
                STEP(c, j);
            }
        }
    }
    labels[i] = label;
    scores[i] = best;
}
