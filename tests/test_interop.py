"""Arrays from other libraries (DLPack, __array__, PyTorch) and host arrays read in place by
the upload on CPU devices: no copies where the type and layout allow."""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

import pyphongcl as pp
from pyphongcl.passes import upload as upload_pass

H, W = 6, 7


class DLPackOnly:
    """A minimal foreign array: only the DLPack protocol, over a NumPy array's memory."""

    def __init__(self, a, device=None):
        self._a, self._device = a, device

    def __dlpack__(self, *args, **kwargs):
        return self._a.__dlpack__(*args, **kwargs)

    def __dlpack_device__(self):
        return self._device or self._a.__dlpack_device__()


class ArrayOnly:
    """Only __array__ (e.g. an older library's array type)."""

    def __init__(self, a):
        self._a = a

    def __array__(self, dtype=None, copy=None):
        return self._a if dtype is None else self._a.astype(dtype)


def scene(dtype=np.float32):
    rng = np.random.default_rng(7)
    return dict(position=rng.normal(size=(H, W, 3)).astype(dtype),
                normal=rng.normal(size=(H, W, 3)).astype(dtype),
                material_id=rng.integers(-1, 2, size=(H, W)).astype(np.int32),
                diffuse=rng.random((H, W, 3)).astype(dtype),
                shininess=(1 + 40 * rng.random((H, W))).astype(dtype))


LIGHTS = pp.PointLights([(0.5, 1.0, 4.0), (-2, 0, 3)], [(1, 0.5, 0.25), (0.2, 0.2, 0.2)])
MATS = [pp.Material(specular=(0.3, 0.3, 0.3)), pp.Material(diffuse=(0.1, 0.9, 0.2))]


@pytest.mark.parametrize("wrap", [DLPackOnly, ArrayOnly])
def test_foreign_arrays_are_read_without_a_copy(wrap, shader):
    a = scene()
    g = pp.GBuffer(**{k: wrap(v) for k, v in a.items()}, camera_position=wrap(np.zeros(3) + 5))
    for name in a:
        assert np.shares_memory(getattr(g, name), a[name]), name
    np.testing.assert_array_equal(
        shader.shade(g, MATS, LIGHTS), shader.shade(pp.GBuffer(**a, camera_position=(5, 5, 5)),
                                                    MATS, LIGHTS))


def test_foreign_arrays_everywhere_an_array_is_taken():
    u16 = np.array([65535, 0, 13107], np.uint16)
    assert pp.Material(diffuse=DLPackOnly(u16)).diffuse.tolist() == [1.0, 0.0, 0.2]
    d = pp.DirectionalLights(DLPackOnly(np.array([[0, 0, -2.0]])), DLPackOnly(np.ones((1, 3))))
    np.testing.assert_array_equal(d.direction, [[0, 0, -1]])
    np.testing.assert_array_equal(pp.srgb_to_linear(DLPackOnly(np.array([255], np.uint8))), [1])
    g = pp.GBuffer(**scene(), camera_position=(0, 0, 5),
                   specular=DLPackOnly(np.full((H, W, 3), 255, np.uint8)), colour_encoding="srgb")
    assert g.specular.max() == 1.0


@pytest.mark.parametrize("device, words", [((2, 0), "CUDA"), ((10, 1), "ROCm"),
                                           ((99, 0), "type 99")])
def test_device_memory_is_refused_naming_the_argument(device, words):
    kw = scene()
    kw["normal"] = DLPackOnly(kw["normal"], device=device)
    with pytest.raises(TypeError, match=f"normal.*{words}.*host"):
        pp.GBuffer(**kw, camera_position=(0, 0, 5))
    with pytest.raises(TypeError, match=f"PointLights.intensity.*{words}"):
        pp.PointLights(np.zeros((1, 3)), DLPackOnly(np.ones((1, 3)), device=device))


# -- PyTorch ---------------------------------------------------------------------------------

def test_torch_cpu_tensors(shader):
    torch = pytest.importorskip("torch")
    a = scene()
    t = {k: torch.from_numpy(v) for k, v in a.items()}
    g = pp.GBuffer(**t, camera_position=torch.tensor([5.0, 5.0, 5.0]))
    for name in a:
        assert np.shares_memory(getattr(g, name), t[name].numpy()), name
    ref = shader.shade(pp.GBuffer(**a, camera_position=(5, 5, 5)), MATS, LIGHTS)
    np.testing.assert_array_equal(shader.shade(g, MATS, LIGHTS), ref)
    # a strided (transposed back and forth) tensor and int64 ids: read, converted as needed
    strided = torch.from_numpy(np.ascontiguousarray(a["normal"].transpose(1, 0, 2))).permute(1, 0, 2)
    g2 = pp.GBuffer(**{**t, "normal": strided, "material_id": t["material_id"].long()},
                    camera_position=(5, 5, 5))
    np.testing.assert_array_equal(shader.shade(g2, MATS, LIGHTS), ref)
    lights = pp.PointLights(torch.zeros(1, 3, dtype=torch.float64), torch.ones(1, 3))
    np.testing.assert_array_equal(lights.intensity, [[1, 1, 1]])
    kd = pp.GBuffer(**a, camera_position=(5, 5, 5),
                    ambient=torch.full((H, W, 3), 65535, dtype=torch.uint16)).ambient
    np.testing.assert_array_equal(kd, 1.0)


def test_torch_tensors_that_numpy_cannot_read_name_the_argument():
    torch = pytest.importorskip("torch")
    kw = scene()
    for bad in (torch.ones(H, W, 3, requires_grad=True), torch.ones(H, W, 3, device="meta"),
                torch.ones(H, W, 3, dtype=torch.bfloat16)):
        with pytest.raises(TypeError, match="normal"):
            pp.GBuffer(**{**kw, "normal": bad}, camera_position=(0, 0, 5))
    if torch.cuda.is_available():  # pragma: no cover - CPU-only wheels in CI
        with pytest.raises(TypeError, match="normal.*CUDA"):
            pp.GBuffer(**{**kw, "normal": torch.ones(H, W, 3, device="cuda")},
                       camera_position=(0, 0, 5))


# -- host arrays read in place by the upload (CPU devices) ---------------------------------

def _is_cpu(shader):
    return all(d.type & cl.device_type.CPU for d in shader.context.devices)


@pytest.fixture
def sources(monkeypatch):
    """(host array, Buffer) for every host array the upload hands to its kernels."""
    seen = []
    real = upload_pass._host_source

    def spy(ctx, host, kept):
        buf = real(ctx, host, kept)
        seen.append((host, buf))
        return buf
    monkeypatch.setattr(upload_pass, "_host_source", spy)
    return seen


def _in_place(buf):
    return bool(buf.flags & cl.mem_flags.USE_HOST_PTR)


def test_upload_reads_host_arrays_in_place_on_cpu(shader, sources):
    if not _is_cpu(shader):
        pytest.skip("in-place upload sources are for CPU devices; this one copies")
    a = scene()
    a["view"] = a["normal"][::-1].copy()
    torch_normal = None
    try:
        import torch
        torch_normal = torch.from_numpy(a["normal"].copy())
        a["normal"] = torch_normal
    except ImportError:
        pass
    g = pp.GBuffer(**{k: v for k, v in a.items() if k != "view"}, view=a["view"])
    dev = shader.upload(g, precision="float32")
    assert len(sources) == 6 and all(_in_place(b) for _, b in sources)
    for host, buf in sources:
        assert buf.hostbuf is host
    # the caller's own memory, no host copy: ids, normal (a tensor where torch is there),
    # view, diffuse, shininess; position is the float64 camera-relative frame, made on the host
    user = [a["material_id"], a["normal"].numpy() if torch_normal is not None else a["normal"],
            a["view"], a["diffuse"], a["shininess"]]
    for arr in user:
        assert any(np.shares_memory(host, arr) for host, _ in sources)
    assert not any(np.shares_memory(host, a["position"]) for host, _ in sources)
    img = shader.shade(dev, MATS, LIGHTS)
    ref = pp.reference.shade(g, MATS, LIGHTS)
    np.testing.assert_allclose(img, ref, rtol=1e-4, atol=1e-5)
    # float64 inputs for float32 planes: read in place as they are where the device has fp64
    # (it subtracts the origin and rounds), position included; else converted once on the
    # host, that array used in place
    sources.clear()
    a64 = {k: np.asarray(v, np.float64) if k != "material_id" else v for k, v in scene().items()}
    g64 = pp.GBuffer(**a64, camera_position=(0, 0, 5))
    shader.upload(g64, precision="float32")
    assert len(sources) == 5 and all(_in_place(b) for _, b in sources)
    if "cl_khr_fp64" in shader.device.extensions:
        for arr in a64.values():
            assert any(np.shares_memory(host, arr) for host, _ in sources)
    else:
        assert all(b.hostbuf.dtype in (np.float32, np.int32) for _, b in sources)


def test_in_place_buffers_are_the_host_memory_on_pocl(shader):
    """What in place means here: PoCL reads the array where it is. A change to the array after
    the buffer was made is what the device reads (with a copy it would read the old values)."""
    if not _is_cpu(shader):
        pytest.skip("CPU devices only")
    if "Portable Computing Language" not in shader.device.platform.name:
        pytest.skip("checked on PoCL; other CPU drivers may copy (still correct)")
    host = np.arange(1000, dtype=np.float32)
    kept = []
    buf = upload_pass._host_source(shader.context, host, kept)
    assert kept == [buf] and _in_place(buf)
    host[:] = -1.0
    out = np.zeros_like(host)
    cl.enqueue_copy(shader.queue, out, buf, is_blocking=True)
    np.testing.assert_array_equal(out, -1.0)


def test_host_sources_are_copied_where_in_place_is_not_possible(shader):
    raw = np.zeros(4 * 100 + 1, np.uint8)
    unaligned = raw[1:].view(np.float32)
    assert not unaligned.flags.aligned
    kept = []
    buf = upload_pass._host_source(shader.context, unaligned, kept)
    assert not _in_place(buf) and kept == []
