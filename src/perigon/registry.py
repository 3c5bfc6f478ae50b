"""The calibration methods perigon knows: one line each.

A method is declared next to its constraints (a module-level ``METHOD``, a `constraints.base.Method`);
adding a measurement type is that module plus one line here. The command line builds its
``--method`` choices, their help and their options from this table.
"""
from __future__ import annotations

from .constraints import distance, pec, pec_paper, radius, sphere, table, tracker
from .constraints.base import Method, Option
from .errors import InputError

REGISTRY: dict[str, Method] = {m.name: m for m in (
    pec.METHOD,
    pec_paper.METHOD,
    radius.METHOD,
    tracker.METHOD,
    table.METHOD,
    distance.METHOD,
    sphere.METHOD,
)}


def method_named(name: str) -> Method:
    """The registered method ``name``; an InputError listing the others if there is none."""
    if name not in REGISTRY:
        raise InputError(f"unknown method {name!r}; choose one of {', '.join(REGISTRY)}")
    return REGISTRY[name]


def all_options() -> list[tuple[Option, list[str]]]:
    """Every method option once (by flag), with the methods that take it, in registry order."""
    seen: dict[str, tuple[Option, list[str]]] = {}
    for m in REGISTRY.values():
        for o in m.options:
            if o.flag in seen:
                seen[o.flag][1].append(m.name)
            else:
                seen[o.flag] = (o, [m.name])
    return list(seen.values())
