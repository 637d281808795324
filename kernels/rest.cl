// Rest lengths of the springs from the current mesh (paper eqs. 11-12), on
// the device so that renewing them needs no read of the positions.
//
// Each CSR slot p (an edge seen from one of its ends) has the faces on its
// edge, faces_of[p] (the second -1 on a border edge).  A face's equilateral
// side is the side of the equilateral triangle of its area,
// sqrt(4 / sqrt(3) * area) = sqrt(2 / sqrt(3) * |cross|); the rest length
// is its mean over the edge's faces.

inline float equilateral_side(__global const float4 *restrict x, __global const int *restrict faces, const int j)
{
    const float3 a = x[faces[3 * j]].xyz;
    const float3 u = x[faces[3 * j + 1]].xyz - a, w = x[faces[3 * j + 2]].xyz - a;
    return sqrt(1.1547005f * length(cross(u, w)));
}

__kernel void rest_lengths(__global const float4 *restrict x,
                           __global const int *restrict faces,
                           __global const int2 *restrict faces_of,
                           const int slots,
                           __global float *restrict rest)
{
    const int p = get_global_id(0);
    if (p >= slots)
        return;
    const int2 fo = faces_of[p];
    const float s0 = equilateral_side(x, faces, fo.x);
    rest[p] = fo.y < 0 ? s0 : 0.5f * (s0 + equilateral_side(x, faces, fo.y));
}
