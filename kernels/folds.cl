// Fold check of one adaptation step, one work-item per triangle.
//
// A triangle folds when its normal turns against its reference normal (its
// normal at the start of adaptation), or against the summed oriented surface
// normals of its nodes unless it already pointed against them before the
// step (was).  against receives the second test alone, the next step's was.
// A step that leaves a triangle's quality Q = 2 sqrt(3) |n| / sum l^2 below
// q_min and lower than before it (x_prev) counts as a fold too: it is
// collapsing, and a collapsed triangle has no normal to check.
//
// flags[slot_out] = 1 where any triangle folds (every writer writes the same
// value): the next undo round and re-check read it on the device, and the
// host reads a batch's flags once at its end.  slot_in = -1: a step's first
// check (of every triangle).

inline float tri_quality(const float3 a, const float3 b, const float3 c)
{
    const float3 u = b - a, w = c - a, z = c - b;
    const float l2 = dot(u, u) + dot(w, w) + dot(z, z);
    return l2 > 0.0f ? 3.4641016f * length(cross(u, w)) / l2 : 0.0f;
}

// One triangle's check (fold_check's, for triangle j < t).
inline void check_face(const int j,
                       __global const float4 *restrict x,
                       __global const float4 *restrict x_prev,
                       const float q_min,
                       __global const float4 *restrict nrm,
                       __global const int *restrict faces,
                       __global const float4 *restrict ref,
                       __global const uchar *restrict was,
                       __global uchar *restrict fold,
                       __global uchar *restrict against,
                       __global int *restrict flags,
                       __global const uchar *restrict stopped,
                       const int offset,
                       const int slot_in,
                       const int slot_out)
{
    const int a = faces[3 * j], b = faces[3 * j + 1], c = faces[3 * j + 2];
    if (slot_in >= 0) {
        // the check again after an undo round (slot_in: the flag of the
        // check before it): nothing where that one found no fold, and only
        // the triangles with a node the step stopped (stopped[offset +
        // node]); the others kept their nodes, and fold and against hold
        // this check's result for them already
        if (!flags[slot_in])
            return;
        __global const uchar *st = stopped + offset;
        if (!(st[a] | st[b] | st[c])) {
            // (the undo stops every node of a folded triangle: kept for safety)
            if (fold[j])
                flags[slot_out] = 1;
            return;
        }
    }
    const float3 xa = x[a].xyz;
    const float3 fn = cross(x[b].xyz - xa, x[c].xyz - xa);
    const float3 s = nrm[a].xyz + nrm[b].xyz + nrm[c].xyz;
    const uchar ag = dot(fn, s) <= 0.0f;
    against[j] = ag;
    const float q = tri_quality(xa, x[b].xyz, x[c].xyz);
    const uchar collapse = q < q_min && q < tri_quality(x_prev[a].xyz, x_prev[b].xyz, x_prev[c].xyz);
    const uchar fd = (dot(fn, ref[j].xyz) <= 0.0f) || (ag && !was[j]) || collapse;
    fold[j] = fd;
    if (fd)
        flags[slot_out] = 1;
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
                         __global uchar *restrict against,
                         __global int *restrict flags,
                         __global const uchar *restrict stopped,
                         const int offset,
                         const int slot_in,
                         const int slot_out)
{
    // (straight-line code with the padded work-items computing face t - 1,
    // as in project.cl, ran 1.7x slower here: bunny points, K = 1,500)
    const int j = get_global_id(0);
    if (j >= t)
        return;
    check_face(j, x, x_prev, q_min, nrm, faces, ref, was, fold, against, flags, stopped, offset, slot_in, slot_out);
}

// Undo the step for every node of a folded triangle: one work-item per node,
// a gather over the node's triangles (CSR vf_ptr / vf_idx, no atomics).  The
// node goes back to its position and normal before the step, its velocity
// and its move in this step to zero, and it is marked stopped (both at
// offset + i: one slot of n per step).  Nothing to do where the check's
// flag (flags[slot]) says no triangle folds.

// One node's undo (revert_nodes', for node i < n).
inline void revert_node(const int i,
                        __global const int *restrict vf_ptr,
                        __global const int *restrict vf_idx,
                        __global const uchar *restrict fold,
                        __global const float4 *restrict x_prev,
                        __global const float4 *restrict n_prev,
                        __global float4 *restrict x_new,
                        __global float4 *restrict n_new,
                        __global float4 *restrict v,
                        __global uchar *restrict stopped,
                        __global float *restrict disp,
                        const int offset)
{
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
                           __global const int *restrict flags,
                           const int slot,
                           const int offset)
{
    const int i = get_global_id(0);
    if (i >= n || !flags[slot])
        return;
    revert_node(i, vf_ptr, vf_idx, fold, x_prev, n_prev, x_new, n_new, v, stopped, disp, offset);
}

// A batched step's undo rounds in one launch of one work-group: per round
// r < rounds, nothing more where flags[slot + r] is not set (most steps: the
// first check found no fold), else revert_nodes over all nodes, then the
// re-check (fold_check with slot_in = slot + r) into flags[slot + r + 1],
// a barrier after each.  The same as the two kernels launched in turn, for
// the rounds after the first, which have nothing to do in most steps (bunny
// points, K = 800 and 1,500; at K = 101 in none): such a round took 36 us
// of device time in two launches here, this launch 1-3 us.  (All rounds in
// it, the first too, which has work in nearly every step, were slower: one
// core does it.)
__kernel void undo_rounds(__global const int *restrict vf_ptr,
                          __global const int *restrict vf_idx,
                          __global uchar *restrict fold,
                          __global const float4 *restrict x_prev,
                          __global const float4 *restrict n_prev,
                          const int n,
                          __global float4 *restrict x_new,
                          __global float4 *restrict n_new,
                          __global float4 *restrict v,
                          __global uchar *restrict stopped,
                          __global float *restrict disp,
                          const float q_min,
                          __global const int *restrict faces,
                          __global const float4 *restrict ref,
                          __global const uchar *restrict was,
                          const int t,
                          __global uchar *restrict against,
                          __global int *restrict flags,
                          const int offset,
                          const int slot,
                          const int rounds)
{
    const int l = get_local_id(0), ls = get_local_size(0);
    for (int r = 0; r < rounds; ++r) {
        // (the same value for the whole group: written before the last barrier)
        if (!flags[slot + r])
            break;
        for (int i = l; i < n; i += ls)
            revert_node(i, vf_ptr, vf_idx, fold, x_prev, n_prev, x_new, n_new, v, stopped, disp, offset);
        barrier(CLK_GLOBAL_MEM_FENCE);
        for (int j = l; j < t; j += ls)
            check_face(j, x_new, x_prev, q_min, n_new, faces, ref, was, fold, against, flags, stopped, offset, slot + r, slot + r + 1);
        barrier(CLK_GLOBAL_MEM_FENCE);
    }
}
