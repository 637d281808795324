// Surface variation of each point's neighbourhood (surface.local_normals):
// the smallest eigenvalue of the covariance of its k nearest neighbours
// nb[i * k .. i * k + k - 1] over the sum of all three, one work-item per
// point.  Near 0 on one sheet; high where the neighbours reach a thin
// part's other side, or span a crease.  Offsets are taken from the point
// itself (coordinates centred on the cloud) so that float32 keeps them.
// The eigenvalue is the closed form for a symmetric 3 x 3 matrix.

__kernel void sheet_variation(__global const float4 *restrict x,
                              __global const int *restrict nb,
                              const int n,
                              const int k,
                              __global float *restrict out)
{
    const int i = get_global_id(0);
    if (i >= n)
        return;
    const float3 xi = x[i].xyz;
    float3 s = (float3)(0.0f);
    float sxx = 0.0f, syy = 0.0f, szz = 0.0f, sxy = 0.0f, sxz = 0.0f, syz = 0.0f;
    for (int j = 0; j < k; ++j) {
        const float3 d = x[nb[(size_t)i * k + j]].xyz - xi;
        s += d;
        sxx += d.x * d.x;
        syy += d.y * d.y;
        szz += d.z * d.z;
        sxy += d.x * d.y;
        sxz += d.x * d.z;
        syz += d.y * d.z;
    }
    const float inv = 1.0f / (float)k;
    const float3 m = s * inv;
    const float a00 = sxx - k * m.x * m.x, a11 = syy - k * m.y * m.y, a22 = szz - k * m.z * m.z;
    const float a01 = sxy - k * m.x * m.y, a02 = sxz - k * m.x * m.z, a12 = syz - k * m.y * m.z;
    const float q = (a00 + a11 + a22) / 3.0f;
    const float b00 = a00 - q, b11 = a11 - q, b22 = a22 - q;
    const float p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0f * (a01 * a01 + a02 * a02 + a12 * a12);
    const float p = sqrt(p2 / 6.0f);
    float smallest = q;
    if (p > 0.0f) {
        const float det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)) / (p * p * p);
        const float phi = acos(clamp(0.5f * det, -1.0f, 1.0f)) / 3.0f;
        smallest = q + 2.0f * p * cos(phi + 2.0943951f);
    }
    out[i] = q > 0.0f ? fmax(smallest, 0.0f) / (3.0f * q) : 0.0f;
}
