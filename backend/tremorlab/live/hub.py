"""Fan-out of live updates from a session's worker thread to any number of asyncio viewers.

The worker thread calls :meth:`Hub.publish` (never blocks, never raises because of a viewer);
each viewer holds a small bounded queue in the event loop. A slow or dead viewer loses its
oldest plain updates — counted per viewer; never an event — and never slows the pipeline:
samples are processed and recorded by the worker whatever the viewers do.
"""

import asyncio
import contextlib
import itertools
import json
import math
import threading
from collections import deque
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
    decoded on first use when the update arrived as text from a session's process); ``event``:
    an event (an e-stop, a stimulation stopped, a sensor lost), which a viewer's queue never
    drops."""

    __slots__ = ("_data", "event", "text")

    def __init__(self, text: str, data: dict[str, Any] | None = None, *, event: bool = False):
        self.text = text
        self._data = data
        self.event = event

    @property
    def data(self) -> dict[str, Any]:
        if self._data is None:
            self._data = json.loads(self.text)
        return self._data


@dataclass(eq=False)
class Subscription:
    """One viewer's queue. Iterate it (``async for update in sub``: dicts; or
    ``async for text in sub.texts()``: the JSON, encoded once by the publisher) until the hub
    closes.

    Past ``limit`` queued messages the oldest plain update goes for each new one (a slow viewer
    sees the present, and ``dropped`` counts what it lost); an event is never dropped (before,
    a viewer 2 s behind lost the e-stop's event with the updates), but past four times the
    limit, where a viewer that reads nothing holds only events.
    """

    id: int
    limit: int
    # a person's view (the dashboard, another tool's WebSocket), counted in ``viewers``; the
    # server's own 3D arm scene is not (a clinician alone read "Viewers 2")
    person: bool = True
    dropped: int = 0
    delivered: int = 0
    _items: deque[Message] = field(default_factory=deque, repr=False)
    _wake: asyncio.Event = field(default_factory=asyncio.Event, repr=False)
    _closed: bool = field(default=False, repr=False)

    def __aiter__(self) -> AsyncIterator[dict[str, Any]]:
        return self._iterate_dicts()

    async def _iterate_dicts(self) -> AsyncIterator[dict[str, Any]]:
        async for msg in self._iterate():
            yield msg.data

    async def texts(self) -> AsyncIterator[str]:
        async for msg in self._iterate():
            yield msg.text

    @property
    def queued(self) -> int:
        return len(self._items)

    def _put(self, message: Message) -> None:  # on the event loop
        items = self._items
        if len(items) >= self.limit:
            old = next((i for i, m in enumerate(items) if not m.event), None)
            if old is None and len(items) >= 4 * self.limit:
                old = 0
            if old is not None:
                del items[old]
                self.dropped += 1
        items.append(message)
        self._wake.set()

    def _close(self) -> None:  # on the event loop
        self._closed = True
        self._wake.set()

    async def _iterate(self) -> AsyncIterator[Message]:
        while True:
            if self._items:
                self.delivered += 1
                yield self._items.popleft()
                continue
            if self._closed:  # the queue is final, and drained
                return
            self._wake.clear()
            await self._wake.wait()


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
        sub = Subscription(next(self._ids), self._queue_size, person=person)
        with self._lock:
            if self._closed:
                sub._closed = True
                return sub
            self._subs[sub.id] = sub
            last = self.last
        if last is not None:
            sub._put(last)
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
        self._publish(Message(encode(update), update, event=update.get("type") == "event"))

    def publish_text(self, text: str, *, event: bool = False) -> None:
        """Queue an update already encoded as JSON (from a session's own process); ``event``:
        it is an event (never dropped)."""
        self._publish(Message(text, event=event))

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
            sub._put(update)

    def _close_all(self) -> None:
        with self._lock:
            subs = list(self._subs.values())
            self._subs.clear()
        for sub in subs:
            sub._close()
