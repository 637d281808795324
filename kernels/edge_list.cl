// The point neighbourhood graph's undirected edges (surface.graph_edge_list)
// from its directed ones, without sorting all n k of them.  Work-item i owns
// the edges {i, j}, j > i, that it lists, in ascending j (each at its rank);
// an edge it lists to a j < i is j's, unless j does not list it back.
//
// nb[i * k + c] is point i's c-th neighbour, ok[i * k + c] whether that edge
// stands, dist[i * k + c] its length (float32 of the float64 distances: a
// strict order between two of them holds in float64 too) and dk[i] point
// i's k-th distance.  The neighbours are the exact k nearest, and ok is
// symmetric where both ends list an edge (graph_edges.cl's test is).
// fwd[i * k + t]: the j that i owns, ascending, then n.  back[i * k + c]: j
// where {j, i} is i's all the same (j < i, and j does not list i), else n.

#define EDGE_LIST_MAX_K 64

__kernel void edge_list(__global const int *restrict nb,
                        __global const uchar *restrict ok,
                        __global const float *restrict dist,
                        __global const float *restrict dk,
                        const int n,
                        const int k,
                        __global int *restrict fwd,
                        __global int *restrict back)
{
    const int i = get_global_id(0);
    if (i >= n)
        return;
    const size_t row = (size_t)i * k;
    // owned neighbours (j > i), n for the others; each goes to its rank
    int own[EDGE_LIST_MAX_K];
    int m = 0;
    for (int c = 0; c < k; ++c) {
        const int j = nb[row + c];
        own[c] = (ok[row + c] && j > i) ? j : n;
        m += own[c] < n;
    }
    for (int c = 0; c < k; ++c) {
        const int j = own[c];
        int r = 0;
        for (int d = 0; d < k; ++d)
            r += own[d] < j;
        if (j < n)
            fwd[row + r] = j;
    }
    for (int t = m; t < k; ++t)
        fwd[row + t] = n;
    for (int c = 0; c < k; ++c) {
        const int j = nb[row + c];
        int b = n;
        if (ok[row + c] && j < i) {
            // j lists i where i is nearer j than j's k-th neighbour; only a
            // tie needs j's row (a scan of it is a cache miss, four in five
            // of the kernel's time at 10^6 points)
            const float dij = dist[row + c], djk = dk[j];
            int listed = dij < djk;
            if (dij == djk || dij == 0.0f) {
                // (0: a duplicate point may stand in j's row for j itself)
                const size_t rj = (size_t)j * k;
                listed = 0;
                for (int d = 0; d < k; ++d)
                    listed |= nb[rj + d] == i;
            }
            if (!listed)
                b = j;
        }
        back[row + c] = b;
    }
}
