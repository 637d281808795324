// Re-projection of mesh nodes onto the sampled surface (paper Fig. 5), on
// the device so that adaptation steps never leave it.
//
// Each node carries the local quadric fitted at its nearest input sample
// (19 floats: centre mu, frame e1, e2, nrm, coefficients of
// z = a u^2 + b uv + c v^2 + d u + e v + f, and the fit's radius rho); the
// node is moved perpendicularly to the fit plane onto the quadric, and its
// unit normal is the quadric's, turned to the side of its previous normal.
// Beyond rho the quadric is held at its value on that circle, level along
// the way out (never extrapolated: see PointSurface._evaluate).  Fixed nodes keep
// their place.  disp[disp_offset + i] receives node i's move in this step.

__kernel void project_nodes(__global const float4 *restrict q,
                            __global const float *restrict fit,
                            __global const float4 *restrict x_prev,
                            __global const float4 *restrict n_prev,
                            __global const int *restrict fixed,
                            const int n,
                            __global float4 *restrict x_out,
                            __global float4 *restrict n_out,
                            __global float *restrict disp,
                            const int disp_offset)
{
    // straight-line code, no early return: PoCL then runs the work-items of
    // a group in vector lanes (bunny, K = 1,500: 330-376 -> 150-175 us a
    // launch, 449,500 nodes 19.6-22.3 -> 11.3 ms); a padded work-item
    // computes node n - 1 and writes nothing
    const int i0 = get_global_id(0);
    const int i = min(i0, n - 1);
    const float3 xp = x_prev[i].xyz;
    const float3 np_ = n_prev[i].xyz;
    __global const float *t = fit + 19 * (size_t)i;
    const float3 mu = (float3)(t[0], t[1], t[2]);
    const float3 e1 = (float3)(t[3], t[4], t[5]);
    const float3 e2 = (float3)(t[6], t[7], t[8]);
    const float3 nr = (float3)(t[9], t[10], t[11]);
    const float a = t[12], b = t[13], c = t[14], d = t[15], e = t[16], f = t[17];
    const float rho = t[18];
    const float3 dq = q[i].xyz - mu;
    const float u = dot(dq, e1), v = dot(dq, e2);
    const float s = sqrt(u * u + v * v);
    const int out = s > rho;
    const float shrink = out ? rho / fmax(s, 1e-30f) : 1.0f;
    const float uc = u * shrink, vc = v * shrink;
    const float z = a * uc * uc + b * uc * vc + c * vc * vc + d * uc + e * vc + f;
    float gu = 2.0f * a * uc + b * vc + d, gv = b * uc + 2.0f * c * vc + e;
    // beyond rho: the gradient's radial part dropped (level on the way out)
    const float ir = out ? 1.0f / fmax(rho, 1e-30f) : 0.0f;
    const float ru = uc * ir, rv = vc * ir;
    const float g = gu * ru + gv * rv;
    gu -= g * ru;
    gv -= g * rv;
    float3 nn = nr - gu * e1 - gv * e2;
    nn *= rsqrt(dot(nn, nn));
    nn = dot(nn, np_) < 0.0f ? -nn : nn;
    const float3 p = mu + u * e1 + v * e2 + z * nr;
    const int fx = fixed[i];
    if (i0 < n) {
        x_out[i] = (float4)(fx ? xp : p, 0.0f);
        n_out[i] = (float4)(fx ? np_ : nn, 0.0f);
        disp[disp_offset + i] = fx ? 0.0f : length(p - xp);
    }
}
