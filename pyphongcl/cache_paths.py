"""Where pyphongcl's caches live (root(), PoCL's and pyopencl's folders) and how a repair is
reported; the checks are in pyphongcl/cache_entries.py, the command in pyphongcl/cache.py."""

from __future__ import annotations

import glob
import logging
import os
import sys
import threading
from pathlib import Path

log = logging.getLogger("pyphongcl.cache")

#: the library's cache root when set (else $XDG_CACHE_HOME/pyphongcl, else ~/.cache/pyphongcl)
ENV_ROOT = "PYPHONGCL_CACHE_DIR"
_MANIFEST_VERSION = 1
_LOCK = threading.Lock()
_warned = False


def root():
    """The directory holding everything pyphongcl caches (see the module docstring)."""
    if os.environ.get(ENV_ROOT):
        return Path(os.environ[ENV_ROOT]).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "pyphongcl"


def configure():
    """Point PoCL's kernel cache at root()/pocl unless the user chose POCL_CACHE_DIR or
    pyopencl is already imported (PoCL may have read its variables: the checks must look where
    PoCL writes). Runs at `import pyphongcl`."""
    if not os.environ.get("POCL_CACHE_DIR") and "pyopencl" not in sys.modules:
        os.environ["POCL_CACHE_DIR"] = str(root() / "pocl")


def pocl_dir():
    """PoCL's kernel cache directory as PoCL 3 resolves it."""
    if os.environ.get("POCL_CACHE_DIR"):
        return Path(os.environ["POCL_CACHE_DIR"]).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "pocl" / "kcache"


def pyopencl_dir():
    """The cache_dir pyphongcl gives pyopencl's binary cache (drivers without their own)."""
    return root() / "pyopencl"


def _pytools_dir():
    # the container pytools' PersistentDicts use (pytools/persistent_dict.py)
    if sys.platform == "darwin" and os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]) / "pytools"
    import platformdirs
    return Path(platformdirs.user_cache_dir("pytools", "pytools"))


def _invoker_files():
    version = ".".join(str(i) for i in sys.version_info)
    return sorted(Path(p) for p in glob.glob(str(
        _pytools_dir() / f"pdict-*pyopencl-invoker-cache*-{version}.sqlite")))


def repaired(what):
    """Report one repair: the first of the process as a WARNING line, later ones at INFO."""
    global _warned
    with _LOCK:
        first, _warned = not _warned, True
    log.log(logging.WARNING if first else logging.INFO, "pyphongcl: %s", what)
