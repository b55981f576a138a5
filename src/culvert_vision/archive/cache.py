"""A bounded per-process cache of values derived from the database, each kept with the state
(a cheap fingerprint read in the same transaction) it was made from and handed out only while
that state holds. Every worker process keeps its own: nothing is shared but the database, so
a change another process commits shows on the next request (its fingerprint differs)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

V = TypeVar("V")


class StateCache(Generic[V]):
    """``get(scope, state, make)``: the value kept for ``scope`` when it was made in ``state``,
    else ``make()`` (outside the lock: two threads may both make it; the last one is kept).
    At most ``size`` scopes, the least recently used dropped first. Values are shared between
    requests: treat them as read-only."""

    def __init__(self, size: int = 256) -> None:
        self.size = size
        self._data: OrderedDict[Hashable, tuple[Hashable, V]] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = self.misses = 0

    def get(self, scope: Hashable, state: Hashable, make: Callable[[], V]) -> V:
        with self._lock:
            hit = self._data.get(scope)
            if hit is not None and hit[0] == state:
                self._data.move_to_end(scope)
                self.hits += 1
                return hit[1]
            self.misses += 1
        value = make()
        with self._lock:
            self._data[scope] = (state, value)
            self._data.move_to_end(scope)
            while len(self._data) > self.size:
                self._data.popitem(last=False)
        return value
