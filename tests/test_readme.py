"""README.md's examples run as written: every ```python block, in order, in one interpreter
namespace (as a reader pastes them), in a temporary working directory. A traceback points at
the README's own line numbers."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks(text):
    """[(first line number, source)] of every ```python fenced block."""
    blocks = []
    for m in re.finditer(r"^```python[ \t]*\n(.*?)^```[ \t]*$", text, re.S | re.M):
        blocks.append((text.count("\n", 0, m.start(1)) + 1, m.group(1)))
    return blocks


def test_blocks_are_found():
    blocks = python_blocks("a\n```python\nx = 1\n```\ntext\n```python\ny = x\n```\n")
    assert blocks == [(3, "x = 1\n"), (7, "y = x\n")]


def test_readme_python_blocks_run_in_order(tmp_path, monkeypatch, capsys):
    blocks = python_blocks(README.read_text())
    assert len(blocks) >= 3, "the README's examples went missing"
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__readme__"}
    for line, source in blocks:
        # padded so that line numbers in a traceback are the README's
        exec(compile("\n" * (line - 1) + source, str(README), "exec"), namespace)
    out = capsys.readouterr().out
    # `print(shader.last_culling_stats)` prints one summary line, not the per-tile arrays
    stats = [s for s in out.splitlines() if s.startswith("CullingStats(")]
    assert len(stats) == 1 and "[" not in stats[0], out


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
