"""A bounded, thread-safe least-recently-used store: what the kernels keep between calls (samplers of recent cameras)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any


class KeptLRU:
    """Values kept under a budget of ``size`` units (pixels, bytes), the least recently used dropped first.

    A value larger than the whole budget is not kept; :meth:`set_budget` changes the budget (0 keeps
    nothing).
    """

    def __init__(self, budget: int):
        self.budget = int(budget)
        self._items: OrderedDict[Hashable, tuple[int, Any]] = OrderedDict()
        self._used = 0
        self._lock = threading.Lock()  # gaze may run from several threads (pap eval --workers)

    def set_budget(self, budget: int) -> None:
        """Change the budget, dropping the least recently used values beyond it."""
        with self._lock:
            self.budget = int(budget)
            self._trim(0)

    def _trim(self, room: int) -> None:
        while self._items and self._used + room > self.budget:
            self._used -= self._items.popitem(last=False)[1][0]

    def get(self, key: Hashable) -> Any | None:
        """The value kept under ``key`` (now the most recently used), or ``None``."""
        with self._lock:
            item = self._items.get(key)
            if item is None:
                return None
            self._items.move_to_end(key)
            return item[1]

    def put(self, key: Hashable, value: Any, size: int) -> None:
        """Keep ``value`` (``size`` units) under ``key``, dropping the least recently used values to fit."""
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._used -= old[0]
            if size > self.budget:
                return
            self._trim(size)
            self._items[key] = (size, value)
            self._used += size

    def take(self, match: Callable[[Hashable], bool], spare_newest: Callable[[Hashable], bool] | None = None) -> Any | None:
        """Remove and return the least recently used value whose key satisfies ``match``, or ``None``.

        ``spare_newest``: when it holds for the most recently used match, that match is left (and
        ``None`` returned if it is the only one).
        """
        with self._lock:
            keys = [key for key in self._items if match(key)]
            if keys and spare_newest is not None and spare_newest(keys[-1]):
                keys.pop()
            if not keys:
                return None
            size, value = self._items.pop(keys[0])
            self._used -= size
            return value

    @property
    def used(self) -> int:
        """Units of the values kept now."""
        with self._lock:
            return self._used

    def values(self) -> list[Any]:
        """The values kept now, least recently used first."""
        with self._lock:
            return [value for _, value in self._items.values()]

    def clear(self) -> None:
        """Drop every kept value."""
        with self._lock:
            self._items.clear()
            self._used = 0

    def __len__(self) -> int:
        return len(self._items)
