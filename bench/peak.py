"""Probes of what the device can do at best: float32 FMA throughput and read bandwidth.

    measure_peak(shader) -> {"gflops": ..., "gbps": ..., ...}

gflops  float32 GFLOP/s of a kernel that does nothing but fused multiply-adds, an FMA counted
        as 2 flops (the shading benchmark counts flops the same way). Each work-item runs
        CHAINS independent float16 accumulators (x = x * a + b, contracted to one FMA by
        -cl-mad-enable) through an unrolled loop, so the FMA units never wait on a latency;
        the best of CHAINS_TRIED is reported. One count does not fit every CPU: 8 chains are
        16 of AVX-512's 32 registers, but on AVX2 (16 registers, two per float16) they spill
        and measured 101-108 GFLOP/s on a 2-core Zen 3, where 4-6 chains give 188-196.
        The work-group size is fixed at 64, as the shader's is.
gbps    GB/s (1e9 bytes) of a kernel that reads a large float32 buffer (256 MB by default) as
        float16 vectors and sums it; each work-item reads one contiguous chunk (on a CPU device
        the work-items of a group run one after another, so contiguous chunks stream).
        Read-only: no write-allocate traffic.

Each probe is compiled and run once to warm up, then timed `runs` times (wall clock around
enqueue + wait) and the median reported.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import pyopencl as cl

from pyphongcl import spec

LOCAL_SIZE = 64
CHAINS_TRIED = (4, 6, 8)   # independent float16 accumulators per work-item, each timed
UNROLL = 8      # FMA rounds per loop iteration (CHAINS * UNROLL FMAs of 16 lanes per trip)

SOURCE = r"""
#define STEP(x) x = x * a + b;
/* CHAINS (4, 6 or 8, a build option) independent FMA chains of float16; every trip does
 * UNROLL = 8 rounds. a < 1, b > 0: each chain converges to b / (1 - a), never to a
 * subnormal or inf. The unused chains of a smaller count are never touched (folded away). */
#if CHAINS == 4
#define ROUND STEP(x0) STEP(x1) STEP(x2) STEP(x3)
#elif CHAINS == 6
#define ROUND STEP(x0) STEP(x1) STEP(x2) STEP(x3) STEP(x4) STEP(x5)
#else
#define ROUND STEP(x0) STEP(x1) STEP(x2) STEP(x3) STEP(x4) STEP(x5) STEP(x6) STEP(x7)
#endif
__kernel void fma_peak(__global float *out, const float a, const float b, const int trips)
{
    const float s = (float)get_global_id(0) * 1e-6f;
    float16 x0 = (float16)(s), x1 = x0 + 0.1f, x2 = x0 + 0.2f, x3 = x0 + 0.3f;
    float16 x4 = x0 + 0.4f, x5 = x0 + 0.5f, x6 = x0 + 0.6f, x7 = x0 + 0.7f;
    for (int i = 0; i < trips; ++i) {
        ROUND ROUND ROUND ROUND ROUND ROUND ROUND ROUND
    }
#if CHAINS == 4
    float16 t = (x0 + x1) + (x2 + x3);
#elif CHAINS == 6
    float16 t = ((x0 + x1) + (x2 + x3)) + (x4 + x5);
#else
    float16 t = ((x0 + x1) + (x2 + x3)) + ((x4 + x5) + (x6 + x7));
#endif
    float8 h = t.lo + t.hi;
    float4 q = h.lo + h.hi;
    float2 d = q.lo + q.hi;
    out[get_global_id(0)] = d.x + d.y;   /* keeps every chain live */
}

/* Sum `per_item` consecutive float16 vectors starting at get_global_id(0) * per_item, with
 * four accumulators so the adds do not serialise the loads. */
__kernel void read_bw(__global const float16 *in, __global float *out, const int per_item)
{
    __global const float16 *p = in + (size_t)get_global_id(0) * per_item;
    float16 s0 = 0.0f, s1 = 0.0f, s2 = 0.0f, s3 = 0.0f;
    for (int i = 0; i < per_item; i += 4) {
        s0 += p[i]; s1 += p[i + 1]; s2 += p[i + 2]; s3 += p[i + 3];
    }
    float16 t = (s0 + s1) + (s2 + s3);
    float8 h = t.lo + t.hi;
    float4 q = h.lo + h.hi;
    float2 d = q.lo + q.hi;
    out[get_global_id(0)] = d.x + d.y;
}
"""


def build_options(chains=None):
    """The shader's fast-mode options (mad so that x * a + b becomes one FMA) and CHAINS."""
    return list(spec.options("fast") if chains is None else
                spec.options("fast", CHAINS=int(chains)))


def _median_time(run, runs):
    run()  # warm-up (first run also pays for thread start-up and page faults)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure_fma(context, queue, groups=None, trips=16384, runs=5):
    """float32 FMA GFLOP/s (FMA = 2 flops): the best over CHAINS_TRIED. groups: work-groups of
    64 (default 4 per compute unit); trips: loop trips per work-item (8 chains: 64 float16
    FMAs each; fewer chains run proportionally more trips, the same FMAs in all)."""
    if groups is None:
        groups = 4 * max(queue.device.max_compute_units, 1)
    items = groups * LOCAL_SIZE
    out = cl.Buffer(context, cl.mem_flags.WRITE_ONLY, items * 4)
    best = None
    for chains in CHAINS_TRIED:
        prg = cl.Program(context, SOURCE).build(options=build_options(chains))
        kernel = cl.Kernel(prg, "fma_peak")
        n = trips * max(CHAINS_TRIED) // chains
        kernel.set_args(out, np.float32(0.999), np.float32(0.001), np.int32(n))

        def run():
            cl.enqueue_nd_range_kernel(queue, kernel, (items,), (LOCAL_SIZE,)).wait()

        seconds = _median_time(run, runs)
        flops = items * n * UNROLL * chains * 16 * 2
        if best is None or flops / seconds > best["fma_flops"] / best["fma_seconds"]:
            best = {"gflops": flops / seconds / 1e9, "fma_seconds": seconds,
                    "fma_flops": flops, "fma_work_items": items, "fma_trips": n,
                    "fma_chains": chains}
    return best


def measure_bandwidth(context, queue, megabytes=256, per_item=1024, runs=5):
    """Read bandwidth in GB/s (1e9 bytes/s) over a `megabytes` MB float32 buffer."""
    prg = cl.Program(context, SOURCE).build(options=build_options())
    kernel = cl.Kernel(prg, "read_bw")
    vec_bytes = 64
    items = max(LOCAL_SIZE, (megabytes * 10**6 // vec_bytes // per_item)
                // LOCAL_SIZE * LOCAL_SIZE)
    nbytes = items * per_item * vec_bytes
    host = np.ones(nbytes // 4, dtype=np.float32)
    mf = cl.mem_flags
    buf = cl.Buffer(context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=host)
    del host
    out = cl.Buffer(context, mf.WRITE_ONLY, items * 4)
    kernel.set_args(buf, out, np.int32(per_item))

    def run():
        cl.enqueue_nd_range_kernel(queue, kernel, (items,), (LOCAL_SIZE,)).wait()

    seconds = _median_time(run, runs)
    check = np.empty(items, np.float32)
    cl.enqueue_copy(queue, check, out, is_blocking=True)
    if not np.all(check == per_item * 16):
        raise RuntimeError("bandwidth probe: wrong sums (kernel miscompiled?)")
    buf.release()
    return {"gbps": nbytes / seconds / 1e9, "bw_seconds": seconds, "bw_bytes": nbytes}


def measure_peak(shader, quick=False, runs=5):
    """{"gflops": float32 FMA peak GFLOP/s, "gbps": read bandwidth GB/s, ...details} of the
    shader's device. quick: fewer and shorter runs (about 0.5 s in all on a 2-core CPU)."""
    ctx, queue = shader.context, shader.queue
    result = {}
    result.update(measure_fma(ctx, queue, trips=4096 if quick else 16384,
                              runs=3 if quick else runs))
    result.update(measure_bandwidth(ctx, queue, megabytes=256, runs=3 if quick else runs))
    return result


if __name__ == "__main__":
    import pyphongcl as pp

    r = measure_peak(pp.Shader())
    print(f"float32 FMA peak {r['gflops']:.1f} GFLOP/s, read bandwidth {r['gbps']:.1f} GB/s")
