"""The run's request budget actor (``reasoning.budget.BudgetActor``), driven directly with
asyncio: the same object Ray hosts, without a Ray instance."""

from __future__ import annotations

import asyncio
import time

from dualad_cli.reasoning.budget import BudgetActor


def test_requests_per_minute_hold_across_callers():
    """Two requests per window: the third caller waits until the first start leaves it."""

    async def scenario():
        actor = BudgetActor(max_concurrency=10, requests_per_minute=2, lease_s=60,
                            flight_lease_s=60, window_s=0.3)
        t0 = time.monotonic()
        starts = []

        async def one():
            token = await actor.acquire()
            starts.append(time.monotonic() - t0)
            await actor.release(token)

        await asyncio.gather(*(one() for _ in range(4)))
        return sorted(starts)

    starts = asyncio.run(scenario())
    assert starts[1] < 0.1  # two at once
    assert starts[2] >= 0.3 and starts[3] >= 0.3  # the rest in the next window


def test_concurrency_is_capped_and_a_dead_workers_slot_comes_back_after_its_lease():
    async def scenario():
        actor = BudgetActor(max_concurrency=1, requests_per_minute=None, lease_s=0.2,
                            flight_lease_s=60)
        await actor.acquire()  # never released: its worker died
        t0 = time.monotonic()
        await actor.acquire()
        waited = time.monotonic() - t0
        return waited, await actor.stats()

    waited, stats = asyncio.run(scenario())
    assert waited >= 0.2
    assert stats == {"granted": 2, "peak": 1, "shared": 0}


def test_a_prompt_being_asked_is_waited_for_and_its_reply_shared():
    async def scenario():
        actor = BudgetActor(4, None, lease_s=60, flight_lease_s=60)
        assert await actor.begin("k") is None  # the first asker asks
        second = asyncio.ensure_future(actor.begin("k"))
        await asyncio.sleep(0.05)
        assert not second.done()  # waits while the first is asking
        await actor.end("k", "reply", ("p", "m", "req", 8.0))
        got = await second
        return got, await actor.begin("k"), await actor.entries(), await actor.stats()

    got, later, entries, stats = asyncio.run(scenario())
    assert got == later == "reply"
    assert entries == [("k", "p", "m", "req", "reply", 8.0)]
    assert stats["shared"] == 2


def test_a_failed_asker_leaves_the_prompt_to_the_next_one():
    async def scenario():
        actor = BudgetActor(4, None, lease_s=60, flight_lease_s=60)
        assert await actor.begin("k") is None
        second = asyncio.ensure_future(actor.begin("k"))
        await asyncio.sleep(0.05)
        await actor.end("k", None)  # the request failed: no reply to share
        return await second, await actor.entries()

    got, entries = asyncio.run(scenario())
    assert got is None and entries == []  # the waiting worker asks itself
