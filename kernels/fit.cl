// Weighted local quadric fits at query points (surface.PointSurface._fit),
// one work-item per query over its candidate neighbours.
//
// nb[i * cols + j] is the j-th nearest input point of query i (-1: not a
// candidate, e.g. of a patch not allowed).  Candidates across a thin part
// from the nearest one are dropped (offset along both normals by more than
// cut of their distance to it) unless fewer than 6 would stay; the first m
// left, nearest first, are fitted.  With h their median distance to the
// query, weights exp(-(d / 1.5 h)^2) give the weighted centre mu and
// covariance, whose eigenvectors are the frame (e1 largest, nrm smallest);
// z = a u^2 + b uv + c v^2 + d u + e v + f is fitted by weighted least
// squares (damped by 1e-6 of the normal matrix's mean diagonal, as the
// NumPy reference: solved in units of h, so that float32 holds a fit 10^-3
// across, with the damping scaled to match), and rho is the farthest
// fitted point from mu in the plane.  A
// quadric that leaves its disc by more than rho is replaced by the plane.
// fit[i * 19 + ...] = mu, e1, e2, nrm, a..f, rho.  Coordinates come centred
// on the cloud, so float32 keeps about 1e-7 of the object's size.

#define MAXM 32

static void jacobi3(float A[3][3], float V[3][3])
{
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
            V[r][c] = r == c ? 1.0f : 0.0f;
    for (int sweep = 0; sweep < 10; ++sweep) {
        const float off = fabs(A[0][1]) + fabs(A[0][2]) + fabs(A[1][2]);
        const float tr = fabs(A[0][0]) + fabs(A[1][1]) + fabs(A[2][2]);
        if (off <= 1e-7f * tr || off == 0.0f)
            break;
        for (int p = 0; p < 2; ++p) {
            for (int q = p + 1; q < 3; ++q) {
                const float apq = A[p][q];
                if (apq == 0.0f)
                    continue;
                const float theta = 0.5f * (A[q][q] - A[p][p]) / apq;
                const float t = sign(theta) / (fabs(theta) + sqrt(theta * theta + 1.0f)) + (theta == 0.0f ? 1.0f : 0.0f);
                const float c = rsqrt(t * t + 1.0f), s = t * c;
                for (int k = 0; k < 3; ++k) {
                    const float akp = A[k][p], akq = A[k][q];
                    A[k][p] = c * akp - s * akq;
                    A[k][q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; ++k) {
                    const float apk = A[p][k], aqk = A[q][k];
                    A[p][k] = c * apk - s * aqk;
                    A[q][k] = s * apk + c * aqk;
                }
                for (int k = 0; k < 3; ++k) {
                    const float vkp = V[k][p], vkq = V[k][q];
                    V[k][p] = c * vkp - s * vkq;
                    V[k][q] = s * vkp + c * vkq;
                }
            }
        }
    }
}

__kernel void fit_quadrics(__global const float4 *restrict x,
                           __global const float4 *restrict nrm,
                           __global const float4 *restrict q,
                           __global const int *restrict nb,
                           const int nq,
                           const int cols,
                           const int m,
                           const float cut,
                           __global float *restrict fit)
{
    const int i = get_global_id(0);
    if (i >= nq)
        return;
    __global const int *row = nb + (size_t)i * cols;
    const float3 qi = q[i].xyz;
    int ref = -1, nvalid = 0;
    for (int j = 0; j < cols; ++j)
        if (row[j] >= 0) {
            if (ref < 0)
                ref = row[j];
            ++nvalid;
        }
    __global float *out = fit + (size_t)i * 19;
    if (ref < 0) {
        for (int t = 0; t < 19; ++t)
            out[t] = NAN;
        return;
    }
    // the one-sheet test against the nearest candidate
    const float3 pr = x[ref].xyz, nr = nrm[ref].xyz;
    int keep_all = 0;
    {
        int kept = 0;
        for (int j = 0; j < cols; ++j) {
            const int p = row[j];
            if (p < 0)
                continue;
            const float3 d = x[p].xyz - pr;
            const float ln = length(d);
            if (!(fabs(dot(d, nr)) > cut * ln && fabs(dot(d, nrm[p].xyz)) > cut * ln))
                ++kept;
        }
        keep_all = kept < 6;
    }
    int idx[MAXM];
    float dd[MAXM];
    int c = 0;
    for (int j = 0; j < cols && c < m; ++j) {
        const int p = row[j];
        if (p < 0)
            continue;
        const float3 pp = x[p].xyz;
        if (!keep_all) {
            const float3 d = pp - pr;
            const float ln = length(d);
            if (fabs(dot(d, nr)) > cut * ln && fabs(dot(d, nrm[p].xyz)) > cut * ln)
                continue;
        }
        idx[c] = p;
        dd[c] = distance(pp, qi);
        ++c;
    }
    // median distance (insertion sort of at most MAXM values)
    float srt[MAXM];
    for (int j = 0; j < c; ++j) {
        float v = dd[j];
        int k = j - 1;
        while (k >= 0 && srt[k] > v) {
            srt[k + 1] = srt[k];
            --k;
        }
        srt[k + 1] = v;
    }
    const float h = ((c & 1) ? srt[c / 2] : 0.5f * (srt[c / 2 - 1] + srt[c / 2])) + 1e-30f;
    float w[MAXM];
    float wsum = 0.0f;
    for (int j = 0; j < c; ++j) {
        const float r = dd[j] / (1.5f * h);
        w[j] = exp(-r * r);
        wsum += w[j];
    }
    float3 mu = (float3)(0.0f);
    for (int j = 0; j < c; ++j) {
        w[j] /= wsum;
        mu += w[j] * x[idx[j]].xyz;
    }
    float C[3][3] = {{0.0f}};
    for (int j = 0; j < c; ++j) {
        const float3 d = x[idx[j]].xyz - mu;
        const float dv[3] = {d.x, d.y, d.z};
        for (int r = 0; r < 3; ++r)
            for (int s = r; s < 3; ++s)
                C[r][s] += w[j] * dv[r] * dv[s];
    }
    C[1][0] = C[0][1];
    C[2][0] = C[0][2];
    C[2][1] = C[1][2];
    float V[3][3];
    jacobi3(C, V);
    // order: largest (e1), middle (e2), smallest (nrm)
    int o0 = 0, o1 = 1, o2 = 2, t;
    if (C[o0][o0] < C[o1][o1]) { t = o0; o0 = o1; o1 = t; }
    if (C[o1][o1] < C[o2][o2]) { t = o1; o1 = o2; o2 = t; }
    if (C[o0][o0] < C[o1][o1]) { t = o0; o0 = o1; o1 = t; }
    const float3 e1 = (float3)(V[0][o0], V[1][o0], V[2][o0]);
    const float3 e2 = (float3)(V[0][o1], V[1][o1], V[2][o1]);
    const float3 nn = (float3)(V[0][o2], V[1][o2], V[2][o2]);
    // normal equations in units of h
    float M[6][6] = {{0.0f}};
    float rhs[6] = {0.0f};
    float rho2 = 0.0f, tr_unscaled = 0.0f;
    for (int j = 0; j < c; ++j) {
        const float3 d = x[idx[j]].xyz - mu;
        const float u = dot(d, e1), v = dot(d, e2), z = dot(d, nn);
        rho2 = fmax(rho2, u * u + v * v);
        tr_unscaled += w[j] * (u * u * u * u + u * u * v * v + v * v * v * v + u * u + v * v + 1.0f);
        const float us = u / h, vs = v / h, zs = z / h;
        const float A[6] = {us * us, us * vs, vs * vs, us, vs, 1.0f};
        for (int r = 0; r < 6; ++r) {
            const float wa = w[j] * A[r];
            rhs[r] += wa * zs;
            for (int s = r; s < 6; ++s)
                M[r][s] += wa * A[s];
        }
    }
    // the reference damps its unscaled matrix by lambda = 1e-6 x its mean
    // diagonal; in units of h that is lambda x (h^-4, h^-4, h^-4, h^-2, h^-2, 1)
    const float ih2 = 1.0f / (h * h);
    const float lam = 1e-6f * tr_unscaled / 6.0f;
    const float damp[6] = {lam * ih2 * ih2, lam * ih2 * ih2, lam * ih2 * ih2, lam * ih2, lam * ih2, lam};
    for (int r = 0; r < 6; ++r) {
        M[r][r] += damp[r];
        for (int s = 0; s < r; ++s)
            M[r][s] = M[s][r];
    }
    // Gaussian elimination with partial pivoting
    for (int col = 0; col < 6; ++col) {
        int piv = col;
        for (int r = col + 1; r < 6; ++r)
            if (fabs(M[r][col]) > fabs(M[piv][col]))
                piv = r;
        if (piv != col) {
            for (int s = 0; s < 6; ++s) {
                const float tmp = M[col][s];
                M[col][s] = M[piv][s];
                M[piv][s] = tmp;
            }
            const float tmp = rhs[col];
            rhs[col] = rhs[piv];
            rhs[piv] = tmp;
        }
        const float dg = M[col][col];
        for (int r = col + 1; r < 6; ++r) {
            const float f = M[r][col] / dg;
            for (int s = col; s < 6; ++s)
                M[r][s] -= f * M[col][s];
            rhs[r] -= f * rhs[col];
        }
    }
    float cf[6];
    for (int r = 5; r >= 0; --r) {
        float s = rhs[r];
        for (int k = r + 1; k < 6; ++k)
            s -= M[r][k] * cf[k];
        cf[r] = s / M[r][r];
    }
    // back from units of h: z = h zs, u = h us
    cf[0] /= h;
    cf[1] /= h;
    cf[2] /= h;
    cf[5] *= h;
    const float rho = sqrt(rho2);
    const float reach = ((fabs(cf[0]) + fabs(cf[1]) + fabs(cf[2])) * rho + fabs(cf[3]) + fabs(cf[4])) * rho + fabs(cf[5]);
    if (reach > rho)
        for (int r = 0; r < 6; ++r)
            cf[r] = 0.0f;
    const float vals[19] = {mu.x, mu.y, mu.z, e1.x, e1.y, e1.z, e2.x, e2.y, e2.z, nn.x, nn.y, nn.z,
                            cf[0], cf[1], cf[2], cf[3], cf[4], cf[5], rho};
    for (int k = 0; k < 19; ++k)
        out[k] = vals[k];
}
