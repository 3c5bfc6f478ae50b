"""Plain aligned text tables for the terminal and the text reports (numbers right-aligned)."""
from __future__ import annotations

from typing import Any


def format_table(headers: list[str], rows: list[list[Any]], floatfmt: str = "{:.3f}") -> str:
    """A plain aligned text table; numbers right-aligned."""
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return floatfmt.format(v)
        return str(v)

    body = [[cell(v) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(headers)]
    def looks_numeric(v: Any) -> bool:
        if isinstance(v, (int, float)):
            return True
        try:
            float(str(v).rstrip("%"))
            return True
        except ValueError:
            return str(v) in ("-", "")

    numeric = [all(looks_numeric(r[i]) for r in rows) if rows else False for i in range(len(headers))]

    def line(vals: list[str]) -> str:
        return "  ".join(v.rjust(w) if num else v.ljust(w) for v, w, num in zip(vals, widths, numeric)).rstrip()

    out = [line(headers), line(["-" * w for w in widths])]
    out += [line(r) for r in body]
    return "\n".join(out)
