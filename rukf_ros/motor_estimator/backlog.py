"""The backlog of an estimator that has fallen behind (plain Python, no rclpy).

A node fed faster than it can filter must not let its input queue up in the executor: every message there
is a callback (decode, checks, the node clock) ahead of the parameter services and the ``/diagnostics``
timer, and once that costs more CPU than the node gets, the queue and the delay of every request grow
without bound (measured, 5 kHz beside a loaded machine: 170 us a callback, requests unanswered). So, once
behind, the node takes its encoder messages off the subscription itself, as they come, and keeps them here
undecoded: a message costs the take, the read of its stamp and an append. Messages are shed on purpose,
oldest first and counted (``shed``): those already too old to publish, all but the newest (the filter
predicts across the gap), and any beyond ``limit``. The filter decodes the kept ones, in order, one by one.

A message whose stamp cannot be read (too short, not CDR) is kept with the stamp None, never shed for its
age: decoding refuses it with its reason, counted like any bad message. Times are integer nanoseconds.
"""
from collections import deque
from collections.abc import Callable


class Backlog:
    """Raw encoder messages waiting for the filter, bounded, in arrival order (module docstring)."""

    def __init__(self, limit: int):
        if limit < 1:
            raise ValueError(f'backlog limit must be at least 1, got {limit}')
        self.limit = limit
        self.items: deque = deque()     # (stamp_ns or None, data, arrival time)
        self.shed = 0

    def __len__(self) -> int:
        return len(self.items)

    def add(self, stamp_ns: int | None, data: bytes, arrived: float) -> None:
        """Queue one message; beyond ``limit`` the oldest is shed."""
        self.items.append((stamp_ns, data, arrived))
        if len(self.items) > self.limit:
            self.items.popleft()
            self.shed += 1

    def newest_stamp(self) -> int | None:
        """The stamp (ns) of the newest queued message, or None (empty, or the newest has none)."""
        return self.items[-1][0] if self.items else None

    def shed_stale(self, stale: Callable[[int], bool]) -> int:
        """Shed the oldest messages whose stamp is ``stale``, all but the newest; returns how many."""
        items, shed = self.items, 0
        while len(items) > 1 and items[0][0] is not None and stale(items[0][0]):
            items.popleft()
            shed += 1
        self.shed += shed
        return shed

    def pop(self) -> tuple[int | None, bytes, float]:
        """The oldest message: (stamp_ns or None, data, arrival time)."""
        return self.items.popleft()
