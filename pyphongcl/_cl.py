"""The OpenCL program layer every pass sits on.

    k = kernel(context, spec, "shade")        # a Kernel of the ProgramSpec (pyphongcl/spec.py)
    event = k(queue, n_items, wait_for=[...], plane=..., position=buf, ...)
    buf, event = buffers(context).upload(queue, array)   # pooled per-frame buffers
    dummy(context)                              # one small buffer for unused arguments
    context_cache(context).memo(key, make)     # what a pass keeps per context

- Sources: kernels/NAME with their local `#include "..."` files inlined (once each), so the
  source string alone identifies a build (no include path; PoCL's binary cache can never serve a
  binary built from an older header).
- Builds are quiet: every program is built with `-w` (ProgramSpec.build_options(quiet=True);
  PoCL's clang prints "N warnings generated." straight to file descriptor 2, which no
  Python-level capture sees) and pyopencl's "Non-empty compiler output encountered" CompilerWarning is
  suppressed; a non-empty build log goes to the `logging` logger "pyphongcl.build" at DEBUG.
  PYPHONGCL_COMPILER_OUTPUT=1 builds without `-w` and logs each non-empty build log at WARNING
  (shown on stderr even where logging is not configured). A build that fails raises
  RuntimeError carrying the compiler's log (its errors: `-w` silences warnings only).
- On-disk caches (PoCL's kernel cache, pyopencl's) are checked before the driver reads them
  and a damaged entry is rebuilt: pyphongcl/cache.py, and `pyphongcl cache [--clear]`. On
  PoCL a program whose entry checks out is created from its saved binary, not its source (the
  source costs PoCL a preprocessing before it finds the entry); build listeners can tell which
  (`add_build_listener(..., how=True)`).
- One ContextCache per context holds its programs, kernels, buffer pool, dummy buffer and the
  passes' memos (`memo`). It is keyed weakly by the context and holds nothing that keeps the
  context alive, so it is released with the context (the last Shader using it).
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
  on PoCL a non-blocking write queued just before a kernel made that kernel's time bimodal, and
  a blocking write also leaves no host array or pooled buffer whose lifetime depends on a
  pending command. On an in-order queue it waits for the commands enqueued before it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sqlite3
import threading
import time
import warnings
import weakref
from pathlib import Path

import numpy as np
import pyopencl as cl
import pyopencl.tools as cl_tools

from . import cache
from . import device as device_mod

_log = logging.getLogger("pyphongcl.build")
#: set to 1 to see the compiler's warnings and every non-empty build log (module docstring)
ENV_COMPILER_OUTPUT = "PYPHONGCL_COMPILER_OUTPUT"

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


def set_kernel_dir(path):
    """Read kernel sources from `path` from now on (bench.ab's A/B of two kernel trees).
    Programs stay memoised by source text, so switching back rebuilds nothing."""
    global _KERNEL_DIRS
    _KERNEL_DIRS = (Path(path),)
    _SOURCES.clear()


_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$', re.M)
#: kernels/ file name -> its expanded text (a read and expansion costs ~0.3 ms)
_SOURCES = {}


def load_source(name):
    """Kernel source with its local #include "..." files inlined (once each)."""
    text = _SOURCES.get(name)
    if text is None:
        root, seen = kernel_dir(), set()

        def expand(fname):
            if fname in seen:
                return ""
            seen.add(fname)
            return _INCLUDE.sub(lambda m: expand(m.group(1)), (root / fname).read_text())

        text = _SOURCES[name] = expand(name)
    return text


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
        cache.check_invoker_cache()
        try:
            self._kernel = cl.Kernel(program, name)
        except sqlite3.DatabaseError as exc:   # pyopencl's invoker cache file (cache.py)
            cache.drop_invoker_cache(exc)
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


# -- the per-context cache ------------------------------------------------------------------------
class ContextCache:
    """What pyphongcl keeps for one context: built programs and their kernels (by ProgramSpec),
    the buffer pool, the dummy buffer and the passes' memos. It holds no reference to the
    pyopencl Context object (programs are kept as the driver-level objects), so it never keeps
    its context alive."""

    def __init__(self, context):
        self.device = context.devices[0]
        self.programs = {}   # (ProgramSpec, source text) -> {"program", "source", "kernels"}
        self.memos = {}
        self.lock = threading.RLock()
        self._buffers = None
        self._dummy = None

    def memo(self, key, make):
        """The value kept under `key` for this context, made by `make()` the first time. The
        value must not hold the pyopencl Context object itself (it would never be freed)."""
        with self.lock:
            if key not in self.memos:
                self.memos[key] = make()
            return self.memos[key]

    def entry(self, context, spec):
        text = load_source(spec.source) if spec.text is None else spec.text
        with self.lock:
            entry = self.programs.get((spec, text))
            if entry is None:
                prg = build(context, self.device, spec, text)
                # the driver-level program: pyopencl's Program wrapper refers to its context
                entry = {"program": prg._get_prg(), "source": text, "kernels": {}}
                self.programs[(spec, text)] = entry
            return entry


_BUILD_LISTENERS = []


def add_build_listener(callback, *, how=False):
    """Call `callback(label, cold)` before each program build from now on: label is
    "kernels/NAME"; cold is True when no checked on-disk build exists (the driver compiles:
    seconds on PoCL), False when the build loads one, None when unknown (a driver whose cache
    pyphongcl does not see). For a front end that says it is compiling kernels.
    how=True: `callback(label, cold, how)`, how "binary" when the program is created from its
    saved binary (pyphongcl/cache_entries.py: nothing is compiled or preprocessed), "source"
    when the driver is given the source (PoCL then preprocesses it before it finds its cache
    entry; where pyopencl keeps binaries itself, its cache may load one). A saved binary the
    driver refuses is heard again, as "source"."""
    _BUILD_LISTENERS.append((callback, how))


def remove_build_listener(callback):
    """Stop calling a callback given to add_build_listener."""
    for i, (cb, _) in enumerate(_BUILD_LISTENERS):
        if cb == callback:
            del _BUILD_LISTENERS[i]
            return
    raise ValueError("callback: not a build listener")


def _tell_listeners(label, cold, how):
    for callback, detailed in tuple(_BUILD_LISTENERS):
        if detailed:
            callback(label, cold, how)
        else:
            callback(label, cold)


def compiler_output_wanted():
    """Whether PYPHONGCL_COMPILER_OUTPUT asks for the compiler's output (1/true/yes/on)."""
    return os.environ.get(ENV_COMPILER_OUTPUT, "").strip().lower() in ("1", "true", "yes", "on")


def build(context, device, spec, text):
    """The pyopencl Program of ProgramSpec `spec` (source `text`) built for `device`: quiet
    unless compiler output is wanted, its on-disk cache entry checked first (pyphongcl/cache.py)
    and, where that entry is sound and its binary was saved, created from that binary. A failed
    build raises RuntimeError with the compiler's log."""
    options = spec.build_options()
    quiet = not compiler_output_wanted()
    build_options = spec.build_options(quiet=quiet)
    guard = cache.kernel_cache(device)
    label, cold, binary = f"kernels/{spec.source}", None, None
    if guard is not None:
        key = cache.build_key(device, build_options, text)
        tag, cold = guard.prepare(key, label)
        build_options = spec.build_options(quiet=quiet, cache_tag=tag)
        # PoCL's mtimes come from the same clock; the slack covers coarse file-system stamps
        since = time.time_ns() - 10_000_000
    # where pyopencl caches the build itself, its cache is the binary load
    binaries = cache.pyopencl_guard(context, device, build_options, text)
    if guard is not None and not cold and binaries is None:
        binary = guard.binary(key, label)
    if binary is not None:
        _tell_listeners(label, False, "binary")
        try:
            prg = _quiet_build(cl.Program(context, [device], [binary]), build_options)
        except cl.Error as exc:   # another driver build than the one that saved it
            guard.drop_binary(key, label, str(exc).strip().splitlines()[0] if str(exc) else
                              type(exc).__name__)
        else:
            _log_build(prg, device, spec, options, quiet)
            return prg
    with contextlib.ExitStack() as held:
        if binaries is not None:
            # pyopencl's folder is checked, written and recorded with no other process between
            held.enter_context(binaries[0].entry_lock(binaries[1]))
            loads = binaries[0].check_entry(binaries[1], label)
            cold = not loads if cold is None else cold and not loads
        _tell_listeners(label, cold, "source")
        try:
            prg = _quiet_build(cl.Program(context, text), build_options,
                               cache_dir=str(cache.pyopencl_dir()))
        except cl.RuntimeError as exc:
            fix = (f"\n(the driver's LLVM does not know this CPU: {device_mod.UNKNOWN_CPU_FIX})"
                   if "unknown target CPU" in str(exc) else "")
            raise RuntimeError(f"building kernels/{spec.source} with "
                               f"{' '.join(options)} failed:\n{exc}{fix}") from exc
        _log_build(prg, device, spec, options, quiet)
        if binaries is not None:
            binaries[0].record_entry(binaries[1], label)
    if guard is not None:
        guard.built(key, tag, since, label, tuple(signatures(text)))
        if binaries is None and guard.wants_binary(key, tag):
            guard.save_binary(key, tag, prg.get_info(cl.program_info.BINARIES)[0])
    return prg


def _quiet_build(prg, build_options, **kw):
    with warnings.catch_warnings():
        # pyopencl's "Non-empty compiler output encountered": the log goes to _log instead
        warnings.simplefilter("ignore", cl.CompilerWarning)
        return prg.build(options=list(build_options), **kw)


def _log_build(prg, device, spec, options, quiet):
    build_log = prg.get_build_info(device, cl.program_build_info.LOG).strip()
    if build_log:
        _log.log(logging.DEBUG if quiet else logging.WARNING, "kernels/%s (%s):\n%s",
                 spec.source, " ".join(options), build_log)


_CACHES = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def context_cache(context):
    """The ContextCache of `context` (made on first use, released with the context)."""
    with _LOCK:
        cache = _CACHES.get(context)
        if cache is None:
            cache = _CACHES[context] = ContextCache(context)
        return cache


def program(context, spec):
    """The built (driver-level) program of ProgramSpec `spec`, once per context."""
    return context_cache(context).entry(context, spec)["program"]


def kernel(context, spec, kernel_name):
    """The Kernel `kernel_name` of ProgramSpec `spec` built for `context`, memoised."""
    cache = context_cache(context)
    entry = cache.entry(context, spec)
    with cache.lock:
        k = entry["kernels"].get(kernel_name)
        if k is None:
            k = entry["kernels"][kernel_name] = Kernel(entry["program"], entry["source"],
                                                       kernel_name, cache.device)
        return k


# -- buffers -------------------------------------------------------------------------------------
def dummy(context):
    """A 64-byte buffer for the arguments a variant does not read (one per context)."""
    cache = context_cache(context)
    with cache.lock:
        if cache._dummy is None:
            cache._dummy = cl.Buffer(context, cl.mem_flags.READ_WRITE, 64)
        return cache._dummy


class Buffers:
    """Per-frame device buffers from one MemoryPool per context."""

    def __init__(self, context):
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
    cache = context_cache(context)
    with cache.lock:
        if cache._buffers is None:
            cache._buffers = Buffers(context)
        return cache._buffers
