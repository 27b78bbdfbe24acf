"""Output formats (shade(..., output=)): float, half, srgb8, linear8, encoded on the device
(kernels/output.h, kernels/encode.cl) and equal to the host's encodings of the float image;
split frames (several launches) encoded after their float sum; pyphongcl/encoding.py's tables."""

import numpy as np
import pytest

import pyphongcl as pp
from pyphongcl import _cl, encoding
from pyphongcl.variants import OUTPUTS, Variant

from conftest import PRECISIONS, random_gbuffer, random_lights, random_materials, tolerance

ENCODED = ("half", "srgb8", "linear8")
AMBIENT = (0.2, 0.15, 0.1)
#: background values: a half subnormal, a value between 8-bit levels, one past 1 (clamped)
BACKGROUND = (3e-6, 0.5 / 255, 1.75)


# -- the tables --------------------------------------------------------------------------------
def test_generated_tables_are_current():
    text = (_cl.kernel_dir() / "encode_tables.h").read_text()
    assert text == encoding.header_text(), \
        "kernels/encode_tables.h is stale: python -m pyphongcl.encoding --write"


@pytest.mark.parametrize("kind", ["srgb8", "linear8"])
def test_table_lookup_equals_the_host_encoding(kind):
    """The kernel's integer steps (emulated) against write_image's float64 formula: at every
    threshold and its float32 neighbours, at special values, and on a log-uniform sample.
    (`python -m pyphongcl.encoding --verify` checks every float32 in [0, 1].)"""
    tab = encoding.table(kind)
    t = encoding.thresholds(kind).astype(np.int64)
    near = (t[:, None] + np.arange(-4, 5)[None]).ravel().astype(np.uint32).view(np.float32)
    rng = np.random.default_rng(3)
    sample = np.float32(10.0) ** rng.uniform(-12, 0.1, 200_000).astype(np.float32)
    special = np.array([0.0, -0.0, -1.0, 1e-45, 1e-38, 1e-6, 1.0, np.nextafter(1, 0),
                        1.0000001, 2.0, np.inf, -np.inf, np.nan], np.float32)
    for x in (near, sample, special):
        np.testing.assert_array_equal(encoding.emulate(kind, x, tab),
                                      encoding.host_level(kind, x))
    # the levels the thresholds start are exactly 1..255
    np.testing.assert_array_equal(encoding.host_level(kind, t.astype(np.uint32).view(np.float32)),
                                  np.arange(1, 256))


def test_variant_output_field():
    assert Variant().output == "float"
    assert not any("OUTPUT" in o for o in Variant().build_options())
    for out in ENCODED:
        opts = Variant(output=out).build_options()
        assert sum("OUTPUT" in o for o in opts) == 1
        assert f"-DOUTPUT_{out.upper()}" in opts
    with pytest.raises(ValueError, match="output"):
        Variant(output="rgb8").canonical()
    assert OUTPUTS == ("float",) + ENCODED


# -- the device against the host ---------------------------------------------------------------
def host_encoding(img, output):
    """The host's encoding of a float image (float32, or float64 for precision float64)."""
    if output == "half":
        return img.astype(np.float16)
    if output == "srgb8":
        return pp.to_rgb8(pp.linear_to_srgb(img))
    return pp.to_rgb8(img)


def assert_encoded_matches(enc, img, output):
    """`enc` equals the host's encoding of `img`. float32 images: exactly. float64 images (the
    device rounds them to float32 before the 8-bit lookup): exactly the host's encoding of
    the float32 rounding, which differs from the float64 image's by at most one level, only
    where that rounding crosses a level boundary (checked, and that it is so)."""
    assert enc.shape == img.shape
    if output == "half":
        assert enc.dtype == np.float16
        np.testing.assert_array_equal(enc.view(np.uint16),
                                      host_encoding(img, output).view(np.uint16))
        return
    assert enc.dtype == np.uint8
    f32 = img.astype(np.float32)
    np.testing.assert_array_equal(enc, host_encoding(f32, output))
    if img.dtype == np.float64:
        exact = host_encoding(img, output).astype(int)
        off = enc.astype(int) != exact
        assert np.all(np.abs(enc.astype(int) - exact) <= 1)
        # every difference is the float32 rounding of a value at a level boundary
        assert np.all(host_encoding(f32[off], output) != host_encoding(img[off], output))


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(14)
    gbuf = random_gbuffer(rng, h=29, w=41, n_materials=3, per_pixel=("diffuse",))
    lights = random_lights(rng, 5, 2)
    pos = rng.uniform((-3, -3, -7), (3, 3, -2), (40, 3))
    lights.append(pp.PointLights(pos, rng.uniform(0, 0.3, (40, 3)), range=2.5,
                                 falloff="linear", falloff_start=0.5))
    # bright enough that some values pass 1 and get clamped
    lights.append(pp.PointLights([(0.5, 0.5, -1.0)], [(3.0, 2.5, 2.0)]))
    return gbuf, random_materials(rng, 3), lights


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("output", ENCODED)
@pytest.mark.parametrize("culling", [False, True])
def test_encoded_output_equals_host_encoding(shader, scene, precision, output, culling):
    gbuf, mats, lights = scene
    kw = dict(ambient_light=AMBIENT, background=BACKGROUND, model="blinn-phong",
              precision=precision, culling=culling)
    img = shader.shade(gbuf, mats, lights, **kw)
    enc = shader.shade(gbuf, mats, lights, output=output, **kw)
    assert img.dtype == (np.float64 if precision == "float64" else np.float32)
    if output != "half":
        assert 0 < np.count_nonzero(img > 1) and np.count_nonzero(enc == 255) > 0
    assert_encoded_matches(enc, img, output)


def test_srgb8_is_what_write_image_writes(shader, scene, tmp_path):
    """The PNG write_image makes of the float image holds the bytes of output="srgb8"."""
    gbuf, mats, lights = scene
    kw = dict(ambient_light=AMBIENT, background=BACKGROUND, precision="fast")
    img = shader.shade(gbuf, mats, lights, **kw)
    enc = shader.shade(gbuf, mats, lights, output="srgb8", **kw)
    pp.write_image(tmp_path / "f.png", img)
    png = pp.io.read_image(tmp_path / "f.png")
    png = np.asarray(png)
    if png.dtype != np.uint8:   # read as normalised floats
        png = np.rint(png * 255).astype(np.uint8)
    np.testing.assert_array_equal(png[..., :3], enc)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_split_frames_encode_the_float_sum(scene, precision):
    """max_lights_per_launch=2: the frame runs in many launches that add into a float image;
    the encoded output is that float sum's encoding (never an encoded partial sum)."""
    gbuf, mats, lights = scene
    split = pp.Shader(max_lights_per_launch=2)
    if precision == "float64" and not split.has_fp64:
        pytest.skip("precision float64: the device has no cl_khr_fp64")
    kw = dict(ambient_light=AMBIENT, background=BACKGROUND, precision=precision)
    for culling in (False, True):
        img = split.shade(gbuf, mats, lights, culling=culling, **kw)
        whole = pp.Shader(split.queue).shade(gbuf, mats, lights, culling=culling, **kw)
        assert np.allclose(img, whole, **tolerance(precision, rtol=1e-5, atol=1e-5))  # the frame
        for output in ENCODED:
            event, dimg = split.enqueue_shade(gbuf, mats, lights, culling=culling,
                                              output=output, **kw)
            assert dimg.output == output
            assert_encoded_matches(dimg.get(), img, output)


# -- the API -------------------------------------------------------------------------------------
def test_device_image_formats_and_sizes(shader, scene):
    gbuf, mats, lights = scene
    dev = shader.upload(gbuf)
    sizes = {}
    for output, dtype in (("float", np.float32), ("half", np.float16), ("srgb8", np.uint8),
                          ("linear8", np.uint8)):
        _, dimg = shader.enqueue_shade(dev, mats, lights, output=output)
        assert dimg.output == output and dimg.dtype == dtype
        got = dimg.get()
        assert got.shape == (gbuf.height, gbuf.width, 3) and got.dtype == dtype
        sizes[output] = dimg.buffer.size
    # what a readback moves: 1 byte per channel for the 8-bit formats, 2 for half
    assert sizes["srgb8"] * 4 <= sizes["float"] and sizes["half"] * 2 <= sizes["float"]
    _, d64 = shader.enqueue_shade(dev, mats, lights, output="float", precision="float32")
    assert d64.get(out_dtype=np.float64).dtype == np.float64


def test_out_reuse_checks_the_format(shader, scene):
    gbuf, mats, lights = scene
    dev = shader.upload(gbuf)
    _, first = shader.enqueue_shade(dev, mats, lights, output="srgb8")
    ref = first.get()
    _, again = shader.enqueue_shade(dev, mats, lights, output="srgb8", out=first)
    assert again.buffer is first.buffer
    np.testing.assert_array_equal(again.get(), ref)
    for output in ("float", "half", "linear8"):
        with pytest.raises(ValueError, match="out"):
            shader.enqueue_shade(dev, mats, lights, output=output, out=first)
    _, f = shader.enqueue_shade(dev, mats, lights)
    with pytest.raises(ValueError, match="out"):
        shader.enqueue_shade(dev, mats, lights, output="srgb8", out=f)


def test_out_dtype_only_for_float(shader, scene):
    gbuf, mats, lights = scene
    for output in ENCODED:
        with pytest.raises(ValueError, match="out_dtype"):
            shader.shade(gbuf, mats, lights, output=output, out_dtype=np.float32)
        _, dimg = shader.enqueue_shade(gbuf, mats, lights, output=output)
        with pytest.raises(ValueError, match="out_dtype"):
            dimg.get(out_dtype=np.float64)
    img = shader.shade(gbuf, mats, lights, output="float", out_dtype=np.float64)
    assert img.dtype == np.float64


@pytest.mark.parametrize("bad", ["rgb8", "srgb", None, 8])
def test_unknown_output_is_an_error_naming_it(shader, scene, bad):
    gbuf, mats, lights = scene
    with pytest.raises(ValueError, match="output"):
        shader.shade(gbuf, mats, lights, output=bad)
    with pytest.raises(ValueError, match="output"):
        shader.enqueue_shade(gbuf, mats, lights, output=bad)


def test_half_overflow_warns(shader, scene):
    """A value past float16's range (65504) is inf in a half image: reported as for float."""
    gbuf, mats, lights = scene
    with pytest.warns(RuntimeWarning, match="float16"):
        img = shader.shade(gbuf, mats, lights, background=(1e5, 0, 0), output="half")
    assert np.isinf(img[..., 0]).any()
