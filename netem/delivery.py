"""Samples held back until their emulated delivery time, released in delivery order."""

from __future__ import annotations

import heapq
import itertools
from typing import Generic, Optional, TypeVar

T = TypeVar("T")


class DeliveryQueue(Generic[T]):
    """A heap ordered by (delivery time, send time, arrival order).

    Ties in delivery time (the ideal network delivers on arrival) are broken by
    the send time, so samples taken from DDS in one batch (grouped by key, not in
    arrival order) come out in the order they were sent.
    """

    def __init__(self) -> None:
        self._heap: list[tuple[float, float, int, T]] = []
        self._count = itertools.count()

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, t_deliver: float, t_send: float, item: T) -> None:
        heapq.heappush(self._heap, (t_deliver, t_send, next(self._count), item))

    def next_time(self) -> Optional[float]:
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now: float) -> list[T]:
        """Every item due at ``now``, in delivery order."""
        heap, out = self._heap, []
        while heap and heap[0][0] <= now:
            out.append(heapq.heappop(heap)[3])
        return out
