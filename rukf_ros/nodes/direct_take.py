"""Messages taken straight off a subscription, past the executor: one wake-up of the executor, then a take
per waiting message (the recorder's drain, the estimator's backlog once behind; the executor's events for
the messages taken then find nothing)."""
import time
from collections.abc import Iterator


def take_waiting(node, subscription, until: float | None = None) -> Iterator[tuple[bytes, dict]]:
    """The messages waiting in ``subscription`` (one of ``node``'s, created with ``raw=True``), oldest first:
    ``(serialized message, message info)`` each, until none is left or, with ``until`` (``time.monotonic()``
    seconds), the clock has reached it after a message (a starved process may take slower than messages
    come: the rest waits in DDS). A subscription ``node`` has destroyed yields nothing (its handle would raise
    InvalidHandle): in one process with its drive (fused_loop) the estimator's encoder subscription is gone,
    each message handed to the callback directly, so nothing waits."""
    if subscription not in node.subscriptions:
        return
    with subscription.handle:
        take = subscription.handle.take_message
        while (got := take(subscription.msg_type, True)) is not None:
            yield got
            if until is not None and time.monotonic() >= until:
                return
