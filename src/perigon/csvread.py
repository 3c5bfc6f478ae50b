"""The CSV reader core of every perigon input: header first, then the rows in bounded chunks.

`CsvInput` opens a file the user gave (refusing FIFOs and devices, see `perigon.fileio`), reads and
checks its header before anything else (so a wrong file is refused at row 1 at once, whatever its
size), then parses the data rows chunk by chunk into NumPy arrays: a chunk without quotes is
handed to NumPy's C parser (`numpy.loadtxt`), any other chunk, or one NumPy refuses, goes through
the csv module cell by cell so that the error names the exact row and column. Memory stays a small
multiple of the numbers kept.

Conventions (the same for every reader):

* row numbers count the header as row 1, as a spreadsheet shows them; blank lines are skipped but
  counted;
* header cells are stripped of surrounding blanks; empty cells at the end of the header (a
  spreadsheet export of ``q1,...,v,,``) are dropped, and so are empty cells beyond the header in a
  row; a non-empty cell beyond the header is an error (a decimal comma, a stray separator);
* a quoted field may not run over a line end (the row numbers would no longer be lines).
"""
from __future__ import annotations

import csv
import io
import itertools
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from .errors import InputError
from .fileio import open_input

CHUNK_LINES = 1 << 16


def clip(text: str, limit: int = 120) -> str:
    """Text for a one-line message: at most ``limit`` characters, control characters escaped."""
    text = text.encode("unicode_escape").decode("ascii") if not text.isprintable() else text
    return text if len(text) <= limit else text[:limit - 3] + "..."


def to_float(cell: str, path: str, row: int, column: str) -> float:
    """A finite number from a (stripped) cell, or an InputError naming file, row and column."""
    try:
        v = float(cell)
    except ValueError:
        raise InputError(f"not a number: {clip(repr(cell), 40)}", path=path, row=row, column=column) from None
    if not math.isfinite(v):
        raise InputError(f"not a finite number: {clip(repr(cell), 40)}", path=path, row=row, column=column)
    return v


class _Limited(io.RawIOBase):
    """The first ``limit`` bytes of a binary file (a file whose torn end is to be left out)."""

    def __init__(self, raw, limit: int):
        self._raw, self._left = raw, int(limit)

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        if self._left <= 0:
            return 0
        n = self._raw.readinto(memoryview(b)[:min(len(b), self._left)])
        self._left -= n or 0
        return n or 0

    def close(self) -> None:
        self._raw.close()
        super().close()


@dataclass
class Columns:
    """The data rows read: ``rows`` (M,) row numbers (header = 1); ``num`` (M, k) float64 of the
    numeric columns asked for, NaN where a blank-allowed cell is blank; ``text`` the text columns
    asked for, stripped, as arrays of str."""

    rows: np.ndarray
    num: np.ndarray
    names: list[str]
    text: dict[str, np.ndarray] = field(default_factory=dict)

    def col(self, name: str) -> np.ndarray:
        return self.num[:, self.names.index(name)]


class CsvInput:
    """A CSV file the user gave, read header first (see module docstring). ``upto``: read only the
    first ``upto`` bytes (e.g. a file whose last line is torn)."""

    def __init__(self, path: str | Path, *, upto: int | None = None):
        self.path = str(path)
        self._fh = open_input(path, "a CSV file")
        raw = self._fh if upto is None else io.BufferedReader(_Limited(self._fh, upto))
        # the header line alone first, in bytes: nothing after it is read (or decoded) before it is checked
        try:
            head = raw.readline()
            first = head.decode("utf-8-sig")
        except UnicodeDecodeError:
            self.close()
            raise InputError("not a text (UTF-8) file", path=self.path) from None
        except OSError as exc:
            self.close()
            raise InputError(f"cannot read: {exc.strerror}", path=self.path) from None
        self._text = io.TextIOWrapper(raw, encoding="utf-8", newline="")
        parts = io.StringIO(first, newline="").readlines()   # old Mac line ends ("\r") split as csv does
        first, rest = (parts[0], parts[1:]) if parts else ("", [])
        self.lineno = 1
        self._pending: list[str] = rest
        if not first.strip() and self._rest_is_blank():
            self.close()
            raise InputError("file is empty", path=self.path)
        cells = self._parse([first], 1)
        header = [h.strip() for h in (cells[0][1] if cells else [])]
        while header and header[-1] == "":
            header.pop()
        self.header = header

    # ------------------------------------------------------------------ plumbing
    def close(self) -> None:
        try:
            if getattr(self, "_text", None) is not None:
                self._text.close()
        except (OSError, ValueError):
            pass
        try:
            self._fh.close()
        except OSError:
            pass

    def __enter__(self) -> "CsvInput":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _rest_is_blank(self) -> bool:
        """Whether every line after the first is blank too (an "empty" file of blank lines)."""
        blank = True
        seen, self._pending = self._pending, []
        for line in itertools.chain(seen, self._lines()):
            self._pending.append(line)
            if line.strip():
                blank = False
                break
        return blank

    def _lines(self) -> Iterator[str]:
        try:
            yield from self._text
        except UnicodeDecodeError:
            raise InputError("not a text (UTF-8) file", path=self.path) from None
        except OSError as exc:
            raise InputError(f"cannot read: {exc.strerror}", path=self.path) from None

    def chunks(self, size: int | None = None) -> Iterator[tuple[int, list[str]]]:
        """(row number of the first line, lines) for the data lines, ``size`` (default `CHUNK_LINES`,
        read when called) at a time."""
        size = size or CHUNK_LINES
        lines = self._lines()
        pending, self._pending = self._pending, []
        while True:
            chunk = pending + list(itertools.islice(lines, size - len(pending)))
            pending = []
            if not chunk:
                return
            start = self.lineno + 1
            self.lineno += len(chunk)
            yield start, chunk

    def _parse(self, lines: list[str], start: int) -> list[tuple[int, list[str]]]:
        """csv-parse lines (row numbers from ``start``); the rows that are not blank."""
        out = []
        reader = csv.reader(lines)
        k = start
        try:
            for r in reader:
                if any("\n" in c or "\r" in c for c in r):
                    raise InputError("a quoted field runs over a line end (unbalanced quote?)", path=self.path,
                                     row=k)
                if any(c.strip() for c in r):
                    out.append((k, r))
                k = start + reader.line_num
        except csv.Error as exc:
            raise InputError(f"malformed CSV: {exc}", path=self.path, row=k) from None
        return out

    # ------------------------------------------------------------------ header
    def require(self, required: list[str], *, exact_prefix: bool) -> None:
        """Check the header: it starts with ``required`` (exact_prefix) or holds each of them; no
        duplicated names. Errors name row 1."""
        header = self.header
        shown = clip(",".join(header))
        if exact_prefix:
            if header[:len(required)] != required:
                raise InputError(f"header must start with {','.join(required)}; got {shown}", path=self.path, row=1)
        else:
            missing = [c for c in required if c not in header]
            if missing:
                raise InputError(f"missing column(s) {', '.join(missing)}; header is {shown}", path=self.path, row=1)
        if len(set(header)) != len(header):
            dup = sorted({h for h in header if header.count(h) > 1})
            names = ", ".join(d if d else "(empty)" for d in dup)
            raise InputError(f"duplicated column name(s) {names}", path=self.path, row=1)

    # ------------------------------------------------------------------ rows
    def _check_width(self, row: int, r: list[str]) -> None:
        width = len(self.header)
        if len(r) < width:
            raise InputError(f"has {len(r)} fields, the header has {width} (truncated row?)", path=self.path, row=row)
        if any(c.strip() for c in r[width:]):
            raise InputError(f"has {len(r)} fields, the header has {width} (a decimal comma, or a stray "
                             "separator?)", path=self.path, row=row)

    def _fast(self, start: int, lines: list[str], idx: list[int], blank_ok: list[bool], text_idx: list[int]):
        """The chunk through NumPy's parser, or None when it needs the careful path."""
        body_at = [i for i, line in enumerate(lines) if line.strip()]
        if not body_at:
            return np.zeros(0, dtype=np.int64), np.zeros((0, len(idx))), [np.zeros(0, dtype=str) for _ in text_idx]
        body = [lines[i].rstrip("\r\n") for i in body_at]
        text = "\n".join(body)
        if '"' in text or "\x00" in text or "\r" in text:
            return None
        commas = {b.count(",") for b in body}
        width = len(self.header)
        if len(commas) != 1:
            return None
        extra = commas.pop() - (width - 1)
        if extra < 0 or (extra and not all(b.endswith("," * extra) for b in body)):
            return None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                num = (np.loadtxt(io.StringIO(text), delimiter=",", usecols=idx, dtype=np.float64, comments=None,
                                  quotechar=None, ndmin=2) if idx else np.zeros((len(body), 0)))
                texts = [np.char.strip(np.loadtxt(io.StringIO(text), delimiter=",", usecols=[i], dtype="U16",
                                                  comments=None, quotechar=None, ndmin=1)) for i in text_idx]
        except (ValueError, TypeError):
            return None
        if num.shape != (len(body), len(idx)):
            return None
        for k, ok in enumerate(blank_ok):          # a "nan" written in a blank-allowed column is no blank
            if ok and np.isnan(num[:, k]).any():
                return None
        for t in texts:
            if t.size and int(np.char.str_len(t).max()) >= 15:     # possibly cut by U16: read it carefully
                return None
        return np.asarray(body_at, dtype=np.int64) + start, num, texts

    def _careful(self, start: int, lines: list[str], idx: list[int], names: list[str], blank_ok: list[bool],
                 text_idx: list[int]):
        rows, values, texts = [], [], [[] for _ in text_idx]
        for k, r in self._parse(lines, start):
            self._check_width(k, r)
            vals = []
            for i, name, ok in zip(idx, names, blank_ok):
                cell = r[i].strip()
                vals.append(math.nan if ok and not cell else to_float(cell, self.path, k, name))
            rows.append(k)
            values.append(vals)
            for t, i in zip(texts, text_idx):
                t.append(r[i].strip())
        num = np.array(values, dtype=np.float64).reshape(len(rows), len(idx))
        return np.asarray(rows, dtype=np.int64), num, [np.array(t, dtype=str) for t in texts]

    def read(self, numeric: list[str], *, blank_ok: tuple[str, ...] = (), text: tuple[str, ...] = (),
             convert: dict[str, Callable[[np.ndarray], np.ndarray]] | None = None,
             allow_empty: bool = False) -> Columns:
        """Every data row's ``numeric`` columns (finite numbers; blank -> NaN for ``blank_ok``) and
        ``text`` columns (stripped; ``convert[name]`` maps each chunk's array of them to what is kept,
        e.g. codes instead of strings). Raises InputError naming file, row and column; "no data
        rows" when there are none."""
        convert = convert or {}
        idx = [self.header.index(c) for c in numeric]
        ok = [c in blank_ok for c in numeric]
        text_idx = [self.header.index(c) for c in text]
        rows, nums, texts = [], [], [[] for _ in text]
        for start, lines in self.chunks():
            got = self._fast(start, lines, idx, ok, text_idx)
            if got is None:
                got = self._careful(start, lines, idx, numeric, ok, text_idx)
            r, n, t = got
            rows.append(r)
            nums.append(n)
            for acc, a, name in zip(texts, t, text):
                acc.append(convert[name](a) if name in convert else a)
        out = Columns(rows=np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64),
                      num=np.concatenate(nums) if nums else np.zeros((0, len(idx))), names=list(numeric),
                      text={c: (np.concatenate(a) if a else np.zeros(0, dtype=str)) for c, a in zip(text, texts)})
        del rows, nums
        if out.rows.size == 0 and not allow_empty:
            raise InputError("no data rows after the header", path=self.path)
        bad = ~np.isfinite(out.num) & ~(np.isnan(out.num) & np.array(ok, dtype=bool))
        if bad.any():
            i, j = (int(v) for v in np.argwhere(bad)[0])
            row = int(out.rows[i])
            cell = self.cell(row, numeric[j])
            raise InputError(f"not a finite number: {clip(repr(cell), 40)}", path=self.path, row=row,
                             column=numeric[j])
        return out

    def cell(self, row: int, column: str) -> str:
        """The stripped text of one cell, read again from the file (for an error message)."""
        i = self.header.index(column)
        with open_input(self.path, "a CSV file") as fh:
            text = io.TextIOWrapper(fh, encoding="utf-8-sig", newline="", errors="replace")
            for k, line in enumerate(text, start=1):
                if k == row:
                    cells = next(csv.reader([line]), [])
                    return cells[i].strip() if i < len(cells) else ""
        return ""
