"""The report: one self-contained HTML file (figures embedded as PNG, no scripts, no network),
plus the same figures as PNG files and the tables as CSV files beside it.

A report folder is written as a whole (`perigon.fileio.staged_folder`): every file is first written
into a temporary folder; a new report folder is then renamed into place in one step, an existing one
gets its files replaced with the HTML page last, so an interrupted run never leaves a report that
refers to missing or half-written files; the temporary folder is removed whatever happens.
"""
from __future__ import annotations

import base64
import csv
import html
import io
from pathlib import Path


def _csv(headers: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(headers)
    for r in rows:
        w.writerow([f"{v:.6f}" if isinstance(v, float) else v for v in r])
    return buf.getvalue()


def table_html(headers: list[str], rows: list[list], floatfmt: str = "{:.3f}") -> str:
    def cell(v):
        if isinstance(v, float):
            return floatfmt.format(v)
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def img_html(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"><figcaption>{html.escape(alt)}</figcaption></figure>'


STYLE = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.45}
table{border-collapse:collapse;margin:0.8em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:0.25em 0.6em;text-align:right}
th{background:#f2f2f2}
td:first-child,th:first-child{text-align:left}
figure{margin:1em 0}
img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:0.85em;color:#555}
.note{background:#fff8e1;border-left:4px solid #f0b400;padding:0.5em 0.8em}
code{background:#f5f5f5;padding:0 0.2em}
"""


def page(title: str, sections: list[str]) -> str:
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>"
            f"<h1>{html.escape(title)}</h1>" + "".join(sections) + "</body></html>\n")


def write_report_folder(out: str | Path, files: dict[str, bytes | str]) -> list[Path]:
    """Write ``files`` (name -> content) into ``out`` as a whole (see module docstring)."""
    from ..fileio import staged_folder

    with staged_folder(out, last=[n for n in files if n.endswith(".html")]) as staged:
        for name, content in files.items():
            staged.write(name, content)
    return [Path(out) / name for name in files]
