// Fold check of one adaptation step, one work-item per triangle.
//
// A triangle folds when its normal turns against its reference normal (its
// normal at the start of adaptation), or against the summed oriented surface
// normals of its nodes unless it already pointed against them before the
// step (was).  against receives the second test alone, the next step's was.
// A step that leaves a triangle's quality Q = 2 sqrt(3) |n| / sum l^2 below
// q_min and lower than before it (x_prev) counts as a fold too: it is
// collapsing, and a collapsed triangle has no normal to check.

inline float tri_quality(const float3 a, const float3 b, const float3 c)
{
    const float3 u = b - a, w = c - a, z = c - b;
    const float l2 = dot(u, u) + dot(w, w) + dot(z, z);
    return l2 > 0.0f ? 3.4641016f * length(cross(u, w)) / l2 : 0.0f;
}

__kernel void fold_check(__global const float4 *restrict x,
                         __global const float4 *restrict x_prev,
                         const float q_min,
                         __global const float4 *restrict nrm,
                         __global const int *restrict faces,
                         __global const float4 *restrict ref,
                         __global const uchar *restrict was,
                         const int t,
                         __global uchar *restrict fold,
                         __global uchar *restrict against)
{
    const int j = get_global_id(0);
    if (j >= t)
        return;
    const int a = faces[3 * j], b = faces[3 * j + 1], c = faces[3 * j + 2];
    const float3 xa = x[a].xyz;
    const float3 fn = cross(x[b].xyz - xa, x[c].xyz - xa);
    const float3 s = nrm[a].xyz + nrm[b].xyz + nrm[c].xyz;
    const uchar ag = dot(fn, s) <= 0.0f;
    against[j] = ag;
    const float q = tri_quality(xa, x[b].xyz, x[c].xyz);
    const uchar collapse = q < q_min && q < tri_quality(x_prev[a].xyz, x_prev[b].xyz, x_prev[c].xyz);
    fold[j] = (dot(fn, ref[j].xyz) <= 0.0f) || (ag && !was[j]) || collapse;
}

// Undo the step for every node of a folded triangle: one work-item per node,
// a gather over the node's triangles (CSR vf_ptr / vf_idx, no atomics).  The
// node goes back to its position and normal before the step, its velocity
// and its move in this step to zero, and it is marked stopped (both at
// offset + i: one slot of n per step).

__kernel void revert_nodes(__global const int *restrict vf_ptr,
                           __global const int *restrict vf_idx,
                           __global const uchar *restrict fold,
                           __global const float4 *restrict x_prev,
                           __global const float4 *restrict n_prev,
                           const int n,
                           __global float4 *restrict x_new,
                           __global float4 *restrict n_new,
                           __global float4 *restrict v,
                           __global uchar *restrict stopped,
                           __global float *restrict disp,
                           const int offset)
{
    const int i = get_global_id(0);
    if (i >= n)
        return;
    const int end = vf_ptr[i + 1];
    for (int p = vf_ptr[i]; p < end; ++p) {
        if (fold[vf_idx[p]]) {
            x_new[i] = x_prev[i];
            n_new[i] = n_prev[i];
            v[i] = (float4)(0.0f);
            stopped[offset + i] = 1;
            disp[offset + i] = 0.0f;
            return;
        }
    }
}

// Whether any triangle folds, for a step whose flags the host reads later:
// flags[slot] = 1 if any fold[j] (all writers write the same value).

__kernel void fold_any(__global const uchar *restrict fold, const int t, __global int *restrict flags, const int slot)
{
    const int j = get_global_id(0);
    if (j < t && fold[j])
        flags[slot] = 1;
}
