// The point neighbourhood graph's edge test (surface.PointSurface), one
// work-item per point over its k nearest neighbours.
//
// An edge that runs along both end points' normals (offset along each by
// more than tangent_cut of its length) crosses a thin part, and so does one
// offset by more than steep_min along both whose squared offsets sum to
// over 1: a chord across a crease of 90 degrees between the normals sums to
// 1, so it leaves the two tangent planes more steeply than any chord over
// such a crease (a groove of the fandisk, the edge 0.46 and 0.95 of its
// length along the normals, made a handle).  One longer than
// length_cut x the smaller of the two points' sample spacings bridges a gap.
// ok[i * k + j] is 1 where the edge from point i to its j-th neighbour
// nb[i * k + j] (at distance dist[i * k + j]) is neither.  Coordinates are
// centred on the cloud, so float32 keeps the offsets to about 1e-7 of the
// object's size.

__kernel void graph_edges(__global const float4 *restrict x,
                          __global const float4 *restrict nrm,
                          __global const int *restrict nb,
                          __global const float *restrict dist,
                          __global const float *restrict spacing,
                          const int n,
                          const int k,
                          const float tangent_cut,
                          const float length_cut,
                          const float steep_min,
                          __global uchar *restrict ok)
{
    const int i = get_global_id(0);
    if (i >= n)
        return;
    const float3 xi = x[i].xyz, ni = nrm[i].xyz;
    const float si = spacing[i];
    for (int j = 0; j < k; ++j) {
        const size_t s = (size_t)i * k + j;
        const int m = nb[s];
        const float3 d = x[m].xyz - xi;
        const float ln = fmax(dist[s], 1e-30f);
        const float dp = dot(d, ni), dq = dot(d, nrm[m].xyz);
        const float lo = fmin(fabs(dp), fabs(dq)) / ln, hi = fmax(fabs(dp), fabs(dq)) / ln;
        const int across = lo > tangent_cut || (lo > steep_min && lo * lo + hi * hi > 1.0f);
        const int bridge = ln > length_cut * fmin(si, spacing[m]);
        ok[s] = !(across || bridge);
    }
}
