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
