"""Where pyphongcl's compiled kernels are cached on disk, how they are checked, and clearing them
(the locations are pyphongcl/cache_paths.py, the entry checks pyphongcl/cache_entries.py; this
module holds the invoker-cache check, clearing and the `pyphongcl cache` command).

    pyphongcl cache             # the locations and their sizes
    pyphongcl cache --clear     # delete the compiled kernels (the next run rebuilds them)

**One place.** The caches pyphongcl creates live under `root()`: $PYPHONGCL_CACHE_DIR, else
$XDG_CACHE_HOME/pyphongcl, else ~/.cache/pyphongcl. `import pyphongcl` (`configure()`) points
PoCL's kernel cache there (root/pocl) when the user has not set POCL_CACHE_DIR. PoCL reads the
variable once, when it initialises (the first `cl.get_platforms()`), so this is done only when
pyphongcl is imported before pyopencl; otherwise PoCL's own default
($XDG_CACHE_HOME/pocl/kcache) stays. A POCL_CACHE_DIR the user set is used as it is. Either
way the directory in use is checked as below. pyopencl's own binary
cache (used on drivers without a cache of their own; not PoCL, not NVIDIA) is given
root/pyopencl. pyopencl's kernel-invoker cache is a pytools sqlite file under
$XDG_CACHE_HOME/pytools that pyphongcl does not own: it is checked, not moved.

**A damaged file costs a rebuild, never a crash.** PoCL loads whatever its cache holds: a
truncated program.bc makes clCreateKernel fail and poisons the process (PoCL aborts at exit:
"still have references to IRs"), a truncated or garbled kernel .so aborts or crashes at the
first launch. Detection must therefore come before PoCL reads a file, and it does:

- every program is built with a tag define (`ProgramSpec.build_options(cache_tag=...)`) that
  the manifest (root/manifest-*/, one per cache directory, its records in 256 shard files:
  pyphongcl/cache_manifest.py) records with the PoCL entry
  the build wrote and each of its files' size and SHA-1. A build whose manifest record is
  missing gets a fresh tag, so PoCL compiles it anew: an entry nobody recorded (a killed
  process's, an older version's, a lost manifest's) is never loaded;
- before a recorded program is built, its entry's files are compared with the record (its
  program.bc and kernel .so files, tens to hundreds of KB, hashed with SHA-1); files added
  after the record (a kernel .so compiled for a new local size) are checked structurally (an
  ELF whose tables fit in the file). A mismatch removes the entry and the program is rebuilt
  under a new tag;
- each manifest shard carries its own hash: a damaged one is discarded (the programs it
  recorded rebuild once);
- pyopencl's binary cache (where it is used) is checked the same way: its folder for a build
  is known in advance (pyopencl's cache key), so a folder whose files differ from the record,
  or that no record names, is removed before pyopencl reads it. The check, pyopencl's write
  and the record hold a lock against other processes (`KernelCache.entry_lock`; a killed
  holder frees it), and a folder missing from this process's view of the manifest is looked
  up in the file again: two processes sharing the cache never remove each other's folders;
- the invoker sqlite file is checked (`PRAGMA quick_check`) before pyopencl opens it, and
  removed when damaged (pyopencl makes a new one);
- on PoCL, each recorded program's binary (clGetProgramInfo BINARIES, saved at its build in
  root/binaries/) is what a later process creates the program from: given the source, PoCL
  preprocesses it before it looks in its cache (tens of ms a program), given the binary it
  finds the same entry, kernel .so files included. The binary's size and SHA-1 are in the
  entry's record and checked before the driver reads it; it is used only with its entry
  checked as above, and a damaged or refused one is removed and the program built from
  source (which saves it again). Where pyopencl keeps binaries itself, its cache does this.

Each repair is logged once per process through the `logging` logger "pyphongcl.cache": one
WARNING line naming what was rebuilt (later repairs in the same process at INFO).
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import sys
from pathlib import Path

from .cache_entries import (KernelCache, _elf_ok, build_key, kernel_cache,  # noqa: F401
                            pyopencl_guard, _KERNEL_CACHES)
from .cache_paths import (ENV_ROOT, configure, pocl_dir, pyopencl_dir, repaired,  # noqa: F401
                          root, _LOCK, _invoker_files)

# -- pyopencl's invoker cache (pytools sqlite) ------------------------------------------------
_invoker_checked = False


def check_invoker_cache():
    """Before pyopencl opens its invoker cache (at its first Kernel): remove the file if sqlite
    finds it damaged. Once per process; nothing to do once pyopencl has opened it."""
    global _invoker_checked
    if _invoker_checked:
        return
    _invoker_checked = True
    if "pyopencl.invoker" in sys.modules:
        return
    for path in _invoker_files():
        if not _sqlite_ok(path):
            _remove_sqlite(path)
            repaired(f"pyopencl's invoker cache {path} was damaged; removed it (rebuilt)")


def drop_invoker_cache(exc):
    """After pyopencl failed on its invoker cache (`exc`, a sqlite3.DatabaseError) anyway:
    remove the file and forget the module so that the next Kernel opens a fresh one."""
    sys.modules.pop("pyopencl.invoker", None)
    for path in _invoker_files():
        _remove_sqlite(path)
        repaired(f"pyopencl's invoker cache {path} failed ({exc}); removed it (rebuilt)")


def _sqlite_ok(path):
    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            return conn.execute("PRAGMA quick_check").fetchone() == ("ok",)
        finally:
            conn.close()
    except sqlite3.Error:
        return False


def _remove_sqlite(path):
    for p in (path, Path(f"{path}-journal"), Path(f"{path}-wal"), Path(f"{path}-shm")):
        try:
            p.unlink()
        except FileNotFoundError:
            pass



# -- the `pyphongcl cache` command ----------------------------------------------------------------
def locations():
    """[(what, path)] of every compiler cache pyphongcl uses (the root itself first)."""
    pocl = pocl_dir()
    return [("pyphongcl root", root()),
            ("PoCL kernels" + ("" if pocl == root() / "pocl" else " (POCL_CACHE_DIR)"), pocl),
            ("pyopencl binaries", pyopencl_dir()),
            ("program binaries", root() / "binaries")] + \
        [("pyopencl invoker (pytools)", p) for p in _invoker_files()]


def _size(path):
    if path.is_file():
        return path.stat().st_size
    total = 0
    for dirpath, _, names in os.walk(path):
        for n in names:
            try:
                total += os.stat(os.path.join(dirpath, n)).st_size
            except OSError:
                pass
    return total


def clear():
    """Delete the compiler caches pyphongcl uses: PoCL's entries (the XX/ build-hash folders and
    temporary files: a POCL_CACHE_DIR folder itself stays), pyopencl's binaries, the saved
    program binaries, the manifests,
    the invoker sqlite file. Other things under the root (bench.registers' libclc download)
    stay. Returns the paths removed."""
    removed = []
    pocl = pocl_dir()
    if pocl.is_dir():
        for e in pocl.iterdir():
            if (len(e.name) == 2 and e.is_dir()) or e.name.startswith("tempfile"):
                shutil.rmtree(e, ignore_errors=True) if e.is_dir() else e.unlink()
                removed.append(e)
    for d in (pyopencl_dir(), root() / "binaries"):
        if d.is_dir():
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    for p in list(root().glob("manifest-*")) + _invoker_files():
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            _remove_sqlite(p) if p.suffix == ".sqlite" else p.unlink()
        removed.append(p)
    with _LOCK:
        _KERNEL_CACHES.clear()
    return removed


def add_cli(subparsers):
    """Add `pyphongcl cache [--clear]` to an argparse subparsers object."""
    p = subparsers.add_parser(
        "cache", help="show pyphongcl's kernel caches and their sizes; --clear deletes them",
        description="Show where pyphongcl caches compiled kernels (PoCL's kernel cache, "
                    "pyopencl's caches) and their sizes. Root: $PYPHONGCL_CACHE_DIR, else "
                    "$XDG_CACHE_HOME/pyphongcl, else ~/.cache/pyphongcl.")
    p.add_argument("--clear", action="store_true",
                   help="delete them (the next run rebuilds its kernels)")
    return p


def run_cli(args, out=None):
    """Run `pyphongcl cache` for parsed `args`; returns the exit status."""
    out = out or sys.stdout
    if getattr(args, "clear", False):
        removed = clear()
        print(f"removed {len(removed)} cache entr{'y' if len(removed) == 1 else 'ies'} "
              f"({', '.join(str(p) for _, p in locations()[1:3])} and the manifests)", file=out)
        return 0
    for what, path in locations():
        size = f"{_size(path) / 1e6:.1f} MB" if path.exists() else "absent"
        print(f"{what:28s} {path}  {size}", file=out)
    return 0
