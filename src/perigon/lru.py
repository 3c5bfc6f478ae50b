"""Small bounded caches (plain dicts, least recently used first) for perigon's memos of
per-model constants and answers, keyed by the bytes of the arrays they depend on.

Several threads may use one cache: a lost race only costs a recomputation, never an error."""
from __future__ import annotations

from typing import Any


def touch(cache: dict, key) -> None:
    """Mark an entry as just used (the least recently used is dropped when the cache is full)."""
    try:
        cache[key] = cache.pop(key)
    except KeyError:                                     # another thread dropped it meanwhile
        pass


def put(cache: dict, key, value: Any, size: int) -> Any:
    """Store ``value`` under ``key``, first dropping the least recently used entries so that the
    cache holds at most ``size``; returns ``value``."""
    while len(cache) >= size:
        try:
            del cache[next(iter(cache))]
        except (KeyError, RuntimeError, StopIteration):     # another thread got there first
            break
    cache[key] = value
    return value


def kept_for_model(cache: dict, model: Any, key: tuple, table: bytes, compute, size: int) -> Any:
    """The answer ``compute()`` kept in ``cache`` under ``key`` for this very model object with this
    ``table`` (its parameters' bytes: a model changed in place is not answered from the memo); the
    entry holds the model, so that its id (part of ``key``) cannot be reused while the entry lives."""
    hit = cache.get(key)
    if hit is not None and hit[0] is model and hit[1] == table:
        touch(cache, key)
        return hit[2]
    return put(cache, key, (model, table, compute()), size)[2]
