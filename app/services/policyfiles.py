"""Decoded policy files, cached in-process by SHA-256: the hover readout, the simulations and
the event deriver all read the same few files again and again, and a file never changes under
its hash."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from app.core.onboard import OnboardPolicy
from app.store import BlobStore

__all__ = ["LRU", "decoded_policy"]


class LRU:
    """A small thread-safe least-recently-used cache (values computed outside the lock)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[Any, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Any, make: Callable[[], Any]) -> Any:
        """The value of ``key``, made (and kept) when there is none."""
        value = self.find(key)
        if value is None:
            value = make()
            self.put(key, value)
        return value

    def find(self, key: Any) -> Any | None:
        """The value kept for ``key``, or None."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        return None

    def put(self, key: Any, value: Any) -> None:
        """Keep ``value`` for ``key`` (the most recently used), forgetting the least."""
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)


_POLICIES = LRU(32)  # decoded files, ~7 bytes a cell


def decoded_policy(store: BlobStore, sha256: str) -> OnboardPolicy:
    """The on-board decoding of a stored policy file (read, checked and decoded once per
    SHA-256 while it stays in the cache)."""
    return _POLICIES.get(sha256, lambda: OnboardPolicy.decode(store.get("policies", sha256)))
