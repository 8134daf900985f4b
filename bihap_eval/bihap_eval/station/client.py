"""A WebSocket client of the operator station (rclpy-free): what a page does, from Python.

:class:`StationClient` keeps an aiohttp WebSocket in its own thread and event loop and
gives blocking, event-driven waits (``wait_for(predicate)``) to tests, the benchmark
and scripted studies. :class:`ScriptedOperator` is a person-like operator for such
studies: it sees the red dot's error with a reaction delay and visual noise and turns
its "device" (the page's EF_t) at a bounded speed, the way a person using the page's
keys would. **Trials it plays come from a script, not from a person**: the station
cannot tell who sends the inputs, so run it with ``operators:=simulated operators``
(``./bihap station --operators "simulated operators"``), as
``bihap_eval/scripts/station_study.py`` and the browser test do; the bags then say so.
"""
from __future__ import annotations

import asyncio
import collections
import json
import random
import threading
import time
from dataclasses import dataclass
from typing import Callable

import aiohttp


class StationClientError(RuntimeError):
    """A wait timed out or the socket closed."""


class StationClient:
    """One page's WebSocket to ``url`` (``http://HOST:PORT/``); messages kept in order.

    Args:
        url: the station's page URL (the WebSocket is ``/ws`` on the same host).
        origin: ``Origin`` header to send (a browser sends one; None: none).
        keep: how many received messages to keep.
    """

    def __init__(self, url: str, *, origin: str | None = None, keep: int = 5000) -> None:
        self.url = url.rstrip("/")
        self.ws_url = "ws" + self.url[len("http"):] + "/ws"
        self.origin = origin
        self.messages: collections.deque = collections.deque(maxlen=keep)
        self.received = 0                 #: messages received so far (an index for wait_for)
        self.config: dict | None = None
        self.state: dict | None = None
        self.closed = threading.Event()
        self.close_code: int | None = None
        self._cond = threading.Condition()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="station-client", daemon=True)
        self._thread.start()
        self._ws: aiohttp.ClientWebSocketResponse | None = None
        self._session: aiohttp.ClientSession | None = None
        self._reader_task: asyncio.Task | None = None
        self.on_message: Callable[[dict], None] | None = None   #: called in the client's thread

    # ------------------------------------------------------------ connection
    def connect(self, timeout: float = 10.0) -> dict:
        """Open the socket; the station's config message."""
        if self._ws is not None:
            raise StationClientError("already connected")
        fut = asyncio.run_coroutine_threadsafe(self._connect(), self._loop)
        fut.result(timeout)
        msg = self.wait_for(lambda m: m.get("type") == "config", timeout, "no config message", since=0)
        return msg

    async def _connect(self) -> None:
        self._session = aiohttp.ClientSession()
        headers = {"Origin": self.origin} if self.origin else {}
        self._ws = await self._session.ws_connect(self.ws_url, headers=headers, max_msg_size=0, autoping=True)
        self._reader_task = self._loop.create_task(self._reader())

    async def _reader(self) -> None:
        ws = self._ws
        assert ws is not None
        try:
            async for msg in ws:
                if msg.type != aiohttp.WSMsgType.TEXT:
                    continue
                try:
                    data = json.loads(msg.data)
                except ValueError:
                    continue
                if self.on_message is not None:
                    self.on_message(data)
                with self._cond:
                    self.messages.append((self.received, time.monotonic(), data))
                    self.received += 1
                    if data.get("type") == "config":
                        self.config = data
                    elif data.get("type") == "state":
                        self.state = data
                    self._cond.notify_all()
        finally:
            self.close_code = ws.close_code
            self.closed.set()
            with self._cond:
                self._cond.notify_all()

    def close(self) -> None:
        """Close the socket and stop the thread."""
        async def shutdown() -> None:
            if self._ws is not None:
                await self._ws.close()
            if self._reader_task is not None:
                self._reader_task.cancel()
                await asyncio.gather(self._reader_task, return_exceptions=True)
            if self._session is not None:
                await self._session.close()

        if self._loop.is_running():
            try:
                asyncio.run_coroutine_threadsafe(shutdown(), self._loop).result(5.0)
            except Exception:  # noqa: BLE001 - best effort
                pass
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(5.0)
            if not self._thread.is_alive():
                self._loop.close()

    def __enter__(self) -> "StationClient":
        if self._ws is None:
            self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ sending
    def send_raw(self, data: str | bytes) -> None:
        """Send a text (str) or binary (bytes) frame as it is."""
        if self._ws is None:
            raise StationClientError("not connected")

        async def go() -> None:
            assert self._ws is not None
            if isinstance(data, bytes):
                await self._ws.send_bytes(data)
            else:
                await self._ws.send_str(data)

        asyncio.run_coroutine_threadsafe(go(), self._loop).result(5.0)

    def send(self, obj: dict) -> None:
        """Send one JSON message."""
        self.send_raw(json.dumps(obj))

    def send_nowait(self, obj: dict) -> None:
        """Queue one JSON message without waiting for it to be written (the latency path)."""
        if self._ws is None:
            raise StationClientError("not connected")
        text = json.dumps(obj)
        self._loop.call_soon_threadsafe(lambda: self._loop.create_task(self._ws.send_str(text)))  # type: ignore[union-attr]

    # ------------------------------------------------------------ waiting
    def wait_for(self, predicate: Callable[[dict], bool], timeout: float, what: str,
                 since: int | None = None) -> dict:
        """The first message received at index >= ``since`` (default: from now) matching ``predicate``."""
        deadline = time.monotonic() + timeout
        with self._cond:
            start = self.received if since is None else since
            while True:
                for idx, _t, m in self.messages:
                    if idx >= start and predicate(m):
                        return m
                if self.messages:
                    start = max(start, self.messages[-1][0] + 1)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise StationClientError(f"{what} within {timeout:g} s")
                if self.closed.is_set():
                    raise StationClientError(f"{what}: the socket closed ({self.close_code})")
                self._cond.wait(min(left, 0.5))

    def wait_state(self, predicate: Callable[[dict], bool], timeout: float, what: str) -> dict:
        """The first state message (from now on) matching ``predicate``."""
        return self.wait_for(lambda m: m.get("type") == "state" and predicate(m), timeout, what)

    def mark(self) -> int:
        """Index of the next message (for ``wait_for(..., since=mark)``)."""
        with self._cond:
            return self.received


# ------------------------------------------------------------------ a person-like operator
@dataclass
class OperatorStyle:
    """How a scripted operator plays (rad, s)."""

    reaction: float = 0.25      #: delay between the screen and the hand (s)
    gain: float = 2.5           #: turn rate per rad of error (1/s)
    max_rate: float = 0.8       #: the hand's top speed (rad/s), like holding an arrow key
    noise: float = 0.004        #: visual noise on the error (rad, std)
    rate: float = 30.0          #: inputs per second


def play_trial(client: StationClient, style: OperatorStyle, done: Callable[[dict], bool], timeout: float,
               seed: int = 0) -> int:
    """Drive the page's EF_t from the red dot's error until ``done(state)``; inputs sent."""
    rng = random.Random(seed)
    history: collections.deque = collections.deque()
    ef = 0.0
    st = client.state or {}
    if st.get("page_yaw") is not None:
        ef = float(st["page_yaw"])
    period = 1.0 / style.rate
    deadline = time.monotonic() + timeout
    sent = 0
    next_t = time.monotonic()
    wake = threading.Event()
    while True:
        st = client.state or {}
        if done(st):
            return sent
        now = time.monotonic()
        if now > deadline:
            raise StationClientError(f"the trial did not end within {timeout:g} s")
        err = (st.get("dot") or {}).get("error")
        if err is not None:
            history.append((now, float(err)))
        while len(history) > 1 and history[1][0] <= now - style.reaction:
            history.popleft()
        if history and history[0][0] <= now - style.reaction:
            e = history[0][1] + rng.gauss(0.0, style.noise)
            step = max(-style.max_rate, min(style.max_rate, style.gain * e)) * period
            ef = max(-1.5, min(1.5, ef + step))
            client.send_nowait({"type": "input", "yaw": round(ef, 6)})
            sent += 1
        next_t += period
        if next_t < time.monotonic() - period:   # fell behind (a busy machine): no catch-up burst
            next_t = time.monotonic()
        wake.wait(max(next_t - time.monotonic(), 0.0))


def claim_control(client: StationClient, timeout: float) -> None:
    """Claim the station's control, again every second while it is refused (a page that just
    closed its socket may still hold it until the station has seen the close), for at most
    ``timeout`` s. Raises :class:`StationClientError` when it is not granted by then."""
    deadline = time.monotonic() + timeout
    since = 0  # a grant at connection counts too
    while True:
        client.send({"type": "claim"})
        try:
            client.wait_for(lambda m: m.get("type") == "control" and m.get("granted"), 1.0, "control not granted",
                            since=since)
            return
        except StationClientError:
            if client.closed.is_set() or time.monotonic() >= deadline:
                holder = ((client.state or {}).get("control") or {}).get("controller")
                raise StationClientError(f"control not granted within {timeout:g} s (held by {holder!r})") from None
        since = client.mark()


def run_session(client: StationClient, *, subject: str, condition: str, scene: str, trials: int,
                style: OperatorStyle, timeout_per_trial: float, seed: int = 0,
                trial_duration: float | None = None) -> list[dict]:
    """Configure, start and play a whole session through the page protocol; the trials as the page lists them."""
    claim_control(client, timeout=30.0)
    client.wait_state(lambda s: s["study"]["phase"] in ("idle", "done") and s["study"].get("game_ready"), 60.0,
                      "the station is busy or has not heard from the game node")
    cfg = {"type": "study", "action": "configure", "subject": subject, "condition": condition,
           "scene": scene, "trials": int(trials)}
    if trial_duration is not None:
        cfg["trial_duration"] = float(trial_duration)
    client.send(cfg)
    client.wait_state(lambda s: s["study"]["subject"] == subject and s["study"]["condition"] == condition
                      and s["study"]["scene"] == scene and s["study"]["trials"] == trials
                      and (trial_duration is None or s["study"]["trial_duration"] == trial_duration), 10.0,
                      "the session was not configured")
    for k in range(1, trials + 1):
        client.send({"type": "study", "action": "start" if k == 1 else "next"})
        client.wait_state(lambda s, k=k: s["study"]["trial"] == k and s["study"]["phase"] in
                          ("countdown", "running"), 15.0, f"trial {k} did not start")
        play_trial(client, style, lambda s, k=k: s.get("study", {}).get("trial") == k and
                   s["study"]["phase"] in ("trial_done", "done"), timeout_per_trial, seed=seed * 1000 + k)
    final = client.wait_state(lambda s: s["study"]["phase"] == "done" and len(s["study"]["done"]) == trials, 15.0,
                              "the session did not end")
    return list(final["study"]["done"])


__all__ = ["OperatorStyle", "StationClient", "StationClientError", "play_trial", "run_session"]
