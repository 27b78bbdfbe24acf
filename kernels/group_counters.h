/* Race-free check counters (layout.h CNT_*) for the per-pixel kernels of gbuffer.cl and
 * raster.cl: each work-item's findings are reduced over its work-group in local memory, and one
 * work-item per group adds them to the global counters with atomics (only where the group has
 * something to add). Nothing reads the counters on the device while a kernel writes them.
 *
 * Why not a plain write or a per-pixel atomic: a flag written by every work-item, or a counter
 * read with a plain load before its atomic_max, is a data race under the OpenCL memory model
 * (Oclgrind's race detector, .ci/portability, reports it); and a per-pixel atomic on one
 * address bounces its cache line between the cores of a CPU device.
 *
 * Every work-item of the group must call group_counters (it holds a barrier): kernels using
 * it do not return before the call. Local sizes never exceed GROUP_MAX: pyphongcl/_cl.py picks
 * at most PREFERRED_LOCAL_SIZE (64; tests/test_cl.py checks the two agree).
 */
#ifndef PYPHONGCL_GROUP_COUNTERS_H
#define PYPHONGCL_GROUP_COUNTERS_H

#ifndef GROUP_MAX
#define GROUP_MAX 64
#endif

/* the local scratch a kernel declares (at kernel scope, as OpenCL C requires) and passes */
#define GROUP_COUNTERS_SCRATCH(name) __local int name[4 * GROUP_MAX]

/* counters[CNT_NONFINITE] += nonfinite, counters[CNT_NEGATIVE] += negative (sums),
 * counters[CNT_ANY] |= any (0/1: a max), counters[CNT_MAX_ID] = max(., max_id) over the group.
 * The host zeroes the counters, so -1 / 0 are the neutral values. */
static inline void group_counters(__local int *scratch, const int nonfinite, const int negative,
                                  const int any, const int max_id, __global int *counters)
{
    const int lid = (int)get_local_id(0), n = (int)get_local_size(0);
    scratch[lid] = nonfinite;
    scratch[GROUP_MAX + lid] = negative;
    scratch[2 * GROUP_MAX + lid] = any;
    scratch[3 * GROUP_MAX + lid] = max_id;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid == 0) {
        int s0 = 0, s1 = 0, a = 0, m = -1;
        for (int i = 0; i < n; ++i) {
            s0 += scratch[i];
            s1 += scratch[GROUP_MAX + i];
            a |= scratch[2 * GROUP_MAX + i];
            m = max(m, scratch[3 * GROUP_MAX + i]);
        }
        if (s0) atomic_add(&counters[CNT_NONFINITE], s0);
        if (s1) atomic_add(&counters[CNT_NEGATIVE], s1);
        if (a) atomic_or(&counters[CNT_ANY], 1);
        if (m > 0) atomic_max(&counters[CNT_MAX_ID], m);
    }
}

#endif
