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
