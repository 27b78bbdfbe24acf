"""Register pressure of the exported kernels, read off clang's AMDGPU backend.

    python -m pyphongcl kernels --target gpu --out DIR
    python -m bench.registers DIR [--gpu gfx906,gfx1030] [--min-occupancy 4]
                                  [--hold PREFIX,...] [--jobs 2] [--libclc DIR]

What it measures. Every DIR/NAME.cl is compiled with the options in DIR/NAME.opts by
clang-19 for each --gpu (OpenCL C 1.2, -O3, libclc linked as builtin bitcode), with
-Rpass-analysis=kernel-resource-usage. The backend then reports, per function after register
allocation, the vector registers one lane needs ("VGPRs"), how many of them it had to spill
("VGPRs Spill"), the private scratch memory per lane ("ScratchSize") and the waves a SIMD can
keep resident with that many registers ("Occupancy [waves/SIMD]"). One row per
file x gpu x function is printed: VGPRs, spilled, scratch, occupancy.

Why. Nothing here runs on an AMD GPU: the AMDGPU backend is the one GPU code generator at hand
offline, and it is used as a stand-in. The shading kernels are a light loop of arithmetic over a
pixel's G-buffer values and its light sums, so how many registers they keep live is mostly a
property of the kernel, not of the compiler. NVIDIA and Intel GPUs give a lane a register file
of about the same size (NVIDIA: 64K 32-bit registers per SM, 64 per thread at full occupancy,
255 at most; Intel: 128 GRFs of 32 bytes per hardware thread, 64-128 registers per lane in
SIMD16/SIMD8), so a kernel that spills on gfx906/gfx1030, or that leaves few waves resident
there, will likely spill or run at low occupancy on those too, and then has too few threads in
flight to hide the latency of its G-buffer loads. A kernel change that costs registers shows
up here, on a machine without a GPU.

What is held. The gpu target's kernels must not spill (any VGPR spill fails the run), and the
files named by --hold (by prefix, e.g. the float32 and fast shading variants
shade_phong_fast,shade_phong_float32,shade_blinn_phong_fast,shade_blinn_phong_float32) must
keep at least --min-occupancy waves per SIMD (default 4) on every --gpu. float64 shading is not
held to that: every double takes two 32-bit registers, and those kernels keep 2-3 waves on
gfx906 (a few simpler variants keep 4-5), which is expected and reported, not failed.

Exit status: 0 when everything compiled and held; 1 when a file fails to compile (or reports no
function), a kernel spills, or a held kernel runs below --min-occupancy; 2 when the tools are
missing (clang-19, or the libclc bitcode for a --gpu) or DIR holds no .cl file, with a message
saying what is missing.

libclc. The builtins come from Debian's libclc-19 package, <gpu>-amdgcn-mesa-mesa3d.bc. It
conflicts with libclc-15, which Mesa's OpenCL driver needs, so it is not installed: on first
use `apt-get download libclc-19` fetches the .deb into the cache directory
($XDG_CACHE_HOME or ~/.cache)/pyphongcl/libclc-19 and `dpkg -x` unpacks it there; later runs
reuse it. /usr/lib/clc is used instead when it belongs to an installed libclc-19, and --libclc
DIR (or PYPHONGCL_LIBCLC) names a directory holding the .bc files directly.

SGPR spills (into VGPR lanes, not memory) are not counted as spills. Functions that are not
kernels (called, not inlined) are listed without an occupancy and are only checked for spills.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

CLANG = "clang-19"
LIBCLC_PACKAGE = "libclc-19"
SYSTEM_CLC = Path("/usr/lib/clc")
DEFAULT_GPUS = ("gfx906", "gfx1030")
DEFAULT_MIN_OCCUPANCY = 4
COMPILE_TIMEOUT_S = 600


class ToolMissing(Exception):
    """clang-19 or a libclc bitcode cannot be had; the message says what to do."""


# --------------------------------------------------------------------------- libclc

def bitcode_name(gpu: str) -> str:
    return f"{gpu}-amdgcn-mesa-mesa3d.bc"


def cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pyphongcl" / LIBCLC_PACKAGE


def _system_clc_is_19() -> bool:
    """True when /usr/lib/clc is (at least partly) the installed libclc-19 package; there is
    usually an older libclc there (Mesa's), whose bitcode clang-19 should not link. Without
    dpkg there is no telling which libclc it is: pass --libclc /usr/lib/clc to use it."""
    query = shutil.which("dpkg-query")
    if query is None:
        return False
    try:
        out = subprocess.run([query, "-W", "-f", "${Status}", LIBCLC_PACKAGE],
                             capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    return out.returncode == 0 and out.stdout.strip().endswith(" installed")


def _download_libclc(root: Path) -> None:
    """apt-get download + dpkg -x into `root` (made atomically: a run that loses a race to
    another uses the winner's copy)."""
    for tool in ("apt-get", "dpkg"):
        if shutil.which(tool) is None:
            raise ToolMissing(f"cannot fetch {LIBCLC_PACKAGE}: no {tool} here; pass --libclc DIR "
                              f"(a directory holding {bitcode_name('<gpu>')})")
    root.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=".libclc-", dir=root.parent))
    try:
        got = subprocess.run(["apt-get", "download", LIBCLC_PACKAGE], cwd=work,
                             capture_output=True, text=True, timeout=600)
        debs = sorted(work.glob(f"{LIBCLC_PACKAGE}_*.deb"))
        if got.returncode != 0 or not debs:
            tail = (got.stderr or got.stdout).strip().splitlines()[-3:]
            raise ToolMissing(f"`apt-get download {LIBCLC_PACKAGE}` failed (no network or no "
                              f"such package?): " + " | ".join(tail))
        unpacked = work / "root"
        ex = subprocess.run(["dpkg", "-x", str(debs[0]), str(unpacked)],
                            capture_output=True, text=True, timeout=600)
        if ex.returncode != 0:
            raise ToolMissing(f"`dpkg -x {debs[0].name}` failed: {ex.stderr.strip()}")
        try:
            os.rename(unpacked, root)
        except OSError:
            if not root.is_dir():
                raise
    except subprocess.TimeoutExpired as exc:
        raise ToolMissing(f"fetching {LIBCLC_PACKAGE} timed out: {exc}") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)


def find_libclc(gpus, libclc_dir: str | None = None, fetch: bool = True) -> dict[str, Path]:
    """{gpu: path of its libclc-19 bitcode}; raises ToolMissing when one cannot be had."""
    libclc_dir = libclc_dir or os.environ.get("PYPHONGCL_LIBCLC")
    if libclc_dir:
        dirs = [Path(libclc_dir)]
    else:
        dirs = [SYSTEM_CLC] if _system_clc_is_19() else []
        dirs.append(cache_root() / "usr" / "lib" / "clc")

    def look():
        found = {}
        for gpu in gpus:
            for d in dirs:
                if (d / bitcode_name(gpu)).is_file():
                    found[gpu] = d / bitcode_name(gpu)
                    break
        return found

    found = look()
    missing = [g for g in gpus if g not in found]
    if missing and not libclc_dir and fetch and not cache_root().is_dir():
        _download_libclc(cache_root())
        found = look()
        missing = [g for g in gpus if g not in found]
    if missing:
        where = ", ".join(str(d) for d in dirs)
        raise ToolMissing(f"no libclc bitcode for {', '.join(missing)} "
                          f"({', '.join(bitcode_name(g) for g in missing)}) in {where}; "
                          f"is the gpu name right? (see {LIBCLC_PACKAGE}'s file list)")
    return found


def find_clang() -> str:
    path = shutil.which(CLANG)
    if path is None:
        raise ToolMissing(f"{CLANG} not found on PATH (Debian: apt-get install {CLANG})")
    return path


# --------------------------------------------------------------------------- compiling

@dataclass
class Function:
    name: str
    vgprs: int | None = None
    spilled: int | None = None
    scratch: int | None = None
    occupancy: int | None = None   # None: not a kernel (the backend reports none for callees)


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


def compile_command(clang: str, gpu: str, bitcode: Path, cl_file: Path,
                    opts: list[str]) -> list[str]:
    return [clang, "-x", "cl", "-cl-std=CL1.2", "-target", "amdgcn-mesa-mesa3d",
            f"-mcpu={gpu}", "-nogpulib", "-O3",
            "-Xclang", "-finclude-default-header",
            "-Xclang", "-mlink-builtin-bitcode", "-Xclang", str(bitcode),
            "-Rpass-analysis=kernel-resource-usage", "-S", "-o", os.devnull,
            *opts, str(cl_file)]


def _errors(stderr: str, limit: int = 6) -> str:
    lines = [ln for ln in stderr.splitlines() if "error" in ln or "fatal" in ln]
    lines = lines or [ln for ln in stderr.splitlines() if ln.strip()][-limit:]
    return "\n".join(lines[:limit])


def compile_one(clang: str, gpu: str, bitcode: Path, cl_file: Path) -> Result:
    t0 = time.perf_counter()
    opts_file = cl_file.with_suffix(".opts")
    try:
        opts = shlex.split(opts_file.read_text()) if opts_file.exists() else []
        out = subprocess.run(compile_command(clang, gpu, bitcode, cl_file, opts),
                             capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return Result(cl_file.stem, gpu, False, error=f"timed out after {COMPILE_TIMEOUT_S} s",
                      seconds=time.perf_counter() - t0)
    except (OSError, ValueError) as exc:
        return Result(cl_file.stem, gpu, False, error=str(exc),
                      seconds=time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    if out.returncode != 0:
        return Result(cl_file.stem, gpu, False, error=f"clang exit {out.returncode}: "
                      + _errors(out.stderr), seconds=seconds)
    functions = parse_remarks(out.stderr)
    if not functions:
        return Result(cl_file.stem, gpu, False, error="compiled, but no kernel-resource-usage "
                      "remark (no kernel?)", seconds=seconds)
    return Result(cl_file.stem, gpu, True, functions, seconds=seconds)


def compile_all(files, gpus, bitcodes, clang, jobs=2, progress=None) -> list[Result]:
    """Every file x gpu, `jobs` clang processes at a time; results in file, gpu order."""
    tasks = [(f, g) for f in files for g in gpus]
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(compile_one, clang, g, bitcodes[g], f): (f, g) for f, g in tasks}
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


def problems(results, prefixes, min_occupancy) -> list[str]:
    """One line per reason to exit 1."""
    out = []
    for r in results:
        if not r.ok:
            out.append(f"{r.file} [{r.gpu}]: does not compile: {r.error.splitlines()[0]}")
            continue
        for fn in r.functions:
            if fn.spilled:
                out.append(f"{r.file} [{r.gpu}] {fn.name}: spills {fn.spilled} VGPRs "
                           f"({fn.scratch} bytes/lane of scratch)")
            if (held(r.file, prefixes) and fn.occupancy is not None
                    and fn.occupancy < min_occupancy):
                out.append(f"{r.file} [{r.gpu}] {fn.name}: occupancy {fn.occupancy} "
                           f"< {min_occupancy} waves/SIMD ({fn.vgprs} VGPRs)")
    return out


def _cell(v) -> str:
    return "-" if v is None else str(v)


def table(results, prefixes, min_occupancy) -> str:
    header = ("file", "gpu", "kernel", "VGPRs", "spilled", "scratch", "occupancy", "check")
    rows = []
    for r in results:
        if not r.ok:
            rows.append((r.file, r.gpu, "-", "-", "-", "-", "-", "COMPILE FAILED"))
            continue
        for fn in r.functions:
            flag = []
            if fn.spilled:
                flag.append("SPILL")
            if held(r.file, prefixes) and fn.occupancy is not None:
                flag.append("LOW" if fn.occupancy < min_occupancy else "held")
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
    return "\n".join(lines)


def _group(file: str) -> str:
    """shade_phong_float32_table_point -> shade float32; raster_key64 -> raster."""
    parts = file.split("_")
    if parts[0] == "shade":
        for prec in ("fast", "float32", "float64"):
            if prec in parts:
                return f"shade {prec}"
    return parts[0]


def summary(results, gpus, prefixes, min_occupancy, seconds) -> str:
    files = sorted({r.file for r in results})
    kernels = [(r, fn) for r in results if r.ok for fn in r.functions]
    failed = sum(1 for r in results if not r.ok)
    spilling = sum(1 for _, fn in kernels if fn.spilled)
    low = sum(1 for r, fn in kernels if held(r.file, prefixes) and fn.occupancy is not None
              and fn.occupancy < min_occupancy)
    lines = [f"{len(files)} files x {len(gpus)} gpus ({', '.join(gpus)}): "
             f"{len(kernels)} kernel builds, {failed} failed to compile, {spilling} spilling, "
             f"{low} held below {min_occupancy} waves/SIMD; {seconds:.1f} s"]
    groups = sorted({_group(r.file) for r in results})
    lines.append("per group (kernels only): max VGPRs / min occupancy")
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
                                 description="VGPRs, spills, scratch and occupancy of every "
                                 "DIR/*.cl (with its .opts) on clang-19's AMDGPU backend.")
    ap.add_argument("dir", help="a `pyphongcl kernels --out` directory")
    ap.add_argument("--gpu", default=",".join(DEFAULT_GPUS),
                    help="comma-separated AMDGPU targets (default %(default)s)")
    ap.add_argument("--min-occupancy", type=int, default=DEFAULT_MIN_OCCUPANCY,
                    help="waves/SIMD the --hold files must keep (default %(default)s)")
    ap.add_argument("--hold", default="",
                    help="comma-separated file-name prefixes held to --min-occupancy")
    ap.add_argument("--jobs", type=int, default=2, help="clang processes at a time (default 2)")
    ap.add_argument("--libclc", default=None,
                    help="directory holding <gpu>-amdgcn-mesa-mesa3d.bc (default: libclc-19 "
                         "from /usr/lib/clc if installed, else fetched into the cache)")
    ap.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    args = ap.parse_args(argv)

    gpus = _csv(args.gpu)
    prefixes = _csv(args.hold)
    directory = Path(args.dir)
    files = sorted(directory.glob("*.cl"))
    if not gpus:
        ap.error("--gpu names no target")
    if not directory.is_dir():
        print(f"registers: {directory} is not a directory", file=sys.stderr)
        return 2
    if not files:
        print(f"registers: no .cl files in {directory}", file=sys.stderr)
        return 2
    try:
        clang = find_clang()
        bitcodes = find_libclc(gpus, args.libclc)
    except ToolMissing as exc:
        print(f"registers: {exc}", file=sys.stderr)
        return 2

    progress = None
    if not args.no_progress and sys.stderr.isatty():
        def progress(done, total):
            print(f"\rcompiling {done}/{total}", end="" if done < total else "\n",
                  file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    results = compile_all(files, gpus, bitcodes, clang, jobs=args.jobs, progress=progress)
    seconds = time.perf_counter() - t0

    print(table(results, prefixes, args.min_occupancy))
    print()
    print(summary(results, gpus, prefixes, args.min_occupancy, seconds))
    bad = problems(results, prefixes, args.min_occupancy)
    if bad:
        print()
        print(f"FAIL: {len(bad)} problem(s)")
        for line in bad:
            print("  " + line)
        return 1
    print("OK: no spills" + (f", held kernels at >= {args.min_occupancy} waves/SIMD"
                             if prefixes else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
