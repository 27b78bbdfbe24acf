"""pyphongcl/layout.py: the one source of the packed layouts, and kernels/layout.h made from it."""

import re

import numpy as np
import pytest

from pyphongcl import _cl, layout


def test_generated_header_is_current():
    text = (_cl.kernel_dir() / "layout.h").read_text()
    assert text == layout.header_text(), "kernels/layout.h is stale: python -m pyphongcl.layout --write"


@pytest.mark.parametrize("rows", layout.LAYOUTS, ids=lambda r: r.name)
def test_fields_tile_the_rows(rows):
    covered = np.zeros(rows.size, int)
    for field, _ in rows.fields:
        covered[rows.rows(field)] += 1
    assert np.all(covered == 1)


def test_pack_by_name():
    out = layout.POINT_LIGHTS.pack(2, pos=[[1, 2, 3], [4, 5, 6]], intensity=0.5)
    assert out.shape == (6, 2)
    np.testing.assert_array_equal(out[layout.POINT_LIGHTS.rows("pos")], [[1, 4], [2, 5], [3, 6]])
    np.testing.assert_array_equal(out[layout.POINT_LIGHTS.rows("intensity")], 0.5)
    with pytest.raises(TypeError, match="missing.*intensity"):
        layout.POINT_LIGHTS.pack(2, pos=np.zeros((2, 3)))
    with pytest.raises(TypeError, match="unknown.*colour"):
        layout.POINT_LIGHTS.pack(2, pos=np.zeros((2, 3)), intensity=1, colour=1)
    with pytest.raises(ValueError, match="pos has shape"):
        layout.POINT_LIGHTS.pack(2, pos=np.zeros((3, 3)), intensity=1)


def test_pixel_plane_offsets_follow_the_packing_order():
    bits = layout.PIXEL_BITS["diffuse"] | layout.PIXEL_BITS["shininess"]
    assert layout.pixel_plane_offsets(bits) == {"diffuse": 0, "shininess": 3}
    assert layout.pixel_plane_offsets(15) == {"ambient": 0, "diffuse": 3, "specular": 6,
                                              "shininess": 9}


# packed arrays the kernels read: any index into them must be a layout.h name, not a number
_PACKED = ("uniforms", "material_table", "point_lights", "dir_lights", "ranged_lights",
           "counters", "cam")


@pytest.mark.parametrize("name", ["phong.cl", "cull.cl", "gbuffer.cl", "raster/visibility.cl",
                                  "raster/shadow_depth.cl", "raster/triangle.h"])
def test_kernels_index_packed_arrays_by_name(name):
    text = (_cl.kernel_dir() / name).read_text()
    code = re.sub(r"/\*.*?\*/|//[^\n]*", " ", text, flags=re.S)
    bare = re.findall(r"\b(%s)\[\s*\d" % "|".join(_PACKED), code)
    bare += re.findall(r"\b(RL|PL|DL|FIELD\(\w+)\s*[(,]\s*\d", code)
    assert not bare, f"{name}: packed arrays indexed by bare numbers: {bare}"


def test_shadow_lights_hold_the_ranged_rows():
    """SHADOW_LIGHTS is derived from RANGED_LIGHTS: the same fields, in order, from SL_RANGED
    (kernels/shadow.h reads them with the RL_* offsets)."""
    start = layout.SHADOW_RANGED_ROW
    for field, width in layout.RANGED_LIGHTS.fields:
        assert layout.SHADOW_LIGHTS.offset[field] == start + layout.RANGED_LIGHTS.offset[field]
        assert dict(layout.SHADOW_LIGHTS.fields)[field] == width
    assert "#define SL_RANGED %d" % start in layout.header_text()


@pytest.mark.parametrize("real", [np.float32, np.float64], ids=["float", "double"])
@pytest.mark.parametrize("st", layout.STRUCTS, ids=lambda s: s.name)
def test_struct_records_match_the_device_layout(shader, real, st):
    """The numpy record of each layout.Struct has the size and field offsets the OpenCL
    compiler gives its C struct."""
    import pyopencl as cl

    if real == np.float64 and not shader.has_fp64:
        pytest.skip("no cl_khr_fp64")
    fields = [f for f, _, _ in st.fields]
    body = "".join(f"out[{i + 1}] = (int)((char *)&s.{f} - (char *)&s);\n"
                   for i, f in enumerate(fields))
    src = ('#include "real.h"\n#include "layout.h"\n'
           f"__kernel void probe(__global int *out) {{ {st.ctype} s;\n"
           f"out[0] = (int)sizeof({st.ctype});\n{body}}}\n")
    opts = ("-DPRECISION_FLOAT64",) if real == np.float64 else ()
    prg = cl.Program(shader.context, src).build(
        options=list(opts) + ["-I", str(_cl.kernel_dir())])
    out = np.zeros(len(fields) + 1, np.int32)
    buf = cl.Buffer(shader.context, cl.mem_flags.WRITE_ONLY, out.nbytes)
    prg.probe(shader.queue, (1,), None, buf)
    cl.enqueue_copy(shader.queue, out, buf)
    dt = st.dtype(real)
    assert out[0] == dt.itemsize
    assert list(out[1:]) == [dt.fields[f][1] for f in fields]


def test_struct_pack_by_name():
    rec = layout.SHADE_UNIFORMS.pack(np.float32, **{f: 1 for f, _, _ in layout.SHADE_UNIFORMS.fields})
    assert rec.shape == (1,) and rec["ambient"].shape == (1, 3)
    with pytest.raises(TypeError, match="missing"):
        layout.CULL_LEVEL.pack(np.float32, n_tiles=1)


_PARAM_LIMITS = ("phong.cl", "cull.cl", "gbuffer.cl", "encode.cl")


@pytest.mark.parametrize("name", _PARAM_LIMITS)
def test_kernels_take_at_most_16_parameters(name):
    sigs = _cl.signatures(_cl.load_source(name))
    assert sigs and all(len(p) <= 16 for p in sigs.values()), \
        {k: len(p) for k, p in sigs.items() if len(p) > 16}
