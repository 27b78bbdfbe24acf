"""Plain-text tables for the benchmark reports (bench.report, bench.accuracy)."""

from __future__ import annotations


def fmt(value, spec):
    """One table cell: "-" for None, strings as they are, numbers with format spec `spec`."""
    if value is None:
        return "-"
    if isinstance(value, str):
        return value
    return format(value, spec)


def format_table(headers, rows, right=None):
    """Plain-text table with aligned columns (text left-aligned, numbers right-aligned)."""
    cols = list(zip(headers, *rows)) if rows else [(h,) for h in headers]
    widths = [max(len(str(c)) for c in col) for col in cols]
    right = right if right is not None else [i > 0 for i in range(len(headers))]
    lines = []
    for row in [headers, ["-" * w for w in widths]] + list(rows):
        cells = [str(c).rjust(w) if r else str(c).ljust(w)
                 for c, w, r in zip(row, widths, right)]
        lines.append("  ".join(cells).rstrip())
    return "\n".join(lines)
