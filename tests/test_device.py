"""pyphongcl.device: deterministic choice among platforms, PYPHONGCL_DEVICE syntax."""

from __future__ import annotations

import random
from types import SimpleNamespace

import pyopencl as cl
import pytest

from pyphongcl import device as dm


def fake(platforms):
    """DeviceEntry list as list_devices builds it, from (name, version, [(dev, type)]) or
    (name, version, [(dev, type, device version)])."""
    plats = []
    for name, version, devs in platforms:
        p = SimpleNamespace(name=name, version=version)
        p.devices = [SimpleNamespace(name=d[0], type=d[1], platform=p, extensions="cl_khr_fp64",
                                     max_compute_units=2,
                                     version=d[2] if len(d) > 2 else "OpenCL 3.0")
                     for d in devs]
        plats.append(p)
    ordered = sorted(plats, key=lambda p: dm.platform_sort_key(p.name, p.version))
    return [dm.DeviceEntry(pi, di, p, d) for pi, p in enumerate(ordered)
            for di, d in enumerate(p.devices)]


CPU, GPU = cl.device_type.CPU, cl.device_type.GPU
POCLS = [("Portable Computing Language", "OpenCL 3.0 PoCL 3.0-rc2 Linux", [("cpu-a", CPU)]),
         ("Portable Computing Language", "OpenCL 3.0 PoCL 3.1+debian Linux", [("cpu-b", CPU)]),
         ("NVIDIA CUDA", "OpenCL 3.0 CUDA 12.4", [("H100", GPU)])]


def test_order_is_independent_of_icd_order():
    orders = set()
    for seed in range(6):
        plats = POCLS[:]
        random.Random(seed).shuffle(plats)
        orders.add(tuple(e.device.name for e in fake(plats)))
    assert orders == {("H100", "cpu-b", "cpu-a")}  # by name; the newer PoCL first


def test_default_prefers_gpu_then_cpu():
    assert dm.select(fake(POCLS), None).device.name == "H100"
    assert dm.select(fake(POCLS[:2]), None).device.name == "cpu-b"


@pytest.mark.parametrize("spec, name", [("2:0", "cpu-a"), ("1", "cpu-b"), ("cpu", "cpu-b"),
                                        ("gpu", "H100"), ("pocl 3.0", "cpu-a"),
                                        ("PORTABLE cpu-a", "cpu-a"), ("  nvidia ", "H100")])
def test_selection_syntax(spec, name):
    assert dm.select(fake(POCLS), spec).device.name == name


@pytest.mark.parametrize("spec", ["5:0", "0:3", "amd", "accelerator"])
def test_no_match_lists_devices(spec):
    with pytest.raises(RuntimeError, match="matches no OpenCL device") as err:
        dm.select(fake(POCLS), spec)
    assert "cpu-a" in str(err.value)


def test_no_devices_at_all():
    with pytest.raises(RuntimeError, match="no OpenCL device"):
        dm.select([], None)


def test_real_listing_and_env(monkeypatch):
    entries = [e for e in dm.list_devices() if dm.cannot_compile(e) is None]
    assert entries, "tests need an OpenCL device (pip install '.[pocl]')"
    monkeypatch.setenv(dm.ENV_VAR, f"{entries[-1].platform_index}:{entries[-1].device_index}")
    assert dm.choose_device() == entries[-1].device
    text = dm.describe_devices()
    assert "* " in text and dm.ENV_VAR in text
    monkeypatch.setenv(dm.ENV_VAR, "no-such-device")
    with pytest.raises(RuntimeError):
        dm.choose_device()


@pytest.mark.parametrize("kind, target", [(CPU, "cpu"), (GPU, "gpu"),
                                          (cl.device_type.ACCELERATOR, "gpu"),
                                          (CPU | cl.device_type.DEFAULT, "cpu")])
def test_auto_target_follows_the_device_type(kind, target):
    dev = SimpleNamespace(type=kind)
    assert dm.target_for(dev) == target
    assert dm.target_for(dev, "cpu") == "cpu" and dm.target_for(dev, "gpu") == "gpu"


def test_bad_target_is_an_error():
    with pytest.raises(ValueError, match="target: expected 'auto', 'cpu' or 'gpu'"):
        dm.target_for(SimpleNamespace(type=CPU), "simd")


def test_listing_shows_each_device_target():
    text = dm.describe_devices()
    for e in dm.list_devices():
        assert f"target {dm.target_for(e.device)}]" in text


GENERIC = "OpenCL 3.0 PoCL HSTR: pthread-x86_64-unknown-linux-gnu-generic"
BROKEN = [("Portable Computing Language", "OpenCL 3.0 PoCL 3.0-rc2 Linux, LLVM 14.0.6",
           [("cpu-old", CPU, GENERIC)]),
          ("Portable Computing Language", "OpenCL 3.0 PoCL 2.0 Linux", [("cpu-b", CPU)])]


@pytest.fixture
def no_generic_builds(monkeypatch):
    """A PoCL that names its CPU 'generic' fails the probe build, as PoCL 3.0 (LLVM 14) does
    on AMD Zen 4 and 5; every probe it makes recorded."""
    probes = []
    monkeypatch.setattr(dm, "_BUILDS", {})
    monkeypatch.setattr(dm, "_builds", lambda device: probes.append(device.name) or False)
    return probes


def test_a_pocl_that_cannot_compile_for_this_cpu_is_skipped(no_generic_builds):
    entries = fake(BROKEN)
    assert [e.device.name for e in entries] == ["cpu-old", "cpu-b"]   # 3.0 sorts first
    assert dm.select(entries, None).device.name == "cpu-b"
    assert dm.select(entries, "cpu").device.name == "cpu-b"
    assert dm.select(entries, "1:0").device.name == "cpu-b"
    assert no_generic_builds == ["cpu-old"]   # probed once, and only the suspect device
    with pytest.raises(RuntimeError, match=r"0:0 .*PoCL 3.0-rc2 \(LLVM 14.0.6\) does not know "
                       r"this CPU.*apt install pocl-opencl-icd"):
        dm.select(entries, "pocl 3.0")
    with pytest.raises(RuntimeError, match="no OpenCL device here can compile"):
        dm.select(entries[:1], None)


def test_the_default_choice_probes_no_device_after_it(no_generic_builds):
    entries = fake(BROKEN[1:] + [
        ("Portable Computing Language", "OpenCL 3.0 PoCL 1.0 Linux", [("cpu-old", CPU, GENERIC)])])
    assert [e.device.name for e in entries] == ["cpu-b", "cpu-old"]
    assert dm.select(entries, None).device.name == "cpu-b"
    assert no_generic_builds == []


def test_a_generic_pocl_that_builds_is_kept(monkeypatch):
    monkeypatch.setattr(dm, "_BUILDS", {})
    monkeypatch.setattr(dm, "_builds", lambda device: True)
    assert dm.select(fake(BROKEN), None).device.name == "cpu-old"
    assert dm.cannot_compile(fake(BROKEN)[0]) is None


def test_the_real_devices_probe_builds():
    """On this machine: every device the default rule may pick builds the empty kernel (the
    probe is real, not only its suspicion)."""
    for e in dm.list_devices():
        if dm.cannot_compile(e) is None and e.kind == "cpu":
            assert dm._builds(e.device)
