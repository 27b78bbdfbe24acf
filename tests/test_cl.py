"""pyphongcl/_cl.py: memoised programs, kernels bound by name, local sizes from the limits,
pooled per-frame buffers."""

import re
import types

import numpy as np
import pyopencl as cl
import pytest

from pyphongcl import _cl
from pyphongcl.spec import ProgramSpec

from conftest import random_gbuffer, random_lights, random_materials

SOURCE = """
__kernel void scale(__global float *x, const float by, const int n /* count */,
                    __global const int *unused)
{
    const int i = get_global_id(0);
    if (i < n) x[i] *= by;
}
"""


def test_signatures_are_read_from_the_source():
    sig = _cl.signatures(SOURCE)["scale"]
    assert [p[0] for p in sig] == ["x", "by", "n", "unused"]
    assert [p[1] for p in sig] == [True, False, False, True]
    assert sig[1][2] is np.float32 and sig[2][2] is np.int32


def test_arguments_are_bound_by_name_and_checked(shader):
    ctx, q = shader.context, shader.queue
    k = _cl.kernel(ctx, ProgramSpec("test_scale", text=SOURCE), "scale")
    host = np.arange(100, dtype=np.float32)
    buf = cl.Buffer(ctx, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=host)
    # python scalars become the declared types; the global size is rounded to the local size
    k(q, 100, x=buf, by=2.0, n=100, unused=_cl.dummy(ctx)).wait()
    out = np.empty_like(host)
    cl.enqueue_copy(q, out, buf)
    np.testing.assert_array_equal(out, 2 * host)
    with pytest.raises(TypeError, match=r"missing argument\(s\) \['n'\]"):
        k(q, 100, x=buf, by=2.0, unused=buf)
    with pytest.raises(TypeError, match=r"unknown argument\(s\) \['count'\]"):
        k(q, 100, x=buf, by=2.0, n=100, count=3, unused=buf)
    with pytest.raises(TypeError, match="argument x is a buffer"):
        k(q, 100, x=host, by=2.0, n=100, unused=buf)


def test_programs_and_kernels_are_memoised(shader):
    ctx = shader.context
    t, t1 = ProgramSpec("t", text=SOURCE), ProgramSpec("t", (("X", 1),), text=SOURCE)
    assert _cl.program(ctx, t) is _cl.program(ctx, ProgramSpec("t", text=SOURCE))
    assert _cl.kernel(ctx, t, "scale") is _cl.kernel(ctx, t, "scale")
    assert _cl.program(ctx, t1) is not _cl.program(ctx, t)


def test_build_errors_name_the_source_and_options(shader):
    with pytest.raises(RuntimeError, match="building kernels/broken.cl with -DOOPS"):
        _cl.program(shader.context, ProgramSpec("broken.cl", (("OOPS", None),),
                                                text="__kernel void f( {"))


def test_local_size_respects_device_and_kernel_limits(shader):
    k = _cl.kernel(shader.context, ProgramSpec("t", text=SOURCE), "scale")._kernel
    dev = shader.device
    assert _cl.local_size(k, dev) == min(_cl.PREFERRED_LOCAL_SIZE, dev.max_work_item_sizes[0])
    small = types.SimpleNamespace(max_work_group_size=1024, max_work_item_sizes=[32, 1, 1])
    fake_kernel = types.SimpleNamespace(get_work_group_info=lambda what, d: 4096)
    assert _cl.local_size(fake_kernel, small) == 32
    odd = types.SimpleNamespace(max_work_group_size=48, max_work_item_sizes=[1024, 1, 1])
    assert _cl.local_size(fake_kernel, odd) == 32   # a power of two within the limit
    tight = types.SimpleNamespace(get_work_group_info=lambda what, d: 24)
    assert _cl.local_size(tight, small) == 16


def test_a_frame_after_the_first_allocates_nothing_new(shader):
    rng = np.random.default_rng(11)
    dev = shader.upload(random_gbuffer(rng))
    mats = random_materials(rng, 1)
    pool = _cl.buffers(shader.context)
    ranged = pp_ranged(rng)
    for culling in (False, True):
        shader.shade(dev, mats, random_lights(rng, 4, 2) + [ranged], culling=culling)
        before = pool.blocks
        created = []
        real_init = cl.Buffer.__init__

        def counting_init(self, *a, **k):
            created.append(1)
            real_init(self, *a, **k)

        cl.Buffer.__init__ = counting_init
        try:
            for _ in range(3):
                shader.shade(dev, mats, random_lights(rng, 4, 2) + [ranged], culling=culling)
        finally:
            cl.Buffer.__init__ = real_init
        assert pool.blocks == before, f"culling={culling}: frames allocated new buffers"
        assert created == [], f"culling={culling}: frames made {len(created)} cl.Buffer(s)"


def pp_ranged(rng):
    import pyphongcl as pp

    pos = rng.uniform(-3, 3, (40, 3))
    return pp.PointLights(pos, rng.uniform(0, 0.05, (40, 3)), range=2.0, falloff="linear")


def test_group_counters_scratch_fits_every_local_size():
    """kernels/group_counters.h sizes its local scratch for GROUP_MAX work-items; the local
    sizes _cl picks never exceed PREFERRED_LOCAL_SIZE."""
    text = (_cl.kernel_dir() / "group_counters.h").read_text()
    group_max = int(re.search(r"#define GROUP_MAX (\d+)", text).group(1))
    assert _cl.PREFERRED_LOCAL_SIZE <= group_max
