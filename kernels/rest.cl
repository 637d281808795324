// Rest lengths of the springs from the current mesh (paper eqs. 11-12), on
// the device so that renewing them needs no read of the positions.
//
// face_sides: each face's equilateral side, the side of the equilateral
// triangle of its area, sqrt(4 / sqrt(3) * area) = sqrt(2 / sqrt(3) *
// |cross|).  rest_lengths: each CSR slot p (an edge seen from one of its
// ends) has the faces on its edge, faces_of[p] (the second -1 on a border
// edge); its rest length is their sides' mean.  (Each face once, then a
// gather per slot: the sides found per slot, twice per face and edge end,
// took 318-549 us a launch, bunny points, K = 1,500.)

__kernel void face_sides(__global const float4 *restrict x,
                         __global const int *restrict faces,
                         const int t,
                         __global float *restrict side)
{
    const int j = get_global_id(0);
    if (j >= t)
        return;
    const float3 a = x[faces[3 * j]].xyz;
    const float3 u = x[faces[3 * j + 1]].xyz - a, w = x[faces[3 * j + 2]].xyz - a;
    side[j] = sqrt(1.1547005f * length(cross(u, w)));
}

__kernel void rest_lengths(__global const float *restrict side,
                           __global const int2 *restrict faces_of,
                           const int slots,
                           __global float *restrict rest)
{
    const int p = get_global_id(0);
    if (p >= slots)
        return;
    const int2 fo = faces_of[p];
    const float s0 = side[fo.x];
    rest[p] = fo.y < 0 ? s0 : 0.5f * (s0 + side[fo.y]);
}
