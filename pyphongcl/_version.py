"""pyphongcl.__version__: the version of the code being imported.

A source checkout (pyproject.toml next to the package folder: a git clone on PYTHONPATH, or
an editable install) reads it from that pyproject.toml, so a stale installed copy's metadata
never stands in for the code that runs; an installed wheel reads its package metadata
(importlib.metadata); "0+unknown" where neither exists (e.g. a copied folder).
"""

from __future__ import annotations

import re
from pathlib import Path

UNKNOWN = "0+unknown"


def _from_pyproject(path: Path) -> str | None:
    """[project] version of pyphongcl's pyproject.toml (None for another project's), by a
    plain scan (tomllib is Python 3.11+)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return None
    section, name, found = None, None, None
    for line in text.splitlines():
        head = re.match(r"\s*\[([^\]]+)\]\s*$", line)
        if head:
            section = head.group(1).strip()
            continue
        if section == "project":
            m = re.match(r"\s*(name|version)\s*=\s*[\"']([^\"']+)[\"']", line)
            if m and m.group(1) == "name":
                name = m.group(2)
            elif m:
                found = m.group(2)
    return found if name == "pyphongcl" else None


def version() -> str:
    source = _from_pyproject(Path(__file__).resolve().parent.parent / "pyproject.toml")
    if source is not None:
        return source
    try:
        from importlib.metadata import PackageNotFoundError
        from importlib.metadata import version as dist_version
    except ImportError:  # pragma: no cover - Python < 3.8
        return UNKNOWN
    try:
        return dist_version("pyphongcl")
    except PackageNotFoundError:
        return UNKNOWN
