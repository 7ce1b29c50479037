"""Fan-out of live updates from a session's worker thread to any number of asyncio viewers.

The worker thread calls :meth:`Hub.publish` (never blocks, never raises because of a viewer);
each viewer holds a small bounded queue in the event loop. A slow or dead viewer loses its
oldest updates — counted per viewer — and never slows the pipeline: samples are processed and
recorded by the worker whatever the viewers do.
"""

import asyncio
import contextlib
import itertools
import json
import math
import threading
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any, Protocol

__all__ = ["Hub", "Message", "Publisher", "Subscription", "encode"]


def encode(update: dict[str, Any]) -> str:
    """JSON text of an update, NaN and infinities as null."""
    try:
        return json.dumps(update, allow_nan=False)
    except ValueError:  # a NaN or infinity somewhere
        return json.dumps(_finite(update), allow_nan=False)


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (recursively)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


class Publisher(Protocol):
    """Where a live session sends its updates: a :class:`Hub`, or a pipe to the server."""

    published: int

    @property
    def viewers(self) -> int | None:
        """How many viewers there are; None where the publisher cannot know (the pipe of a
        session's own process: the server counts them, and fills the number into its status)."""
        ...

    def publish(self, update: dict[str, Any]) -> None: ...

    def close(self) -> None: ...


class Message:
    """An update as JSON text (``text``, encoded once for all viewers) and as a dict (``data``,
    decoded on first use when the update arrived as text from a session's process)."""

    __slots__ = ("_data", "text")

    def __init__(self, text: str, data: dict[str, Any] | None = None) -> None:
        self.text = text
        self._data = data

    @property
    def data(self) -> dict[str, Any]:
        if self._data is None:
            self._data = json.loads(self.text)
        return self._data


@dataclass(eq=False)
class Subscription:
    """One viewer's queue. Iterate it (``async for update in sub``: dicts; or
    ``async for text in sub.texts()``: the JSON, encoded once by the publisher) until the hub
    closes."""

    id: int
    queue: "asyncio.Queue[Message | None]"
    # a person's view (the dashboard, another tool's WebSocket), counted in ``viewers``; the
    # server's own 3D arm scene is not (a clinician alone read "Viewers 2")
    person: bool = True
    dropped: int = 0
    delivered: int = 0
    _closed: bool = field(default=False, repr=False)

    def __aiter__(self) -> AsyncIterator[dict[str, Any]]:
        return self._iterate_dicts()

    async def _iterate_dicts(self) -> AsyncIterator[dict[str, Any]]:
        async for msg in self._iterate():
            yield msg.data

    async def texts(self) -> AsyncIterator[str]:
        async for msg in self._iterate():
            yield msg.text

    async def _iterate(self) -> AsyncIterator[Message]:
        while True:
            if self._closed:  # the queue is final: drain it without waiting
                if self.queue.empty():
                    return
                item = self.queue.get_nowait()
            else:
                item = await self.queue.get()
            if item is None:
                return
            self.delivered += 1
            yield item


class Hub:
    """Broadcasts JSON-safe dict updates from any thread to asyncio subscribers.

    Parameters
    ----------
    loop : asyncio event loop the subscribers live in
    queue_size : int
        Updates a viewer may fall behind before its oldest are dropped (default 64, about 2 s
        at 30 updates per second).
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, *, queue_size: int = 64) -> None:
        self._loop = loop
        self._queue_size = queue_size
        self._subs: dict[int, Subscription] = {}
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._closed = False
        self.published = 0
        self.last: Message | None = None

    # --- viewers (event-loop side) ---------------------------------------------------------
    def subscribe(self, *, person: bool = True) -> Subscription:
        """A new viewer; it first receives the latest update, if any."""
        sub = Subscription(next(self._ids), asyncio.Queue(self._queue_size), person=person)
        with self._lock:
            if self._closed:
                sub._closed = True
                return sub
            self._subs[sub.id] = sub
            last = self.last
        if last is not None:
            sub.queue.put_nowait(last)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            self._subs.pop(sub.id, None)

    @property
    def viewers(self) -> int:
        """The people watching (subscriptions but the 3D arm's)."""
        with self._lock:
            return sum(1 for s in self._subs.values() if s.person)

    def stats(self) -> list[dict[str, int]]:
        with self._lock:
            return [
                {"id": s.id, "delivered": s.delivered, "dropped": s.dropped}
                for s in self._subs.values()
            ]

    # --- producer (any thread) ---------------------------------------------------------------
    def publish(self, update: dict[str, Any]) -> None:
        """Queue ``update`` for every viewer; returns at once, from any thread.

        The JSON text is encoded here, once, on the publisher's thread (not once per viewer on
        the event loop); NaN and infinities become null.
        """
        self._publish(Message(encode(update), update))

    def publish_text(self, text: str) -> None:
        """Queue an update already encoded as JSON (from a session's own process)."""
        self._publish(Message(text))

    def _publish(self, message: Message) -> None:
        with self._lock:
            if self._closed:
                return
            self.last = message
            self.published += 1
        with contextlib.suppress(RuntimeError):  # a closed loop: nobody is watching any more
            self._loop.call_soon_threadsafe(self._deliver, message)

    def close(self) -> None:
        """End every subscription (their iterators stop); later publishes are ignored."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(self._close_all)

    # --- event-loop side helpers -----------------------------------------------------------
    def _deliver(self, update: Message) -> None:
        with self._lock:
            subs = list(self._subs.values())
        for sub in subs:
            if sub.queue.full():
                try:
                    sub.queue.get_nowait()  # the oldest goes: a viewer sees the present
                    sub.dropped += 1
                except asyncio.QueueEmpty:
                    pass
            sub.queue.put_nowait(update)

    def _close_all(self) -> None:
        with self._lock:
            subs = list(self._subs.values())
            self._subs.clear()
        for sub in subs:
            sub._closed = True
            if not sub.queue.full():  # wakes a reader waiting on an empty queue
                sub.queue.put_nowait(None)
