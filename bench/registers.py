"""Register pressure of the exported kernels, read off clang's AMDGPU backend and NVIDIA's ptxas.

    python -m pyphongcl kernels --target gpu --out DIR
    python -m bench.registers DIR [--gpu gfx906,gfx1030,sm_90] [--min-occupancy 4]
                                  [--min-warps 32] [--hold PREFIX,...] [--jobs 2]
                                  [--libclc DIR] [--ptxas PATH]

What it measures. Every DIR/NAME.cl is compiled with the options in DIR/NAME.opts by
clang-19 for each --gpu (OpenCL C 1.2, -O3, libclc linked as builtin bitcode). One row per
file x gpu x function is printed: registers, spilled, scratch, occupancy.
  AMD (gfxNNN): clang's AMDGPU backend with -Rpass-analysis=kernel-resource-usage reports, per
    function after register allocation, the vector registers one lane needs ("VGPRs"), how many
    of them it had to spill ("VGPRs Spill"), the private scratch memory per lane
    ("ScratchSize") and the waves a SIMD can keep resident ("Occupancy [waves/SIMD]", of 10 on
    gfx906, 16 on gfx1030).
  NVIDIA (sm_NN, e.g. sm_90 = H100): clang's NVPTX backend (target nvptx64-nvidia-nvcl, libclc's
    nvptx64--nvidiacl.bc) writes PTX, and NVIDIA's own ptxas -v (the assembler the driver runs)
    reports per kernel the registers per thread, the bytes of spill stores and the stack frame.
    Occupancy is resident warps per SM, from the registers alone (nvidia_warps): 65536
    registers per SM, allocated per warp in units of 256, work-groups of 64 work-items
    (pyphongcl's PREFERRED_LOCAL_SIZE), at most 64 warps (sm_90) and 32 groups per SM.

Why. Nothing here runs on a GPU: the backends are the GPU code generators at hand offline. The
shading kernels are a light loop of arithmetic over a pixel's G-buffer values and its light
sums, so how many registers they keep live is mostly a property of the kernel; a kernel that
spills, or leaves few waves or warps resident, has too few threads in flight to hide the
latency of its G-buffer loads. A kernel change that costs registers shows up here, on a
machine without a GPU; a kernel that does not compile for a GPU compiler fails here.

What is held. The gpu target's kernels must compile and not spill (any spill fails the run),
and the files named by --hold (by prefix, e.g. the float32 and fast shading variants) must keep
at least --min-occupancy waves per SIMD (default 4) on every AMD --gpu and --min-warps resident
warps per SM (default 32) on every NVIDIA --gpu. float64 shading is not held: every double
takes two 32-bit registers; its figures are reported, not failed.

Exit status: 0 when everything compiled and held; 1 when a file fails to compile (or reports no
function), a kernel spills, or a held kernel runs below its occupancy floor; 2 when the tools
are missing (clang-19, the libclc bitcode for a --gpu, ptxas for an sm_NN) or DIR holds no .cl
file, with a message saying what is missing.

The toolchain (clang-19, libclc-19's bitcode, ptxas) is found or fetched by
bench/gpu_toolchain.py.

SGPR spills (into VGPR lanes, not memory) are not counted as spills. Functions that are not
kernels (called, not inlined) are listed without an occupancy and are only checked for spills.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from .gpu_toolchain import (CLANG, ToolMissing, find_clang, find_libclc,  # noqa: F401
                            find_ptxas, is_nvidia)

DEFAULT_GPUS = ("gfx906", "gfx1030", "sm_90")
DEFAULT_MIN_OCCUPANCY = 4
DEFAULT_MIN_WARPS = 32
COMPILE_TIMEOUT_S = 600

#: NVIDIA register file and warp limits per SM, by architecture (CUDA C Programming Guide,
#: "Compute Capabilities", table "Technical Specifications per Compute Capability")
NVIDIA_SM = {"sm_70": dict(regs=65536, warps=64, groups=32),
             "sm_75": dict(regs=65536, warps=32, groups=16),
             "sm_80": dict(regs=65536, warps=64, groups=32),
             "sm_86": dict(regs=65536, warps=48, groups=16),
             "sm_89": dict(regs=65536, warps=48, groups=24),
             "sm_90": dict(regs=65536, warps=64, groups=32)}
#: work-items per work-group the occupancy model assumes (pyphongcl._cl.PREFERRED_LOCAL_SIZE)
GROUP_SIZE = 64


# --------------------------------------------------------------------------- compiling

@dataclass
class Function:
    name: str
    vgprs: int | None = None       # AMD: VGPRs per lane; NVIDIA: registers per thread
    spilled: int | None = None     # AMD: VGPRs spilled; NVIDIA: bytes of spill stores
    scratch: int | None = None     # AMD: scratch bytes per lane; NVIDIA: stack frame bytes
    occupancy: int | None = None   # AMD: waves/SIMD; NVIDIA: warps/SM; None: not a kernel


@dataclass
class Result:
    file: str                      # stem of DIR/NAME.cl
    gpu: str
    ok: bool
    functions: list[Function] = field(default_factory=list)
    error: str = ""
    seconds: float = 0.0


_FIELDS = {"VGPRs": "vgprs", "VGPRs Spill": "spilled",
           "ScratchSize [bytes/lane]": "scratch", "Occupancy [waves/SIMD]": "occupancy"}
_KEY = re.compile(r"remark:\s+(?P<key>.+?):\s*(?P<value>\S+)\s*"
                  r"\[-Rpass-analysis=kernel-resource-usage\]\s*$")


def parse_remarks(stderr: str) -> list[Function]:
    """The kernel-resource-usage remarks on clang's stderr, one Function per 'Function Name'."""
    functions: list[Function] = []
    for line in stderr.splitlines():
        m = _KEY.search(line)
        if not m:
            continue
        key, value = m.group("key").strip(), m.group("value")
        if key == "Function Name":
            functions.append(Function(value))
        elif functions and key in _FIELDS:
            try:
                setattr(functions[-1], _FIELDS[key], int(value))
            except ValueError:
                pass
    return functions


def nvidia_warps(registers: int, gpu: str = "sm_90", group: int = GROUP_SIZE) -> int:
    """Resident warps per SM for a kernel of `registers` per thread in work-groups of `group`:
    registers are allocated per warp in units of 256 (8 per thread), whole groups at a time."""
    sm = NVIDIA_SM[gpu]
    per_warp = -(-max(registers, 1) * 32 // 256) * 256
    warps_per_group = -(-group // 32)
    groups = min(sm["regs"] // (per_warp * warps_per_group), sm["warps"] // warps_per_group,
                 sm["groups"])
    return groups * warps_per_group


_PTX_ENTRY = re.compile(r"Compiling entry function '(?P<name>[^']+)'")
_PTX_FUNC = re.compile(r"Function properties for (?P<name>\S+)")
_PTX_STACK = re.compile(r"(?P<stack>\d+) bytes stack frame, (?P<spill>\d+) bytes spill stores")
_PTX_REGS = re.compile(r"Used (?P<regs>\d+) registers")


def parse_ptxas(stderr: str, gpu: str = "sm_90") -> list[Function]:
    """ptxas -v's report: one Function per entry function (a kernel: registers, spill stores,
    stack frame, warps per SM) and per called function (spills and stack only)."""
    functions: dict[str, Function] = {}
    entries: set[str] = set()
    current = None
    for line in stderr.splitlines():
        m = _PTX_ENTRY.search(line) or _PTX_FUNC.search(line)
        if m:
            name = m.group("name")
            current = functions.setdefault(name, Function(name))
            if _PTX_ENTRY.search(line):
                entries.add(name)
            continue
        if current is None:
            continue
        m = _PTX_STACK.search(line)
        if m:
            current.scratch, current.spilled = int(m.group("stack")), int(m.group("spill"))
        m = _PTX_REGS.search(line)
        if m:
            current.vgprs = int(m.group("regs"))
            if current.name in entries:
                current.occupancy = nvidia_warps(current.vgprs, gpu)
    return list(functions.values())


def compile_command(clang: str, gpu: str, bitcode: Path, cl_file: Path,
                    opts: list[str], out: str = os.devnull) -> list[str]:
    common = ["-x", "cl", "-cl-std=CL1.2", "-O3", "-Xclang", "-finclude-default-header",
              "-Xclang", "-mlink-builtin-bitcode", "-Xclang", str(bitcode)]
    if is_nvidia(gpu):
        # libclc's nvptx bitcode is built for triple nvptx64-unknown-nvidiacl: the same target,
        # spelt differently (the linker's warning says only that)
        return [clang, *common, "-target", "nvptx64-nvidia-nvcl", "-Xclang", "-target-cpu",
                "-Xclang", gpu, "-Wno-linker-warnings", "-S", "-o", out, *opts, str(cl_file)]
    return [clang, *common, "-target", "amdgcn-mesa-mesa3d", f"-mcpu={gpu}", "-nogpulib",
            "-Rpass-analysis=kernel-resource-usage", "-S", "-o", out, *opts, str(cl_file)]


def _errors(stderr: str, limit: int = 6) -> str:
    lines = [ln for ln in stderr.splitlines() if "error" in ln or "fatal" in ln]
    lines = lines or [ln for ln in stderr.splitlines() if ln.strip()][-limit:]
    return "\n".join(lines[:limit])


def _compile(clang, gpu, bitcode, cl_file, opts, ptxas):
    """(functions, error): clang's remarks (AMD), or clang to PTX then ptxas -v (NVIDIA)."""
    if not is_nvidia(gpu):
        out = subprocess.run(compile_command(clang, gpu, bitcode, cl_file, opts),
                             capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
        if out.returncode != 0:
            return [], f"clang exit {out.returncode}: " + _errors(out.stderr)
        return parse_remarks(out.stderr), ""
    with tempfile.TemporaryDirectory(prefix="registers-") as tmp:
        ptx = os.path.join(tmp, cl_file.stem + ".ptx")
        out = subprocess.run(compile_command(clang, gpu, bitcode, cl_file, opts, ptx),
                             capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
        if out.returncode != 0:
            return [], f"clang exit {out.returncode}: " + _errors(out.stderr)
        asm = subprocess.run([str(ptxas), f"-arch={gpu}", "-v", ptx, "-o", os.devnull],
                             capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
        if asm.returncode != 0:
            return [], f"ptxas exit {asm.returncode}: " + _errors(asm.stderr)
        return parse_ptxas(asm.stderr, gpu), ""


def compile_one(clang: str, gpu: str, bitcode: Path, cl_file: Path,
                ptxas: Path | None = None) -> Result:
    t0 = time.perf_counter()
    opts_file = cl_file.with_suffix(".opts")
    try:
        opts = shlex.split(opts_file.read_text()) if opts_file.exists() else []
        functions, error = _compile(clang, gpu, bitcode, cl_file, opts, ptxas)
    except subprocess.TimeoutExpired:
        return Result(cl_file.stem, gpu, False, error=f"timed out after {COMPILE_TIMEOUT_S} s",
                      seconds=time.perf_counter() - t0)
    except (OSError, ValueError) as exc:
        return Result(cl_file.stem, gpu, False, error=str(exc),
                      seconds=time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    if error:
        return Result(cl_file.stem, gpu, False, error=error, seconds=seconds)
    if not functions:
        return Result(cl_file.stem, gpu, False, error="compiled, but no resource-usage "
                      "report (no kernel?)", seconds=seconds)
    return Result(cl_file.stem, gpu, True, functions, seconds=seconds)


def compile_all(files, gpus, bitcodes, clang, jobs=2, progress=None, ptxas=None) -> list[Result]:
    """Every file x gpu, `jobs` compiles at a time; results in file, gpu order."""
    tasks = [(f, g) for f in files for g in gpus]
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(compile_one, clang, g, bitcodes[g], f, ptxas): (f, g)
                   for f, g in tasks}
        done = 0
        results = {}
        for fut in concurrent.futures.as_completed(futures):
            results[futures[fut]] = fut.result()
            done += 1
            if progress:
                progress(done, len(tasks))
    return [results[t] for t in tasks]


# --------------------------------------------------------------------------- verdict

def held(file: str, prefixes) -> bool:
    return any(file.startswith(p) for p in prefixes)


def floor_of(gpu: str, min_occupancy: int, min_warps: int) -> int:
    """The occupancy a held kernel must keep on `gpu`: waves/SIMD (AMD) or warps/SM (NVIDIA)."""
    return min_warps if is_nvidia(gpu) else min_occupancy


def _unit(gpu: str) -> str:
    return "warps/SM" if is_nvidia(gpu) else "waves/SIMD"


def problems(results, prefixes, min_occupancy, min_warps=DEFAULT_MIN_WARPS) -> list[str]:
    """One line per reason to exit 1."""
    out = []
    for r in results:
        if not r.ok:
            out.append(f"{r.file} [{r.gpu}]: does not compile: {r.error.splitlines()[0]}")
            continue
        least = floor_of(r.gpu, min_occupancy, min_warps)
        for fn in r.functions:
            if fn.spilled:
                what = "bytes of spill stores" if is_nvidia(r.gpu) else "VGPRs"
                out.append(f"{r.file} [{r.gpu}] {fn.name}: spills {fn.spilled} {what} "
                           f"({fn.scratch} bytes of scratch)")
            if held(r.file, prefixes) and fn.occupancy is not None and fn.occupancy < least:
                out.append(f"{r.file} [{r.gpu}] {fn.name}: occupancy {fn.occupancy} "
                           f"< {least} {_unit(r.gpu)} ({fn.vgprs} registers)")
    return out


def _cell(v) -> str:
    return "-" if v is None else str(v)


def table(results, prefixes, min_occupancy, min_warps=DEFAULT_MIN_WARPS) -> str:
    header = ("file", "gpu", "kernel", "VGPRs", "spilled", "scratch", "occupancy", "check")
    rows = []
    for r in results:
        if not r.ok:
            rows.append((r.file, r.gpu, "-", "-", "-", "-", "-", "COMPILE FAILED"))
            continue
        least = floor_of(r.gpu, min_occupancy, min_warps)
        for fn in r.functions:
            flag = []
            if fn.spilled:
                flag.append("SPILL")
            if held(r.file, prefixes) and fn.occupancy is not None:
                flag.append("LOW" if fn.occupancy < least else "held")
            rows.append((r.file, r.gpu, fn.name, _cell(fn.vgprs), _cell(fn.spilled),
                         _cell(fn.scratch), _cell(fn.occupancy), " ".join(flag)))
    widths = [max(len(str(row[i])) for row in [header, *rows]) for i in range(len(header))]
    numeric = {3, 4, 5, 6}

    def fmt(row):
        cells = [str(c).rjust(w) if i in numeric else str(c).ljust(w)
                 for i, (c, w) in enumerate(zip(row, widths))]
        return "  ".join(cells).rstrip()

    lines = [fmt(header), "  ".join("-" * w for w in widths).rstrip()]
    lines += [fmt(row) for row in rows]
    lines.append("(VGPRs: per lane on AMD, registers per thread on NVIDIA; spilled: VGPRs on "
                 "AMD, bytes of spill stores on NVIDIA; occupancy: waves/SIMD on AMD, "
                 "warps/SM on NVIDIA)")
    return "\n".join(lines)


def _group(file: str) -> str:
    """shade_phong_float32_table_point -> shade float32; raster_key64 -> raster."""
    parts = file.split("_")
    if parts[0] == "shade":
        for prec in ("fast", "float32", "float64"):
            if prec in parts:
                return f"shade {prec}"
    return parts[0]


def summary(results, gpus, prefixes, min_occupancy, seconds,
            min_warps=DEFAULT_MIN_WARPS) -> str:
    files = sorted({r.file for r in results})
    kernels = [(r, fn) for r in results if r.ok for fn in r.functions]
    failed = sum(1 for r in results if not r.ok)
    spilling = sum(1 for _, fn in kernels if fn.spilled)
    low = sum(1 for r, fn in kernels if held(r.file, prefixes) and fn.occupancy is not None
              and fn.occupancy < floor_of(r.gpu, min_occupancy, min_warps))
    floors = []
    if any(not is_nvidia(g) for g in gpus):
        floors.append(f"{min_occupancy} waves/SIMD")
    if any(is_nvidia(g) for g in gpus):
        floors.append(f"{min_warps} warps/SM")
    lines = [f"{len(files)} files x {len(gpus)} gpus ({', '.join(gpus)}): "
             f"{len(kernels)} kernel builds, {failed} failed to compile, {spilling} spilling, "
             f"{low} held below {' / '.join(floors)}; {seconds:.1f} s"]
    groups = sorted({_group(r.file) for r in results})
    lines.append("per group (kernels only): max registers / min occupancy")
    width = max(len(g) for g in groups) if groups else 0
    for g in groups:
        cells = []
        for gpu in gpus:
            fns = [fn for r, fn in kernels if r.gpu == gpu and _group(r.file) == g
                   and fn.occupancy is not None]
            if fns:
                cells.append(f"{gpu} {max(fn.vgprs or 0 for fn in fns):>3} / "
                             f"{min(fn.occupancy for fn in fns):>2}")
            else:
                cells.append(f"{gpu}   - /  -")
        lines.append(f"  {g.ljust(width)}  " + "   ".join(cells))
    return "\n".join(lines)


# --------------------------------------------------------------------------- command line

def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.registers",
                                 description="Registers, spills, scratch and occupancy of every "
                                 "DIR/*.cl (with its .opts) on clang-19's AMDGPU backend and "
                                 "NVIDIA's ptxas.")
    ap.add_argument("dir", help="a `pyphongcl kernels --out` directory")
    ap.add_argument("--gpu", default=",".join(DEFAULT_GPUS),
                    help="comma-separated targets: AMD gfxNNN, NVIDIA sm_NN "
                         f"({', '.join(NVIDIA_SM)}) (default %(default)s)")
    ap.add_argument("--min-occupancy", type=int, default=DEFAULT_MIN_OCCUPANCY,
                    help="waves/SIMD the --hold files must keep on AMD (default %(default)s)")
    ap.add_argument("--min-warps", type=int, default=DEFAULT_MIN_WARPS,
                    help="resident warps/SM the --hold files must keep on NVIDIA "
                         "(default %(default)s)")
    ap.add_argument("--hold", default="",
                    help="comma-separated file-name prefixes held to the occupancy floors")
    ap.add_argument("--jobs", type=int, default=2, help="compiles at a time (default 2)")
    ap.add_argument("--libclc", default=None,
                    help="directory holding the libclc-19 .bc files (default: libclc-19 "
                         "from /usr/lib/clc if installed, else fetched into the cache)")
    ap.add_argument("--ptxas", default=None,
                    help="NVIDIA's ptxas (default: from the nvidia-cuda-nvcc-cu12 wheel, "
                         "fetched into the cache)")
    ap.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    args = ap.parse_args(argv)

    gpus = _csv(args.gpu)
    prefixes = _csv(args.hold)
    directory = Path(args.dir)
    files = sorted(directory.glob("*.cl"))
    if not gpus:
        ap.error("--gpu names no target")
    unknown = [g for g in gpus if is_nvidia(g) and g not in NVIDIA_SM]
    if unknown:
        ap.error(f"--gpu: no occupancy model for {', '.join(unknown)} "
                 f"(known: {', '.join(NVIDIA_SM)})")
    if not directory.is_dir():
        print(f"registers: {directory} is not a directory", file=sys.stderr)
        return 2
    if not files:
        print(f"registers: no .cl files in {directory}", file=sys.stderr)
        return 2
    try:
        clang = find_clang()
        bitcodes = find_libclc(gpus, args.libclc)
        ptxas = find_ptxas(args.ptxas) if any(is_nvidia(g) for g in gpus) else None
    except ToolMissing as exc:
        print(f"registers: {exc}", file=sys.stderr)
        return 2

    progress = None
    if not args.no_progress and sys.stderr.isatty():
        def progress(done, total):
            print(f"\rcompiling {done}/{total}", end="" if done < total else "\n",
                  file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    results = compile_all(files, gpus, bitcodes, clang, jobs=args.jobs, progress=progress,
                          ptxas=ptxas)
    seconds = time.perf_counter() - t0

    print(table(results, prefixes, args.min_occupancy, args.min_warps))
    print()
    print(summary(results, gpus, prefixes, args.min_occupancy, seconds, args.min_warps))
    bad = problems(results, prefixes, args.min_occupancy, args.min_warps)
    if bad:
        print()
        print(f"FAIL: {len(bad)} problem(s)")
        for line in bad:
            print("  " + line)
        return 1
    print("OK: no spills" + (f", held kernels at >= {args.min_occupancy} waves/SIMD (AMD), "
                             f">= {args.min_warps} warps/SM (NVIDIA)" if prefixes else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
