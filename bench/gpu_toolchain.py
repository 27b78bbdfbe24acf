"""The offline GPU toolchain bench/registers.py compiles with: clang-19, libclc-19's bitcode
and NVIDIA's ptxas, found where installed or fetched into the user cache on first use.

    clang = find_clang()
    bitcodes = find_libclc(["gfx906", "sm_90"])      # {gpu: .bc path}
    ptxas = find_ptxas()                             # for sm_NN targets

libclc. The builtins come from Debian's libclc-19 package (<gpu>-amdgcn-mesa-mesa3d.bc,
nvptx64--nvidiacl.bc). It conflicts with libclc-15, which Mesa's OpenCL driver needs, so it is
not installed: on first use `apt-get download libclc-19` fetches the .deb into the cache
directory ($XDG_CACHE_HOME or ~/.cache)/pyphongcl/libclc-19 and `dpkg -x` unpacks it there;
later runs reuse it. /usr/lib/clc is used instead when it belongs to an installed libclc-19,
and --libclc DIR (or PYPHONGCL_LIBCLC) names a directory holding the .bc files directly.

ptxas. From NVIDIA's nvidia-cuda-nvcc-cu12 wheel on PyPI (no CUDA install, no GPU, no
driver): on first use `pip download --no-deps nvidia-cuda-nvcc-cu12` fetches the wheel and only
nvidia/cuda_nvcc/bin/ptxas is unpacked, into the cache directory .../pyphongcl/ptxas; --ptxas
PATH (or PYPHONGCL_PTXAS) names one instead.

Each fetch is made atomically (into a temporary directory, then renamed): a run that loses a
race to another uses the winner's copy.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

CLANG = "clang-19"
LIBCLC_PACKAGE = "libclc-19"
PTXAS_WHEEL = "nvidia-cuda-nvcc-cu12"
PTXAS_MEMBER = "nvidia/cuda_nvcc/bin/ptxas"
SYSTEM_CLC = Path("/usr/lib/clc")


class ToolMissing(Exception):
    """clang-19, a libclc bitcode or ptxas cannot be had; the message says what to do."""



def _publish(unpacked, root):
    """Move a finished unpack into place; another process may have put it there first."""
    try:
        os.rename(unpacked, root)
    except OSError:
        if not root.is_dir():
            raise

def is_nvidia(gpu: str) -> bool:
    return gpu.startswith("sm_")


# --------------------------------------------------------------------------- libclc

def bitcode_name(gpu: str) -> str:
    return "nvptx64--nvidiacl.bc" if is_nvidia(gpu) else f"{gpu}-amdgcn-mesa-mesa3d.bc"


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
        _publish(unpacked, root)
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


# --------------------------------------------------------------------------- ptxas

def ptxas_root() -> Path:
    return cache_root().with_name("ptxas")


def _download_ptxas(root: Path) -> None:
    """pip download the nvidia-cuda-nvcc-cu12 wheel; unpack only ptxas into `root` (made
    atomically, as the libclc copy)."""
    root.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=".ptxas-", dir=root.parent))
    try:
        got = subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
                              PTXAS_WHEEL, "-d", str(work)],
                             capture_output=True, text=True, timeout=900)
        wheels = sorted(work.glob(PTXAS_WHEEL.replace("-", "_") + "-*.whl"))
        if got.returncode != 0 or not wheels:
            tail = (got.stderr or got.stdout).strip().splitlines()[-3:]
            raise ToolMissing(f"`pip download {PTXAS_WHEEL}` failed (no network?): "
                              + " | ".join(tail) + "; pass --ptxas PATH")
        unpacked = work / "root"
        with zipfile.ZipFile(wheels[-1]) as wheel:
            wheel.extract(PTXAS_MEMBER, unpacked)
        (unpacked / PTXAS_MEMBER).chmod(0o755)
        _publish(unpacked, root)
    except subprocess.TimeoutExpired as exc:
        raise ToolMissing(f"fetching {PTXAS_WHEEL} timed out: {exc}") from None
    except (KeyError, zipfile.BadZipFile) as exc:
        raise ToolMissing(f"{PTXAS_WHEEL}: no {PTXAS_MEMBER} in the wheel ({exc})") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)


def find_ptxas(path: str | None = None, fetch: bool = True) -> Path:
    """NVIDIA's ptxas: `path` (or PYPHONGCL_PTXAS), else the cached copy from the wheel
    (fetched on first use); raises ToolMissing when it cannot be had."""
    path = path or os.environ.get("PYPHONGCL_PTXAS")
    if path:
        if not os.access(path, os.X_OK):
            raise ToolMissing(f"ptxas {path} is not an executable file")
        return Path(path)
    exe = ptxas_root() / PTXAS_MEMBER
    if not exe.is_file() and fetch:
        _download_ptxas(ptxas_root())
    if not exe.is_file():
        raise ToolMissing(f"no ptxas in {ptxas_root()}; pass --ptxas PATH")
    return exe
