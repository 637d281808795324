// Nearest-centroid assignment among candidates (Lloyd passes once the
// centroids move little): each point scores only the C centroids nearest to
// its current centroid a, and flags itself unsure unless the answer is
// provably exact.  Any other centroid c has |c - a| >= R_a (the distance from
// a to its (C+1)-th nearest centroid), so |x - c| >= R_a - |x - a|; the best
// candidate distance d* is exact if d* <= R_a - |x - a| (with a margin for
// float32 rounding).  The host re-assigns unsure points exactly.
//
// One work-item per point: C (16) candidates per point is little work, so
// the scalar form suffices; the full O(nK) kernel is assign.cl.
//
// Layout: points x, y, z (n_padded floats each, padded with copies);
// labels_in (n_padded) the current centroid of each point; cand (k * C) the
// candidate centroid ids per centroid, -1 padded; cent (k) float4
// (cx, cy, cz, R_c).

__kernel void assign_candidates(__global const float *restrict px,
                                __global const float *restrict py,
                                __global const float *restrict pz,
                                __global const int *restrict labels_in,
                                __global const int *restrict cand,
                                const int C,
                                __global const float4 *restrict cent,
                                __global int *restrict labels_out,
                                __global int *restrict unsure)
{
    const size_t i = get_global_id(0);
    const float3 p = (float3)(px[i], py[i], pz[i]);
    const int a = labels_in[i];
    const float4 ca = cent[a];
    const float3 da3 = p - ca.xyz;
    const float da = sqrt(dot(da3, da3));
    float best = FLT_MAX;
    int label = a;
    for (int j = 0; j < C; ++j) {
        const int c = cand[a * C + j];
        if (c < 0)
            break;
        const float3 d3 = p - cent[c].xyz;
        const float d = dot(d3, d3);
        if (d < best) {
            best = d;
            label = c;
        }
    }
    labels_out[i] = label;
    // margin: float32 distances in the [-1, 1] frame are good to about 1e-6
    unsure[i] = !(sqrt(best) <= ca.w - da - 1e-5f);
}
