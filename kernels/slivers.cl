// Scores of the sliver pass's candidate moves (adapt._relax_slivers): one
// work-item per candidate c of node j, over the triangles round the node.
// A triangle's score is its smallest angle in degrees, with the moving
// corner at the candidate, or -1 where it turns against its orientation
// reference (unless it was folded before the pass) or against the summed
// surface normals of its corners; the node's score is its triangles'
// smallest.  float64 in the NumPy reference's order of operations
// (adapt.sliver_scores_reference, np.einsum's sum of three squares
// included), no contraction into fused multiply-adds, so that only the
// arccos may differ, by an ulp.
//
// cand: per candidate and node (C x N) its position and normal, 6 doubles;
// tri: per (node, triangle) pair its 3 corners, their 3 oriented normals
// and the triangle's reference normal, 21 doubles; ints: the moving corner
// (0-2) of each of the P pairs, then 1 per pair where the reference holds,
// then where each node's pairs start (N + 1: node j's run from start[j] to
// start[j + 1]).

#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#pragma OPENCL FP_CONTRACT OFF

inline double sq3(const double3 e)
{
    // np.einsum("...j,...j->...") of three: (x x + z z) + y y
    return (e.x * e.x + e.z * e.z) + e.y * e.y;
}

// np.minimum and np.maximum: NaN wins (fmin and fmax drop it)
inline double nmin(const double a, const double b)
{
    return (isnan(a) || isnan(b)) ? a + b : fmin(a, b);
}

inline double nmax(const double a, const double b)
{
    return (isnan(a) || isnan(b)) ? a + b : fmax(a, b);
}

inline double dot_seq(const double3 a, const double3 b)
{
    // (a * b).sum(axis=-1) of three, in order
    return (a.x * b.x + a.y * b.y) + a.z * b.z;
}

__kernel void sliver_scores(__global const double *restrict cand,
                            __global const double *restrict tri,
                            __global const int *restrict ints,
                            const int n_pairs,
                            const int n_nodes,
                            const int n_cand,
                            __global double *restrict score)
{
    const int g = get_global_id(0);
    if (g >= n_cand * n_nodes)
        return;
    __global const int *corner = ints, *free_ref = ints + n_pairs, *start = ints + 2 * n_pairs;
    const int j = g % n_nodes;
    __global const double *cq = cand + 6 * (size_t)g;
    const double3 q = (double3)(cq[0], cq[1], cq[2]);
    const double3 qn = (double3)(cq[3], cq[4], cq[5]);
    double best = INFINITY;
    for (int p = start[j]; p < start[j + 1]; ++p) {
        __global const double *t = tri + 21 * (size_t)p;
        const int k = corner[p];
        double3 v0 = (double3)(t[0], t[1], t[2]), v1 = (double3)(t[3], t[4], t[5]), v2 = (double3)(t[6], t[7], t[8]);
        double3 n0 = (double3)(t[9], t[10], t[11]), n1 = (double3)(t[12], t[13], t[14]), n2 = (double3)(t[15], t[16], t[17]);
        const double3 r = (double3)(t[18], t[19], t[20]);
        if (k == 0) {
            v0 = q;
            n0 = qn;
        } else if (k == 1) {
            v1 = q;
            n1 = qn;
        } else {
            v2 = q;
            n2 = qn;
        }
        const double3 u = v1 - v0, w = v2 - v0;
        const double3 fn = (double3)(u.y * w.z - u.z * w.y, u.z * w.x - u.x * w.z, u.x * w.y - u.y * w.x);
        // the smallest angle, opposite the shortest edge (adapt._min_angles)
        const double l0 = sq3(v1 - v0), l1 = sq3(v2 - v1), l2 = sq3(v0 - v2);
        const double a = nmin(nmin(l0, l1), l2);
        const double total = (l0 + l1) + l2;
        const double bc = nmax(((l0 * l1 + l1 * l2) + l2 * l0) - a * (total - a), 0.0);
        double c = (total - 2.0 * a) / (2.0 * sqrt(bc));
        c = (isnan(c) || c == INFINITY) ? 1.0 : c;
        c = clamp(c, -1.0, 1.0);
        double s = acos(c) * 57.29577951308232;
        const double3 ns = (n0 + n1) + n2;
        if ((dot_seq(fn, r) <= 0.0 && free_ref[p]) || dot_seq(fn, ns) <= 0.0)
            s = -1.0;
        best = nmin(best, s);
    }
    score[g] = best;
}
