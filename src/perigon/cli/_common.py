"""Small helpers shared by the command modules: argument parsing and output."""
from __future__ import annotations

import json
import math
from typing import Any

import click

from ..textable import format_table  # noqa: F401  (the CLI's tables)

from ..errors import InputError


def parse_floats(text: str, what: str, count: int | None = None) -> list[float]:
    """Comma-separated numbers from a flag; errors name the flag."""
    parts = [p.strip() for p in text.split(",")]
    values = []
    for i, p in enumerate(parts):
        try:
            v = float(p)
        except ValueError:
            raise InputError(f"{what}: item {i + 1} ({p!r}) is not a number") from None
        if not math.isfinite(v):
            raise InputError(f"{what}: item {i + 1} ({p!r}) is not finite")
        values.append(v)
    if count is not None and len(values) != count:
        raise InputError(f"{what}: expected {count} values, got {len(values)}")
    return values


def echo_json(obj: Any) -> None:
    click.echo(json.dumps(obj, indent=2, allow_nan=False))


class Progress:
    """Progress on stderr for long steps: a rewritten line on a terminal, nothing otherwise
    (unless ``always``), so that logs and pipes stay clean."""

    def __init__(self, label: str, always: bool = False):
        import sys

        self.label = label
        self.stream = sys.stderr
        self.enabled = always or self.stream.isatty()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        text = f"{self.label}: {done}/{total}"
        if self.stream.isatty():
            self.stream.write("\r" + text + ("\n" if done >= total else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def parse_pair(text: str | None, what: str) -> tuple[float, float]:
    if text is None:
        return (0.0, 0.0)
    a, b = parse_floats(text, what, 2)
    return (a, b)


def stage_logger():
    """A ``say(message)`` that prints ``[  elapsed s] message`` on stderr, for long multi-step commands."""
    import time

    t0 = time.perf_counter()

    def say(msg: str) -> None:
        click.echo(f"[{time.perf_counter() - t0:5.1f} s] {msg}", err=True)

    return say

