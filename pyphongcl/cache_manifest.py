"""The kernel-cache manifest of one cache directory (pyphongcl/cache.py's docstring says what
it vouches for): its records, key -> record, in 256 shard files so that a process reads only
the shards of the programs it builds.

    root/manifest-TAG/XX.json    XX: the first two hex digits of sha1(key)
    root/manifest-TAG/lock       held (fcntl) while a shard is rewritten

One file held every record before: a test machine's 5,480 programs made it 3.2 MB, and its
parse took 26-28 ms of every process's first frame (Zen 5). Such a single file, found at
root/manifest-TAG.json, is moved into the shards on first use.

Each shard is {"version", "sha1" of the body, "body": {"pocl_dir", "records"}} with the body
as json.dumps(body, sort_keys=True) writes it, so its hash is checked on the text as read; a
damaged shard is discarded (its programs rebuild) and said so once.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re

from .cache_paths import _MANIFEST_VERSION, log, repaired, root

#: a shard's head, before its body
_HEAD = re.compile(r'\{"version": (?P<version>\d+), "sha1": "(?P<sha1>[0-9a-f]{40})", "body": ')


def shard_of(key):
    """The shard name of a record key (any string: a build key, a pyopencl folder name)."""
    return hashlib.sha1(key.encode()).hexdigest()[:2]


def read_file(path):
    """The records in the manifest file `path` ({} when absent or damaged: said once)."""
    try:
        text = path.read_text()
        head = _HEAD.match(text)
        if head is not None and text.endswith("}"):
            body_text = text[head.end():-1]
            if int(head["version"]) != _MANIFEST_VERSION or \
                    hashlib.sha1(body_text.encode()).hexdigest() != head["sha1"]:
                raise ValueError("its hash does not match")
            return dict(json.loads(body_text)["records"])
        # a file written in another key order (before the head was fixed): checked by
        # serialising its body again
        data = json.loads(text)
        body = json.dumps(data["body"], sort_keys=True)
        if data.get("version") != _MANIFEST_VERSION or \
                hashlib.sha1(body.encode()).hexdigest() != data["sha1"]:
            raise ValueError("its hash does not match")
        return dict(data["body"]["records"])
    except FileNotFoundError:
        return {}
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        repaired(f"the kernel-cache manifest {path} was damaged ({exc}); rebuilding the "
                 "kernels it recorded")
        return {}


class Manifest:
    """The records of the cache directory `directory` (identified by `tag`): `get` a key's
    record (its shard read on first need), `reload` it from the file, `all` of them, `write`
    changes. Not thread-safe: KernelCache calls it under its lock."""

    def __init__(self, directory, tag):
        self.dir = directory
        self.path = root() / f"manifest-{tag}"
        self.single_file = root() / f"manifest-{tag}.json"   # the one-file form, moved in
        self.shards = {}    # shard -> {key: record}, the shards read so far
        self._moved = False

    def get(self, key):
        shard = shard_of(key)
        if shard not in self.shards:
            self._move_single_file()
            self.shards[shard] = read_file(self.path / f"{shard}.json")
        return self.shards[shard].get(key)

    def reload(self, key):
        """The record of `key` as the file holds it now (another process may have written it)."""
        self.shards.pop(shard_of(key), None)
        return self.get(key)

    def all(self):
        """Every record (each shard read once)."""
        self._move_single_file()
        for p in sorted(self.path.glob("??.json")) if self.path.is_dir() else ():
            if p.stem not in self.shards:
                self.shards[p.stem] = read_file(p)
        return {k: r for records in self.shards.values() for k, r in records.items()}

    def write(self, update):
        """Merge `update` (key -> record, or None to drop it) into the files under the lock. A
        root that cannot be written only loses the records (those programs rebuild next run)."""
        try:
            self._merge(update)
        except OSError as exc:
            log.debug("pyphongcl: cannot write %s: %s", self.path, exc)
            for k, rec in update.items():
                records = self.shards.setdefault(shard_of(k), {})
                if rec is None:
                    records.pop(k, None)
                else:
                    records[k] = rec

    def _merge(self, update, keep=False):
        """Write `update` into the shard files under the lock (keep: records already in a
        file win over the update's)."""
        by_shard = {}
        for k, rec in update.items():
            by_shard.setdefault(shard_of(k), {})[k] = rec
        self.path.mkdir(parents=True, exist_ok=True)
        with open(self.path / "lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            for shard, changes in sorted(by_shard.items()):
                path = self.path / f"{shard}.json"
                records = read_file(path)
                for k, rec in changes.items():
                    if rec is None:
                        records.pop(k, None)
                    elif not (keep and k in records):
                        records[k] = rec
                body = json.dumps({"pocl_dir": str(self.dir), "records": records},
                                  sort_keys=True)
                text = (f'{{"version": {_MANIFEST_VERSION}, '
                        f'"sha1": "{hashlib.sha1(body.encode()).hexdigest()}", "body": {body}}}')
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_text(text)
                os.replace(tmp, path)
                self.shards[shard] = records

    def _move_single_file(self):
        """Move the records of a one-file manifest (an older pyphongcl's) into the shards, once
        a process; the file is removed after."""
        if self._moved:
            return
        self._moved = True
        if not self.single_file.exists():
            return
        records = read_file(self.single_file)
        try:
            if records:   # (a record another process wrote meanwhile is the newer one)
                self._merge(records, keep=True)
            self.single_file.unlink(missing_ok=True)
            self.single_file.with_suffix(".lock").unlink(missing_ok=True)
        except OSError as exc:
            log.debug("pyphongcl: cannot move %s: %s", self.single_file, exc)
        self.shards.clear()   # read again from the shards, with the other processes' records
