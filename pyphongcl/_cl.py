"""The OpenCL program layer every pass sits on.

    prg = program(context, "phong.cl", options)          # built once per (context, source, options)
    k = kernel(context, "phong.cl", options, "shade")     # a Kernel: arguments bound by name
    event = k(queue, n_items, wait_for=[...], plane=..., position=buf, ...)
    buf = buffers(queue).upload(array)                   # pooled per-frame buffers
    dummy(context)                                        # one small buffer for unused arguments

- Sources: kernels/NAME with their local `#include "..."` files inlined (once each), so the
  source string alone identifies a build (no include path; PoCL's binary cache can never serve a
  binary built from an older header).
- Programs and kernels are memoised per (context, source text, options) for the life of the
  process (pyopencl's own cache keys binaries the same way on disk).
- Kernel arguments are bound by name: the parameter list is read from the kernel's source
  signature, checked against the driver's argument count, and a call must give every parameter
  exactly once (a TypeError names what is missing or unknown). Python ints and floats given for
  parameters declared int / uint / float / double become the declared numpy type.
- The local size is chosen per (kernel, device) from CL_KERNEL_WORK_GROUP_SIZE and
  CL_DEVICE_MAX_WORK_ITEM_SIZES: the largest power of two up to PREFERRED_LOCAL_SIZE the device
  and the compiled kernel accept. Global sizes are rounded up to it (kernels test their index).
- Per-frame buffers come from a pyopencl MemoryPool per context: a frame after the first reuses
  the previous frame's allocations (they return to the pool when the objects holding them, e.g.
  a DeviceImage, are dropped). Uploads are blocking writes (small: lights, tables, uniforms):
  on PoCL a non-blocking write queued just before a kernel made that kernel's time bimodal
  (median 5.0 -> 6-9 ms, 512x512 x 64 lights, fast; measured A/B), and a blocking write also
  leaves no host array or pooled buffer whose lifetime depends on a pending command. On an
  in-order queue it waits for the commands enqueued before it.
"""

from __future__ import annotations

import re
import threading
from pathlib import Path

import numpy as np
import pyopencl as cl
import pyopencl.tools as cl_tools

#: work-items per work-group wanted, when the device and the kernel allow it. PoCL's default
#: (NULL local size) picks 4096 and runs 2x slower, and PoCL compiles again per local size.
PREFERRED_LOCAL_SIZE = 64

_KERNEL_DIRS = (Path(__file__).resolve().parent / "kernels",          # installed wheel
                Path(__file__).resolve().parent.parent / "kernels")   # source checkout


def kernel_dir():
    """The directory holding the .cl sources (inside the wheel, or the checkout's kernels/)."""
    for d in _KERNEL_DIRS:
        if (d / "phong.cl").is_file():
            return d
    raise RuntimeError(f"pyphongcl kernels not found in {[str(d) for d in _KERNEL_DIRS]}")


_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$', re.M)


def load_source(name):
    """Kernel source with its local #include "..." files inlined (once each)."""
    root, seen = kernel_dir(), set()

    def expand(fname):
        if fname in seen:
            return ""
        seen.add(fname)
        text = (root / fname).read_text()
        return _INCLUDE.sub(lambda m: expand(m.group(1)), text)

    return expand(name)


# -- kernel signatures ------------------------------------------------------------------------
_KERNEL_SIG = re.compile(r"__kernel\s+void\s+(\w+)\s*\(([^)]*)\)", re.S)
_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
_SCALAR_TYPES = {"int": np.int32, "uint": np.uint32, "float": np.float32, "double": np.float64,
                 "long": np.int64, "ulong": np.uint64, "char": np.int8, "uchar": np.uint8}


def signatures(source):
    """{kernel name: [(parameter name, is_pointer, scalar numpy type or None)]} from source."""
    out = {}
    for m in _KERNEL_SIG.finditer(_COMMENT.sub(" ", source)):
        params = []
        for decl in m.group(2).split(","):
            decl = decl.strip()
            if not decl:
                continue
            words = re.findall(r"\w+|\*", decl)
            name, pointer = words[-1], "*" in words
            base = [w for w in words[:-1] if w not in ("const", "__global", "__constant",
                                                       "__local", "global", "constant",
                                                       "local", "restrict", "volatile", "*")]
            scalar = None if pointer or len(base) != 1 else _SCALAR_TYPES.get(base[0])
            params.append((name, pointer, scalar))
        out[m.group(1)] = params
    return out


class Kernel:
    """A compiled kernel whose arguments are given by name (see the module docstring)."""

    def __init__(self, program, source, name, device):
        self.name = name
        self._kernel = cl.Kernel(program, name)
        sig = signatures(source).get(name)
        if sig is None:
            raise RuntimeError(f"kernel {name}: no `__kernel void {name}(...)` in its source")
        count = self._kernel.get_info(cl.kernel_info.NUM_ARGS)
        if count != len(sig):
            raise RuntimeError(f"kernel {name}: the source declares {len(sig)} parameters, the "
                               f"driver reports {count}")
        self.params = sig
        self.arg_names = tuple(p[0] for p in sig)
        self.local_size = local_size(self._kernel, device)
        #: the largest work-group this compiled kernel may run in on the device
        self.max_local_size = local_size(self._kernel, device, preferred=1 << 30, power_of_two=False)
        self._lock = threading.Lock()

    def bind(self, args):
        """The argument tuple for `args` (a dict by parameter name), checked and converted."""
        names = set(args)
        missing = [n for n in self.arg_names if n not in names]
        unknown = sorted(names.difference(self.arg_names))
        if missing or unknown:
            raise TypeError(f"kernel {self.name}: "
                            + (f"missing argument(s) {missing}" if missing else "")
                            + ("; " if missing and unknown else "")
                            + (f"unknown argument(s) {unknown}" if unknown else ""))
        values = []
        for name, pointer, scalar in self.params:
            v = args[name]
            if pointer:
                if not isinstance(v, cl.MemoryObjectHolder):
                    raise TypeError(f"kernel {self.name}: argument {name} is a buffer, got "
                                    f"{type(v).__name__}")
            elif scalar is not None and not (isinstance(v, np.generic)
                                             and v.dtype == np.dtype(scalar)):
                v = scalar(v)
            values.append(v)
        return values

    def __call__(self, queue, global_size, wait_for=None, local=None, **args):
        """Enqueue over `global_size` work-items (an int, rounded up to the local size);
        returns the event. `local` overrides the chosen local size (checked by the driver)."""
        lsize = int(local or self.local_size)
        gsize = round_up(max(int(global_size), 1), lsize)
        values = self.bind(args)
        with self._lock:   # set_args + enqueue as one step (a Kernel object is shared)
            self._kernel.set_args(*values)
            return cl.enqueue_nd_range_kernel(queue, self._kernel, (gsize,), (lsize,),
                                              wait_for=list(wait_for or []))


def round_up(n, m):
    """n rounded up to a multiple of m."""
    return (n + m - 1) // m * m


def local_size(cl_kernel, device, preferred=PREFERRED_LOCAL_SIZE, power_of_two=True):
    """The largest power of two <= preferred that the device and the compiled kernel accept
    (power_of_two=False: the largest size they accept, up to preferred)."""
    limit = min(preferred, device.max_work_group_size, device.max_work_item_sizes[0],
                cl_kernel.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE,
                                              device))
    if not power_of_two:
        return limit
    size = 1
    while size * 2 <= limit:
        size *= 2
    return size


# -- memoised programs and kernels -------------------------------------------------------------
_PROGRAMS = {}
#: (context, kernels/ file name, options) -> the entry of _PROGRAMS: a look-up by name reads and
#: expands the file only the first time (~0.3 ms a read)
_BY_NAME = {}
_LOCK = threading.Lock()


def _entry(context, source_name, options, source=None):
    options = tuple(options)
    if source is None:
        entry = _BY_NAME.get((context.int_ptr, source_name, options))
        if entry is not None:
            return entry
    text = load_source(source_name) if source is None else source
    key = (context.int_ptr, text, options)
    with _LOCK:
        entry = _PROGRAMS.get(key)
        if entry is None:
            try:
                prg = cl.Program(context, text).build(options=list(options))
            except cl.RuntimeError as exc:
                raise RuntimeError(f"building kernels/{source_name} with {' '.join(options)} "
                                   f"failed:\n{exc}") from exc
            entry = {"context": context, "program": prg, "source": text, "kernels": {}}
            _PROGRAMS[key] = entry   # the entry keeps the context alive with its programs
        if source is None:
            _BY_NAME[(context.int_ptr, source_name, options)] = entry
        return entry


def program(context, source_name, options=(), source=None):
    """The built Program of kernels/`source_name` (or of `source`, named `source_name` in
    errors) with `options`, memoised per (context, source text, options)."""
    return _entry(context, source_name, options, source)["program"]


def kernel(context, source_name, options, kernel_name, source=None):
    """The Kernel `kernel_name` of program(context, source_name, options), memoised."""
    entry = _entry(context, source_name, options, source)
    with _LOCK:
        k = entry["kernels"].get(kernel_name)
        if k is None:
            k = entry["kernels"][kernel_name] = Kernel(entry["program"], entry["source"],
                                                       kernel_name, context.devices[0])
        return k


# -- buffers -------------------------------------------------------------------------------------
_DUMMIES = {}
_POOLS = {}


def dummy(context):
    """A 64-byte buffer for the arguments a variant does not read (one per context)."""
    with _LOCK:
        entry = _DUMMIES.get(context.int_ptr)
        if entry is None:
            buf = cl.Buffer(context, cl.mem_flags.READ_WRITE, 64)
            entry = _DUMMIES[context.int_ptr] = (context, buf)
        return entry[1]


class Buffers:
    """Per-frame device buffers from one MemoryPool per context."""

    def __init__(self, context):
        self.context = context
        self.pool = cl_tools.MemoryPool(cl_tools.ImmediateAllocator(
            cl.CommandQueue(context), cl.mem_flags.READ_WRITE))

    def empty(self, nbytes):
        """An uninitialised pooled buffer of at least `nbytes` bytes."""
        return self.pool.allocate(max(int(nbytes), 1))

    def upload(self, queue, array, wait_for=None):
        """(buffer, event): a pooled copy of `array` (contiguous), written on `queue`,
        blocking (see the module docstring); the event is complete."""
        array = np.ascontiguousarray(array)
        buf = self.empty(array.nbytes)
        if array.nbytes == 0:
            return buf, None
        evt = cl.enqueue_copy(queue, buf, array, is_blocking=True, wait_for=wait_for)
        return buf, evt

    @property
    def blocks(self):
        """Device allocations the pool owns (in use + held for reuse): constant from the
        second frame on."""
        return self.pool.held_blocks + self.pool.active_blocks


def buffers(context):
    """The Buffers (MemoryPool) of `context`."""
    with _LOCK:
        entry = _POOLS.get(context.int_ptr)
        if entry is None:
            entry = _POOLS[context.int_ptr] = (context, Buffers(context))
        return entry[1]
