"""OpenCL platform/device choice, deterministic whatever order the ICD loader reports.

Devices are listed platform by platform, platforms sorted by name and then by version, newest
first (two PoCL builds installed side by side always come out in the same order); devices keep
their platform's order. `PYPHONGCL_DEVICE` selects one:

    PYPHONGCL_DEVICE=1:0        platform index 1, device index 0 (indices of `pyphongcl devices`)
    PYPHONGCL_DEVICE=1          platform 1, its first device
    PYPHONGCL_DEVICE=gpu        the first GPU (also: cpu, accelerator)
    PYPHONGCL_DEVICE="pocl 3.1" the first device whose "platform name | platform version |
                                device name" contains the text (case-insensitive), else the
                                first that contains each of its words

Unset, the first GPU is taken, else the first CPU, else the first device, skipping a device
that cannot compile (`cannot_compile`: a PoCL whose LLVM does not know the host CPU).

Target: the kernels come in two shapes (pyphongcl/variants.py). "cpu": 16 pixels per
work-item in explicit vector registers, for PoCL-like CPU devices whose vectoriser skips
kernels with light loops; "gpu": one pixel per work-item, few registers, for GPUs (and other
accelerators). `target_for(device, "auto")` picks "gpu" for GPU and accelerator device types,
"cpu" for the others; `pyphongcl devices` shows the target each device gets.
`PYPHONGCL_TARGET=cpu|gpu` overrides "auto" (e.g. to run the gpu kernels on a CPU device).
"""

from __future__ import annotations

import dataclasses
import os
import re
import warnings
from collections.abc import Sequence
from typing import Union

import pyopencl as cl

ENV_VAR = "PYPHONGCL_DEVICE"
TARGET_ENV_VAR = "PYPHONGCL_TARGET"


@dataclasses.dataclass(frozen=True)
class DeviceEntry:
    platform_index: int
    device_index: int
    platform: cl.Platform
    device: cl.Device

    @property
    def description(self) -> str:
        p, d = self.platform, self.device
        return f"{p.name.strip()} | {p.version.strip()} | {d.name.strip()}"

    @property
    def kind(self) -> str:
        t = self.device.type
        if t & cl.device_type.GPU:
            return "gpu"
        if t & cl.device_type.CPU:
            return "cpu"
        if t & cl.device_type.ACCELERATOR:
            return "accelerator"
        return "other"


TARGETS = ("cpu", "gpu")
#: what Shader(device=...) takes: None (the default choice), a PYPHONGCL_DEVICE selection
#: string, or a pyopencl Device, Context or CommandQueue
DeviceSpec = Union[None, str, cl.Device, cl.Context, cl.CommandQueue]


def target_for(device: cl.Device, target: str = "auto") -> str:
    """The kernel target ("cpu" or "gpu") for `device`: `target` itself, or with "auto"
    PYPHONGCL_TARGET if set, else "gpu" for GPU and accelerator device types and "cpu"."""
    if target == "auto" and os.environ.get(TARGET_ENV_VAR, "").strip():
        target = os.environ[TARGET_ENV_VAR].strip().lower()
        if target not in TARGETS:
            raise ValueError(f"{TARGET_ENV_VAR}={target!r}: expected 'cpu' or 'gpu'")
    if target == "auto":
        return "gpu" if device.type & (cl.device_type.GPU | cl.device_type.ACCELERATOR) else "cpu"
    if target not in TARGETS:
        raise ValueError(f"target: expected 'auto', 'cpu' or 'gpu', got {target!r}")
    return target


def _version_key(text: str) -> tuple[int, ...]:
    """Natural sort key of a version string, newest first ('3.10' > '3.9')."""
    return tuple(-int(x) for x in re.findall(r"\d+", text))


def platform_sort_key(name: str, version: str) -> tuple[str, tuple[int, ...], str]:
    return (name.strip().lower(), _version_key(version), version)


#: The one failure known to stop every build on a device that lists itself: PoCL's CPU device
#: passes LLVM's name of the host CPU to clang as -target-cpu, and where its LLVM predates the
#: CPU (PoCL 3.0 from PyPI has LLVM 14: AMD Zen 4 and 5, family 25 model 0x10+ and 26) the
#: name is "generic", which clang rejects ("unknown target CPU 'generic'"). Its version
#: string shows the name ("HSTR: pthread-x86_64-unknown-linux-gnu-generic"); Debian's PoCL
#: packages tie the target to the kernel library's CPU instead, so they build there.
UNKNOWN_CPU_FIX = ("install a PoCL whose LLVM knows this CPU, or one that falls back to a "
                   "known one, e.g. Debian's or Ubuntu's `apt install pocl-opencl-icd` "
                   "(pyphongcl then picks it), or choose another device with " + ENV_VAR)
_BUILDS: dict[tuple[str, str, str], bool] = {}


def cannot_compile(entry: DeviceEntry) -> str | None:
    """Why `entry`'s device cannot build pyphongcl's kernels, or None (the fix, for the one
    reason known, is UNKNOWN_CPU_FIX). Checked (by building an empty kernel, once a process)
    only for a PoCL device whose version names its CPU "generic"."""
    version = str(getattr(entry.device, "version", "")).strip()
    if "pocl" not in entry.platform.version.lower() or not version.endswith("-generic"):
        return None
    key = (entry.platform.version, entry.device.name, version)
    if key not in _BUILDS:
        _BUILDS[key] = _builds(entry.device)
    if _BUILDS[key]:
        return None
    pocl = re.search(r"PoCL \S+", entry.platform.version, re.IGNORECASE)
    llvm = re.search(r"LLVM [\d.]+", entry.platform.version)
    return (f"{pocl.group(0) if pocl else 'this PoCL'}{f' ({llvm.group(0)})' if llvm else ''}"
            f" does not know this CPU (it names it 'generic') and cannot compile for it")


def _builds(device: cl.Device) -> bool:
    try:
        with warnings.catch_warnings():   # a build log on success is no news here
            warnings.simplefilter("ignore", cl.CompilerWarning)
            cl.Program(cl.Context([device]), "__kernel void probe(void) {}").build()
    except cl.Error:
        return False
    return True


def list_devices() -> list[DeviceEntry]:
    """Every OpenCL device, as DeviceEntry, in pyphongcl's deterministic order (those that cannot
    compile included: `cannot_compile` says which)."""
    try:
        platforms = cl.get_platforms()
    except cl.Error:  # e.g. no ICD at all (PLATFORM_NOT_FOUND_KHR)
        platforms = []
    platforms = sorted(platforms, key=lambda p: platform_sort_key(p.name, p.version))
    entries: list[DeviceEntry] = []
    for pi, p in enumerate(platforms):
        try:
            devices = p.get_devices()
        except cl.Error:
            devices = []
        entries.extend(DeviceEntry(pi, di, p, d) for di, d in enumerate(devices))
    return entries


def select(entries: Sequence[DeviceEntry], spec: str | None) -> DeviceEntry:
    """The entry `spec` (PYPHONGCL_DEVICE syntax, or None for the default rule) selects."""
    if not entries:
        raise RuntimeError("no OpenCL device found: install a driver, e.g. "
                           "`pip install 'pyphongcl[pocl]'` for the PoCL CPU device")
    if spec is None or not spec.strip():
        # in order of preference, so that only the candidates before the choice are probed
        for pick in (lambda e: e.kind == "gpu", lambda e: e.kind == "cpu", lambda e: True):
            for e in entries:
                if pick(e) and cannot_compile(e) is None:
                    return e
        reasons = "; ".join(f"{e.platform_index}:{e.device_index}: {cannot_compile(e)}"
                            for e in entries)
        raise RuntimeError(f"no OpenCL device here can compile ({reasons}): {UNKNOWN_CPU_FIX}")
    return _usable(_match(entries, spec.strip()))


def _usable(entry: DeviceEntry) -> DeviceEntry:
    why = cannot_compile(entry)
    if why is not None:
        raise RuntimeError(f"OpenCL device {entry.platform_index}:{entry.device_index} "
                           f"({entry.description}): {why}: {UNKNOWN_CPU_FIX}")
    return entry


def _match(entries: Sequence[DeviceEntry], spec: str) -> DeviceEntry:
    m = re.fullmatch(r"(\d+)(?::(\d+))?", spec)
    if m:
        pi, di = int(m.group(1)), int(m.group(2) or 0)
        for e in entries:
            if (e.platform_index, e.device_index) == (pi, di):
                return e
    elif spec.lower() in ("gpu", "cpu", "accelerator"):
        kind = [e for e in entries if e.kind == spec.lower()]
        if kind:   # the first that compiles, else the first (its reason then raised)
            return next((e for e in kind if cannot_compile(e) is None), kind[0])
    else:
        phrase, words = " ".join(spec.lower().split()), spec.lower().split()
        for match in (lambda d: phrase in d, lambda d: all(w in d for w in words)):
            for e in entries:
                if match(" ".join(e.description.lower().split())):
                    return e
    listing = "\n".join(f"  {e.platform_index}:{e.device_index}  {e.description}"
                        for e in entries)
    raise RuntimeError(f"{ENV_VAR}={spec!r} matches no OpenCL device; devices are:\n{listing}")


def choose_device(spec: str | None = None) -> cl.Device:
    """The pyopencl Device for `spec`; None reads PYPHONGCL_DEVICE, then the default rule (the
    first GPU, else the first CPU, of the devices that can compile: `cannot_compile`). A
    RuntimeError names the fix where the device chosen, or every device, cannot compile."""
    if spec is None:
        spec = os.environ.get(ENV_VAR)
    return select(list_devices(), spec).device


def describe_devices(spec: str | None = None) -> str:
    """Text for `pyphongcl devices`: every device, the chosen one marked with '*'."""
    if spec is None:
        spec = os.environ.get(ENV_VAR)
    entries = list_devices()
    lines = []
    try:
        chosen = select(entries, spec)
    except RuntimeError as exc:
        chosen = None
        text = str(exc).splitlines()[0]
        if text.startswith("no OpenCL device here can compile"):   # each says why below
            text = "no OpenCL device here can compile"
        lines.append(f"warning: {text}")
    unusable = False
    for e in entries:
        mark = "*" if chosen is not None and e == chosen else " "
        fp64 = "fp64" if "cl_khr_fp64" in e.device.extensions else "no-fp64"
        why = cannot_compile(e)
        unusable |= why is not None
        lines.append(f"{mark} {e.platform_index}:{e.device_index}  [{e.kind}, "
                     f"{e.device.max_compute_units} CU, {fp64}, target {target_for(e.device)}]  "
                     f"{e.description}" + ("" if why is None else f"\n      cannot compile: {why}"))
    if not entries:
        lines.append("no OpenCL device found")
    if unusable:
        lines.append(f"cannot compile: {UNKNOWN_CPU_FIX}")
    lines.append(f"{ENV_VAR}={spec!r}" if spec else f"{ENV_VAR} unset: first GPU, else first CPU")
    return "\n".join(lines)


def queue_for(device: DeviceSpec) -> tuple[cl.Context, cl.CommandQueue]:
    """(context, queue) of Shader(device=...)."""
    if isinstance(device, cl.CommandQueue):
        _check_given(device.device)
        return device.context, device
    if isinstance(device, cl.Context):
        _check_given(device.devices[0])
        return device, cl.CommandQueue(device)
    if device is None or isinstance(device, str):
        device = choose_device(device)
    elif not isinstance(device, cl.Device):
        raise TypeError(f"device: expected None, a selection string, or a pyopencl "
                        f"Device, Context or CommandQueue, got {type(device).__name__}")
    else:
        _check_given(device)
    context = cl.Context([device])
    return context, cl.CommandQueue(context)


def _check_given(device: cl.Device) -> None:
    """A device the caller handed over: its `cannot_compile` reason as a ValueError."""
    entry = DeviceEntry(-1, -1, device.platform, device)
    why = cannot_compile(entry)
    if why is not None:
        raise ValueError(f"device: {entry.description}: {why}: {UNKNOWN_CPU_FIX}")
