// Re-projection of mesh nodes onto an input triangle mesh (paper Fig. 5,
// mesh input), on the device so that adaptation steps never leave it.
//
// Each node keeps an input vertex near it (hint, read and written).  A
// step's node q is moved to the closest point on the triangles around that
// vertex and takes the winner's oriented unit normal; the hint becomes the
// winner's corner nearest the new place, so the search walks with the node
// (nodes move by a small part of an input edge per step; the host finds
// the exact closest triangle every few steps).  The triangles around one
// vertex, not those of all three corners of the last one: 3x fewer tests,
// and this scalar loop is the kernel's whole cost on PoCL.  The point
// always lands on the mesh.  Fixed nodes keep their place.
// disp[disp_offset + i] receives node i's move in this step.  The
// point-triangle test is Ericson's (Real-Time Collision Detection, 5.1.5),
// the NumPy reference's too.

inline float3 closest_on_triangle(const float3 p, const float3 a, const float3 b, const float3 c)
{
    const float3 ab = b - a, ac = c - a, ap = p - a;
    const float d1 = dot(ab, ap), d2 = dot(ac, ap);
    if (d1 <= 0.0f && d2 <= 0.0f)
        return a;
    const float3 bp = p - b;
    const float d3 = dot(ab, bp), d4 = dot(ac, bp);
    if (d3 >= 0.0f && d4 <= d3)
        return b;
    const float vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0f && d1 >= 0.0f && d3 <= 0.0f)
        return a + (d1 / (d1 - d3)) * ab;
    const float3 cp = p - c;
    const float d5 = dot(ab, cp), d6 = dot(ac, cp);
    if (d6 >= 0.0f && d5 <= d6)
        return c;
    const float vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0f && d2 >= 0.0f && d6 <= 0.0f)
        return a + (d2 / (d2 - d6)) * ac;
    const float va = d3 * d6 - d5 * d4;
    if (va <= 0.0f && (d4 - d3) >= 0.0f && (d5 - d6) >= 0.0f)
        return b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b);
    const float s = va + vb + vc;
    if (!(s > 0.0f))  // a degenerate triangle that no region test caught
        return a;
    return a + ab * (vb / s) + ac * (vc / s);
}

__kernel void project_mesh_nodes(__global const float4 *restrict q,
                                 __global int *restrict hint,
                                 __global const float4 *restrict mv,
                                 __global const int *restrict mf,
                                 __global const float4 *restrict mfn,
                                 __global const int *restrict vf_ptr,
                                 __global const int *restrict vf_idx,
                                 __global const float4 *restrict x_prev,
                                 __global const float4 *restrict n_prev,
                                 __global const int *restrict fixed,
                                 const int n,
                                 __global float4 *restrict x_out,
                                 __global float4 *restrict n_out,
                                 __global float *restrict disp,
                                 const int disp_offset)
{
    const int i = get_global_id(0);
    if (i >= n)
        return;
    const float3 xp = x_prev[i].xyz;
    if (fixed[i]) {
        x_out[i] = (float4)(xp, 0.0f);
        n_out[i] = n_prev[i];
        disp[disp_offset + i] = 0.0f;
        return;
    }
    const float3 p = q[i].xyz;
    const int v = hint[i];
    int best = vf_idx[vf_ptr[v]];
    float best_d = INFINITY;
    float3 best_p = xp;
    for (int s = vf_ptr[v]; s < vf_ptr[v + 1]; ++s) {
        const int t = vf_idx[s];
        const float3 c = closest_on_triangle(p, mv[mf[3 * t]].xyz, mv[mf[3 * t + 1]].xyz, mv[mf[3 * t + 2]].xyz);
        const float3 d = c - p;
        const float dd = dot(d, d);
        if (dd < best_d) {
            best_d = dd;
            best = t;
            best_p = c;
        }
    }
    int nv = mf[3 * best];
    float nd = INFINITY;
    for (int k = 0; k < 3; ++k) {
        const int w = mf[3 * best + k];
        const float3 d = mv[w].xyz - best_p;
        const float dd = dot(d, d);
        if (dd < nd) {
            nd = dd;
            nv = w;
        }
    }
    hint[i] = nv;
    x_out[i] = (float4)(best_p, 0.0f);
    n_out[i] = mfn[best];
    disp[disp_offset + i] = length(best_p - xp);
}
