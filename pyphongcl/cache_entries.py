"""The checks of PoCL's and pyopencl's on-disk kernel caches (pyphongcl/cache.py's docstring
says why and how): the entry checks before the driver reads a file, against the records of
the manifest (pyphongcl/cache_manifest.py), and the build key."""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import hashlib
import os
import re
import secrets
import shutil
import struct
import threading
from pathlib import Path

from .cache_manifest import Manifest
from .cache_paths import _LOCK, root, pocl_dir, pyopencl_dir, repaired, log

# -- PoCL's kernel cache ------------------------------------------------------------------------
def _sha1(path):
    """The file's SHA-1, None when it is gone (another process removed its entry meanwhile)."""
    try:
        with open(path, "rb") as f:
            return hashlib.sha1(f.read()).hexdigest()
    except FileNotFoundError:
        return None


def _elf_ok(path):
    """Whether `path` is an ELF file whose program and section header tables lie inside it
    (what a truncated or overwritten kernel .so fails)."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
            size = os.fstat(f.fileno()).st_size
    except OSError:
        return False
    if len(head) < 64 or head[:4] != b"\x7fELF" or head[4] != 2 or head[5] not in (1, 2):
        return False
    end = "<" if head[5] == 1 else ">"
    phoff, shoff = struct.unpack(end + "QQ", head[32:48])
    phentsize, phnum, shentsize, shnum = struct.unpack(end + "HHHH", head[54:62])
    return phoff + phnum * phentsize <= size and shoff + shnum * shentsize <= size


def _files(entry):
    """{path relative to the entry: (size, mtime_ns)} of a PoCL entry directory."""
    out = {}
    for dirpath, _, names in os.walk(entry):
        for n in names:
            p = os.path.join(dirpath, n)
            try:
                st = os.stat(p)
            except FileNotFoundError:
                continue
            out[os.path.relpath(p, entry)] = (st.st_size, st.st_mtime_ns)
    return out


#: files PoCL rewrites on every use or that it does not load as code
_VOLATILE = ("last_accessed", "build.log")


class KernelCache:
    """The manifest of one cache directory, PoCL's or pyopencl's binary cache (see the module
    docstring): `prepare`/`built` around a PoCL build, `check_entry`/`record_entry` around a
    build pyopencl caches, `flush` at exit."""

    def __init__(self, directory):
        self.dir = Path(directory)
        tag = hashlib.sha1(str(self.dir.resolve()).encode()).hexdigest()[:12]
        # key -> {"tag", "entry", "label", "files": {rel: [size, sha1]}, optional "binary":
        # [size, sha1] of the program binary saved for that entry}
        self.manifest = Manifest(self.dir, tag)
        self.path = self.manifest.path
        #: the program binaries of this directory's recorded builds (`binary`)
        self.binaries = root() / "binaries" / tag
        self.lock = threading.Lock()
        self.used = {}           # key -> record, the programs this process built

    def prepare(self, key, label):
        """(tag, cold): the tag to build `key` with, its recorded one when the recorded entry
        checks out (cold False: PoCL loads it), else a fresh one (cold True: PoCL compiles
        anew). A damaged entry is removed."""
        with self.lock:
            rec = self.manifest.get(key)
            if rec is not None:
                entry = self.dir / rec["entry"]
                # (the name's shape is checked: it is a path removed when damaged)
                if not _ENTRY.fullmatch(rec["entry"]) or not entry.is_dir():
                    # removed by hand (or by `pyphongcl cache --clear`): just build it anew
                    self._forget(key, rec)
                    return secrets.token_hex(8), True
                bad = self._damaged(entry, rec["files"])
                if bad is None:
                    return rec["tag"], False
                shutil.rmtree(entry, ignore_errors=True)
                self._forget(key, rec)
                repaired(f"the cached build of {label} in {entry} was damaged ({bad}); "
                         "removed it and rebuilt")
            return secrets.token_hex(8), True

    def _forget(self, key, rec):
        """Drop the record of `key` and the binary saved with it (it refers to that entry)."""
        self._binary_path(key, rec["tag"]).unlink(missing_ok=True)
        self.manifest.write({key: None})

    # -- program binaries ------------------------------------------------------------------
    # Given the source, PoCL preprocesses it with clang (its cache key is the preprocessed
    # text) before it finds the entry: tens of ms a program, most of a warm first frame's
    # program loading. Given the program's binary (clGetProgramInfo BINARIES: PoCL's
    # serialised entry, carrying the entry's build hash) it loads in a few ms and finds the
    # same entry, its kernel .so files included. The binary is saved beside the manifest and
    # checked like an entry's files (size and SHA-1 in the record) before the driver reads it.
    def _binary_path(self, key, tag):
        return self.binaries / f"{key}-{tag}.bin"

    def binary(self, key, label):
        """The saved program binary of `key` (bytes) when its file matches its record, else
        None (a damaged file is removed: the program builds from source and saves a new one).
        Call after `prepare` found the entry sound: the binary is only valid with it."""
        with self.lock:
            rec = self.manifest.get(key)
            if rec is None or "binary" not in rec:
                return None
            path = self._binary_path(key, rec["tag"])
            try:
                data = path.read_bytes()
            except OSError:   # removed with its folder: only built from source again
                data = None
            size, sha1 = rec["binary"]
            if data is not None and len(data) == size and hashlib.sha1(data).hexdigest() == sha1:
                return data
            self._drop_binary(key, rec)
            if data is not None:
                repaired(f"the saved binary of {label} in {path} was damaged; removed it "
                         "and rebuilt")
            return None

    def drop_binary(self, key, label, why):
        """The driver refused the saved binary of `key` (`why`): remove it, say so once."""
        with self.lock:
            rec = self.manifest.get(key)
            if rec is not None and "binary" in rec:
                self._drop_binary(key, rec)
                repaired(f"the driver refused the saved binary of {label} ({why}); removed "
                         "it and rebuilt")

    def _drop_binary(self, key, rec):
        self._binary_path(key, rec["tag"]).unlink(missing_ok=True)
        rec = {k: v for k, v in rec.items() if k != "binary"}
        self.manifest.write({key: rec})
        if key in self.used:
            self.used[key] = rec

    def wants_binary(self, key, tag):
        """Whether a build of `key` with `tag` just recorded its entry and has no binary yet."""
        with self.lock:
            rec = self.used.get(key)
            return rec is not None and rec["tag"] == tag and "binary" not in rec

    def save_binary(self, key, tag, data):
        """Save the program binary `data` of the entry recorded for `key` with `tag` (written
        to a temporary name and renamed; a root that cannot be written only loses it)."""
        with self.lock:
            rec = self.used.get(key)
            if rec is None or rec["tag"] != tag or not data:
                return
            path = self._binary_path(key, tag)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_bytes(data)
                os.replace(tmp, path)
            except OSError as exc:
                log.debug("pyphongcl: cannot write %s: %s", path, exc)
                return
            rec = dict(rec, binary=[len(data), hashlib.sha1(data).hexdigest()])
            self.manifest.write({key: rec})
            self.used[key] = rec

    @staticmethod
    def _damaged(entry, recorded):
        """What is wrong with a recorded entry (None: nothing)."""
        present = _files(entry)
        for rel in recorded:
            if rel not in present:
                return f"{rel} missing"
        for rel, (size, _) in present.items():
            if os.path.basename(rel) in _VOLATILE:
                continue
            p = entry / rel
            if rel in recorded:
                if size != recorded[rel][0] or _sha1(p) != recorded[rel][1]:
                    return f"{rel} changed"
            elif rel.endswith(".so") and not _elf_ok(p):
                return f"{rel} is not a whole ELF file"
        return None

    def built(self, key, tag, since_ns, label, kernel_names):
        """Record the PoCL entry of `key`, built with `tag` by a build that started at
        `since_ns` (time.time_ns()). A fresh tag means a fresh entry: the one program.bc
        written since then that no record names and that holds `kernel_names` (none or
        several, when other processes build the same program at the same time: left
        unrecorded, the next run builds it again)."""
        with self.lock:
            rec = self.manifest.get(key)
            if rec is None or rec["tag"] != tag:
                # a cold build: every shard read, to know the entries other builds recorded
                known = {r["entry"] for r in self.manifest.all().values()}
                found = [e for e in _new_entries(self.dir, since_ns)
                         if e not in known and _holds(self.dir / e / "program.bc", kernel_names)]
                if len(found) != 1:
                    return
                files = self._hash(found[0], {})
                if files is None:
                    return
                rec = {"tag": tag, "entry": found[0], "label": label, "files": files}
                self.manifest.write({key: rec})
            self.used[key] = rec

    @contextlib.contextmanager
    def entry_lock(self, entry):
        """Hold the folder `entry` against other processes from `check_entry` to
        `record_entry`: between pyopencl's write of a folder and its record, another process
        would take it for a killed process's unrecorded one and remove it (seen with two test
        workers on one cache). An fcntl lock on one of 16 files per cache: a killed holder
        frees it, and most builds of other folders go on in parallel."""
        stripe = hashlib.sha1(entry.encode()).hexdigest()[0]
        path = self.path.parent / "locks" / f"{self.path.name}-{stripe}.lock"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            lock = open(path, "a")
        except OSError as exc:   # a root that cannot be written: unguarded, as its records
            log.debug("pyphongcl: cannot lock %s: %s", path, exc)
            yield
            return
        with lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            yield

    def check_entry(self, entry, label):
        """Before a build whose cache folder `entry` is known in advance (pyopencl's binary
        cache, `pyopencl_guard`), inside `entry_lock(entry)`: remove the folder unless its
        record vouches for it (a folder nobody recorded may be a killed process's half-written
        one; it only costs a rebuild). Such records are keyed by the folder's name. Returns
        whether a checked folder stays (pyopencl then loads it)."""
        with self.lock:
            path = self.dir / entry
            if not path.is_dir():
                return False
            rec = self.manifest.get(entry)
            if rec is None:
                # another process may have recorded it since this one read the manifest
                rec = self.manifest.reload(entry)
            bad = "not recorded" if rec is None else self._damaged(path, rec["files"])
            if bad is None:
                self.used[entry] = rec
                return True
            shutil.rmtree(path, ignore_errors=True)
            if rec is not None:
                self.manifest.write({entry: None})
                repaired(f"pyopencl's cached build of {label} in {path} was damaged ({bad}); "
                         "removed it and rebuilt")
            return False

    def record_entry(self, entry, label):
        """After that build, still inside `entry_lock(entry)`: record the folder pyopencl
        wrote (if it wrote one)."""
        with self.lock:
            if entry in self.used or not (self.dir / entry).is_dir():
                return
            files = self._hash(entry, {})
            if files is None:
                return
            rec = {"tag": None, "entry": entry, "label": label, "files": files}
            self.manifest.write({entry: rec})
            self.used[entry] = rec

    def _hash(self, entry, known):
        """{rel: [size, sha1]} of the entry's files (`known` ones of the same size kept), None
        when a file vanished while it was read: the entry is being removed, nothing to record."""
        out = {}
        for rel, (size, _) in _files(self.dir / entry).items():
            if os.path.basename(rel) in _VOLATILE:
                continue
            if rel in known and known[rel][0] == size:
                out[rel] = known[rel]
            else:
                digest = _sha1(self.dir / entry / rel)
                if digest is None:
                    return None
                out[rel] = [size, digest]
        return out

    def flush(self):
        """Record the files PoCL added to this process's entries since they were built (the
        kernel .so files, written at a kernel's first launch). Runs at exit."""
        with self.lock:
            update = {}
            for key, rec in self.used.items():
                files = self._hash(rec["entry"], rec["files"])
                if files is not None and files != rec["files"]:
                    update[key] = dict(rec, files=files)
            if update:
                self.manifest.write(update)
                self.used.update(update)


def _holds(path, names):
    """Whether the bitcode file at `path` names every kernel in `names` (its string table)."""
    try:
        data = path.read_bytes()
    except OSError:
        return False
    return all(n.encode() in data for n in names)


#: a PoCL entry's name: its build hash, 20 bytes as letters A-P, the third one a '/'
_ENTRY = re.compile(r"[A-P]{2}/[A-P]{37}")


def _new_entries(directory, since_ns):
    """The PoCL entries ("XX/YYYY...") whose program.bc was written at or after since_ns."""
    out = []
    try:
        tops = [e for e in os.scandir(directory) if len(e.name) == 2 and e.is_dir()]
    except FileNotFoundError:
        return out
    for top in tops:
        for e in os.scandir(top.path):
            try:
                if os.stat(os.path.join(e.path, "program.bc")).st_mtime_ns >= since_ns:
                    name = f"{top.name}/{e.name}"
                    if _ENTRY.fullmatch(name):
                        out.append(name)
            except (FileNotFoundError, NotADirectoryError):
                pass
    return out


_KERNEL_CACHES = {}


def kernel_cache(device):
    """The KernelCache guarding builds for `device` (None: not PoCL, or its cache is off)."""
    import pyopencl as cl

    try:
        if device.platform.name != "Portable Computing Language":
            return None
    except cl.Error:
        return None
    if os.environ.get("POCL_KERNEL_CACHE", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    return _cache_for(pocl_dir())


def pyopencl_guard(context, device, options, text):
    """(KernelCache of pyopencl's binary cache, the build's folder in it) when pyopencl will
    cache this build itself (a driver without its own cache: not PoCL, not NVIDIA), else None.
    The folder is pyopencl's cache key (pyopencl.cache.get_cache_key)."""
    if os.environ.get("PYOPENCL_NO_CACHE", "").strip().lower() in ("1", "true", "yes", "on"):
        return None
    try:
        import pyopencl as cl
        from pyopencl.cache import get_cache_key
        from pyopencl.characterize import has_src_build_cache

        if has_src_build_cache(device):
            return None
        options_bytes = cl.Program._process_build_options(context, list(options))[0]
        entry = get_cache_key(device, options_bytes, text)
    except (ImportError, AttributeError, TypeError):   # another pyopencl: left unguarded
        return None
    return _cache_for(pyopencl_dir()), entry


def _cache_for(directory):
    """The one KernelCache (manifest) of a cache directory in this process."""
    with _LOCK:
        kc = _KERNEL_CACHES.get(directory)
        if kc is None:
            kc = _KERNEL_CACHES[directory] = KernelCache(directory)
        return kc


@atexit.register
def _flush_all():
    for kc in list(_KERNEL_CACHES.values()):
        try:
            kc.flush()
        except (OSError, ValueError, KeyError, TypeError) as exc:   # never fail an exit
            log.debug("pyphongcl: cannot record %s: %s", kc.path, exc)


def build_key(device, options, text):
    """The manifest key of a build: the device, the options and the source."""
    h = hashlib.sha1()
    for part in (device.platform.version, device.name, device.driver_version, " ".join(options),
                 text):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()
