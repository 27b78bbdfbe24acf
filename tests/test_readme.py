"""The README's and the docs' examples run as written: every ```python block of a page, in
order, in one interpreter namespace per page (as a reader pastes them), in a temporary working
directory. The README and each docs/*.md page are self-contained. A traceback points at the
page's own line numbers. (The gallery's scripts run in the docs build, .ci/docs.)"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
DOC_PAGES = sorted(p for p in DOCS.glob("*.md"))


def python_blocks(text):
    """[(first line number, source)] of every ```python fenced block."""
    blocks = []
    for m in re.finditer(r"^```python[ \t]*\n(.*?)^```[ \t]*$", text, re.S | re.M):
        blocks.append((text.count("\n", 0, m.start(1)) + 1, m.group(1)))
    return blocks


def json_blocks(text):
    """[(first line number, source)] of every ```json fenced block."""
    return [(text.count("\n", 0, m.start(1)) + 1, m.group(1))
            for m in re.finditer(r"^```json[ \t]*\n(.*?)^```[ \t]*$", text, re.S | re.M)]


def run_page(path, tmp_path, monkeypatch):
    """Run a page's python blocks in order in one namespace; returns how many ran."""
    blocks = python_blocks(path.read_text())
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__readme__"}
    for line, source in blocks:
        # padded so that line numbers in a traceback are the page's
        exec(compile("\n" * (line - 1) + source, str(path), "exec"), namespace)
    return len(blocks)


def test_blocks_are_found():
    blocks = python_blocks("a\n```python\nx = 1\n```\ntext\n```python\ny = x\n```\n")
    assert blocks == [(3, "x = 1\n"), (7, "y = x\n")]


def test_readme_python_blocks_run_in_order(tmp_path, monkeypatch):
    assert run_page(README, tmp_path, monkeypatch) >= 1, "the README's example went missing"


def test_docs_pages_have_examples():
    # the README's examples of before the docs site moved to these pages: each still has its
    # example (a page losing all of its blocks would silently drop them from this test)
    with_blocks = {p.name for p in DOC_PAGES if python_blocks(p.read_text())}
    assert {"getting-started.md", "gbuffers.md", "lights.md", "precision.md", "shadows.md",
            "scenes.md", "output.md"} <= with_blocks, with_blocks


@pytest.mark.parametrize("page", [p for p in DOC_PAGES if python_blocks(p.read_text())],
                         ids=lambda p: p.name)
def test_docs_python_blocks_run_in_order(page, tmp_path, monkeypatch, capsys):
    run_page(page, tmp_path, monkeypatch)
    out = capsys.readouterr().out
    if page.name == "lights.md":
        # `print(shader.last_culling_stats)` prints one summary line, not the per-tile arrays
        stats = [s for s in out.splitlines() if s.startswith("CullingStats(")]
        assert len(stats) == 1 and "[" not in stats[0], out


@pytest.mark.parametrize("page", [p for p in [README, *DOC_PAGES] if json_blocks(p.read_text())],
                         ids=lambda p: p.name)
def test_docs_settings_files_load(page, tmp_path):
    # a settings file shown in the docs is one `--config` accepts, every key of it
    from pyphongcl.config import load_config

    for line, source in json_blocks(page.read_text()):
        path = tmp_path / f"settings_{line}.json"
        path.write_text(source)
        cfg = load_config(path)
        assert cfg["lights"] and cfg["materials"], f"{page.name}:{line}"


def test_culling_stats_repr_is_one_line():
    from pyphongcl.culling import CullingStats

    counts = np.arange(12, dtype=np.int32).reshape(3, 4) * 100        # 0 .. 1100 lights
    valid = np.full((3, 4), 256, np.int32)
    valid[0, 0] = 0                                                   # one empty tile
    stats = CullingStats((16, 16), counts, valid, capacity=1024, overflow_tiles=1,
                         coarse_overflow_tiles=0, n_ranged=1100, n_unranged=3)
    text = repr(stats)
    assert "\n" not in text and len(text) < 300 and "array" not in text
    assert text == (
        "CullingStats(4x3 tiles of 16x16 px (11 with pixels), 1100 ranged + 3 unranged lights, "
        "lights per tile mean 600.0 max 1100, 1 overflowed tiles (capacity 1024), "
        f"0 overflowed coarse tiles, {stats.evaluations:,} light-pixel evaluations)")
    assert str(stats) == text
