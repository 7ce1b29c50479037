import asyncio
import threading
from typing import Any

from tremorlab.live.hub import Hub


def test_every_viewer_gets_every_update_in_order() -> None:
    async def main() -> list[list[int]]:
        hub = Hub(asyncio.get_running_loop(), queue_size=1000)
        subs = [hub.subscribe() for _ in range(5)]

        def produce() -> None:
            for i in range(300):
                hub.publish({"i": i})
            hub.close()

        threading.Thread(target=produce).start()

        async def collect(sub: object) -> list[int]:
            return [u["i"] async for u in sub]  # type: ignore[attr-defined]

        return await asyncio.gather(*(collect(s) for s in subs))

    for got in asyncio.run(main()):
        assert got == list(range(300))


def test_a_slow_viewer_loses_old_updates_not_the_producer() -> None:
    async def main() -> tuple[list[int], int, list[int]]:
        hub = Hub(asyncio.get_running_loop(), queue_size=8)
        slow = hub.subscribe()
        fast = hub.subscribe()
        fast_got: list[int] = []

        async def fast_reader() -> None:
            async for u in fast:
                fast_got.append(u["i"])

        reader = asyncio.create_task(fast_reader())
        for i in range(100):  # the producer never waits for anyone
            hub.publish({"i": i})
            await asyncio.sleep(0)
        hub.close()
        await reader
        slow_got = [u["i"] async for u in slow]
        return slow_got, slow.dropped, fast_got

    slow_got, dropped, fast_got = asyncio.run(main())
    assert fast_got == list(range(100))
    assert slow_got == list(range(92, 100))  # the present, the last 8
    assert dropped == 92


def test_late_viewer_starts_from_the_latest_update() -> None:
    async def main() -> list[int]:
        hub = Hub(asyncio.get_running_loop())
        hub.publish({"i": 1})
        hub.publish({"i": 2})
        await asyncio.sleep(0)
        sub = hub.subscribe()
        hub.publish({"i": 3})
        await asyncio.sleep(0)
        hub.close()
        return [u["i"] async for u in sub]

    assert asyncio.run(main()) == [2, 3]


def test_the_3d_arms_subscription_is_not_counted_as_a_viewer() -> None:
    """One clinician watching read 'Viewers 2': the server's own 3D arm scene was counted."""

    async def main() -> tuple[int, list[int]]:
        hub = Hub(asyncio.get_running_loop(), queue_size=8)
        arm = hub.subscribe(person=False)
        page = hub.subscribe()
        counted = hub.viewers
        hub.publish({"i": 1})
        hub.close()
        await asyncio.sleep(0.05)
        got = [u["i"] async for u in arm]  # it still gets every update
        assert [u["i"] async for u in page] == [1]
        return counted, got

    assert asyncio.run(main()) == (1, [1])


def test_a_slow_viewer_loses_updates_never_an_event() -> None:
    # before: the oldest message went, whatever it was: a viewer 2 s behind (a background tab,
    # slow Wi-Fi) lost the e-stop's event among the updates
    async def main() -> tuple[list[Any], int]:
        hub = Hub(asyncio.get_running_loop(), queue_size=8)
        slow = hub.subscribe()
        hub.publish({"type": "event", "kind": "estop"})
        for i in range(100):
            hub.publish({"type": "update", "i": i})
        hub.publish_text('{"type": "event", "kind": "source_lost"}', event=True)  # (a process's)
        for i in range(100, 120):
            hub.publish({"type": "update", "i": i})
        await asyncio.sleep(0.05)
        hub.close()
        await asyncio.sleep(0)
        return [u.get("kind", u.get("i")) async for u in slow], slow.dropped

    got, dropped = asyncio.run(main())
    assert got == ["estop", "source_lost", *range(114, 120)], got
    assert dropped == 120 - 6


def test_a_viewer_that_reads_nothing_holds_at_most_four_queues_of_events() -> None:
    async def main() -> int:
        hub = Hub(asyncio.get_running_loop(), queue_size=8)
        dead = hub.subscribe()
        for i in range(100):
            hub.publish({"type": "event", "i": i})
        await asyncio.sleep(0.05)
        return dead.queued

    assert asyncio.run(main()) == 32
