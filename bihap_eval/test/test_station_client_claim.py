"""StationClient.claim_control: claims again while the station refuses (a closing page still holds
control), and says who holds it when it gives up. Against a minimal aiohttp WebSocket station."""
from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import Iterator

import pytest
from aiohttp import web

from bihap_eval.station.client import StationClient, StationClientError, claim_control


class FakeStation:
    """``/ws``: a config message on connection; refuses the first ``refusals`` claims (a state
    naming the holder before each refusal), grants the next one."""

    def __init__(self, refusals: int) -> None:
        self.refusals = refusals
        self.claims = 0
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True)
        self._thread.start()
        self._runner: web.AppRunner | None = None
        self.port = asyncio.run_coroutine_threadsafe(self._start(), self._loop).result(10.0)

    async def _start(self) -> int:
        app = web.Application()
        app.router.add_get("/ws", self._ws)
        self._runner = web.AppRunner(app)
        await self._runner.setup()
        site = web.TCPSite(self._runner, "127.0.0.1", 0)
        await site.start()
        return int(self._runner.addresses[0][1])

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse()
        await ws.prepare(request)
        await ws.send_str(json.dumps({"type": "config"}))
        async for msg in ws:
            if json.loads(msg.data).get("type") != "claim":
                continue
            self.claims += 1
            granted = self.claims > self.refusals
            holder = None if granted else "page-1"
            await ws.send_str(json.dumps({"type": "state", "control": {"controller": holder}}))
            await ws.send_str(json.dumps({"type": "control", "granted": granted, "controller": holder}))
        return ws

    def close(self) -> None:
        if self._runner is not None:
            asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self._loop).result(10.0)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)


@pytest.fixture
def station(request) -> Iterator[FakeStation]:
    s = FakeStation(request.param)
    yield s
    s.close()


@pytest.mark.parametrize("station", [2], indirect=True)
def test_a_refused_claim_is_repeated_until_granted(station: FakeStation) -> None:
    with StationClient(f"http://127.0.0.1:{station.port}/") as client:
        claim_control(client, timeout=30.0)
    assert station.claims == 3  # two refusals, then the grant: one claim each


@pytest.mark.parametrize("station", [10_000], indirect=True)
def test_a_claim_never_granted_fails_naming_the_holder(station: FakeStation) -> None:
    with StationClient(f"http://127.0.0.1:{station.port}/") as client:
        with pytest.raises(StationClientError, match=r"not granted within 2 s \(held by 'page-1'\)"):
            claim_control(client, timeout=2.0)
    assert 2 <= station.claims <= 4  # about one a second, not a busy loop
