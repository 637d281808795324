// One explicit-Euler step of the damped mass-spring mesh (paper eqs. 3-10).
//
// A gather over the CSR vertex adjacency: one work-item per node, no atomics.
// Node i feels sum_j c (|r_ij| - l_ij) r_ij / |r_ij| with r_ij = x_j - x_i
// (pulled towards a stretched neighbour, pushed from a compressed one) and the
// damping -gamma v_i; the force and the velocity are kept in the tangent plane
// of the sampled surface (unit normal nrm_i, Fig. 5).  The host re-projects
// x_out onto the surface.  A border node (line_i.w = 1) moves along the unit
// direction line_i.xyz only (the border's own direction); a zero direction
// holds it in place (a corner of the border).

__kernel void spring_step(__global const float4 *restrict x,
                          __global float4 *restrict v,
                          __global const float4 *restrict nrm,
                          __global const int *restrict indptr,
                          __global const int *restrict nbr,
                          __global const float *restrict rest,
                          __global const float4 *restrict line,
                          const float c,
                          const float gamma,
                          const float inv_m,
                          const float dt,
                          const int n,
                          __global float4 *restrict x_out)
{
    const int i = get_global_id(0);
    if (i >= n)
        return;
    const float3 xi = x[i].xyz;
    float3 g = (float3)(0.0f);
    const int end = indptr[i + 1];
    for (int p = indptr[i]; p < end; ++p) {
        const float3 r = x[nbr[p]].xyz - xi;
        const float len = length(r);
        if (len > 0.0f)
            g += (c * (len - rest[p]) / len) * r;
    }
    const float3 nn = nrm[i].xyz;
    float3 vi = v[i].xyz;
    float3 f = g - gamma * vi;
    const float4 li = line[i];
    if (li.w > 0.5f) {
        const float3 t = li.xyz;
        vi = dot(vi + (dt * inv_m) * dot(f, t) * t, t) * t;
    } else {
        f -= dot(f, nn) * nn;
        vi += (dt * inv_m) * f;
        vi -= dot(vi, nn) * nn;
    }
    v[i] = (float4)(vi, 0.0f);
    x_out[i] = (float4)(xi + dt * vi, 0.0f);
}
