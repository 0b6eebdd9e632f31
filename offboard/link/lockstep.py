"""Stepping a strict-lockstep simulator (``sitl-stub --speed lockstep``): one answer per tick, after everything else.

The simulator waits, after each tick whose telemetry carries ATTITUDE_QUATERNION, for one SET_ATTITUDE_TARGET (its
*answer*), and handles what arrived before the answer at that tick (``sitl_stub.clock``). For the same seed to give
the same flight, bit for bit, on any machine at any load, the app must therefore

* answer every such datagram exactly once, whatever it is doing: waiting for the pre-arm checks, idle before the
  plan, flying, watching AUTO.LAND, or finished with the flight but not yet closed. The control loop's setpoint is
  the answer when it sends one; otherwise a *no-op* (every field ignored: ``type_mask`` 0xFF, no offboard proof of
  life, as PX4 reads it) answers for it;
* take each datagram, and send each answer, only once the event loop has nothing else ready: whatever the app does
  in reaction to a datagram (the sequence arming once an ack has come, a command once the estimate has settled),
  however many task switches it takes, is then done before the next datagram is looked at and before the tick's
  answer goes, so it happens at the same tick on a fast machine and a slow one;
* start only once the flight is listening (:meth:`Stepper.start`): the simulator holds its first tick until the
  first answer, so the first samples are never lost to a flight still being set up;
* keep its own clocks on the vehicle's: the app's HEARTBEAT goes out once a second of vehicle time, and its
  timeouts (:meth:`Stepper.now`, :meth:`Stepper.wait_for`: a command's retry, the waits for an armable vehicle and a
  settled estimate, for the disarm after AUTO.LAND) run in vehicle time, so on a lossy link the retries, too, fall
  on the same ticks at any speed, and a wait that times out does so at the same tick.

A datagram is answered once however often it arrives (a duplicating link), and late ones too (a reordering link):
each ATTITUDE_QUATERNION timestamp is a tick, answered once.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import Awaitable, Callable
from typing import TypeVar

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from offboard.link.ports import Address

NOOP_TYPE_MASK = 0xFF
"""SET_ATTITUDE_TARGET ``type_mask`` with every field ignored: PX4 (and the stub) take no setpoint from it."""
_MAX_HOPS = 64  # event-loop rounds a step waits for the loop to go quiet; a busy-looping task cannot stall it
_ROUNDS_WITHOUT_READY = 8
_TICKS_REMEMBERED = 256  # ATTITUDE_QUATERNION times kept to answer each once: far more than a link reorders
WALL_CAP = 10.0
"""A vehicle-time wait also ends after this many times its timeout of wall time (plus 1 s)."""
T = TypeVar("T")
_ATTITUDE_QUATERNION = "ATTITUDE_QUATERNION"


class Stepper:
    """The app's side of strict lockstep on one link: ``handle`` takes one datagram as the link does, ``send`` puts
    a message on the wire, ``noop`` builds the no-op answer (None while no autopilot is known). The link gives every
    datagram to :meth:`arrive` and every outgoing SET_ATTITUDE_TARGET to :meth:`hold` first."""

    def __init__(
        self,
        handle: Callable[[bytes, Address], None],
        send: Callable[[MAVLink_message], object],
        noop: Callable[[], MAVLink_message | None],
        heartbeat: Callable[[], object],
    ) -> None:
        self._handle = handle
        self._send = send
        self._noop = noop
        self._heartbeat = heartbeat
        self._beat_s = -1  # the vehicle second of the last HEARTBEAT sent
        self._timers: list[tuple[int, asyncio.Future[None]]] = []  # (vehicle ms, expiry) of waits in progress
        self._started = False
        self._closed = False
        self._inbox: deque[tuple[bytes, Address]] = deque()
        self._due = 0  # ticks (datagrams with a new ATTITUDE_QUATERNION) not answered yet
        self._held: MAVLink_message | None = None  # the control loop's setpoint, to be the next answer
        self._last_ms = -1  # the vehicle clock: the newest ATTITUDE_QUATERNION's time
        self._answered: set[int] = set()  # the ticks (ATTITUDE_QUATERNION times) seen lately, answered or due
        self._answered_order: deque[int] = deque()
        self._scheduled = False
        self._hops = 0

    def close(self) -> None:
        """The link is closed: nothing more is handled or sent (what is still waiting is dropped)."""
        self._closed = True
        self._inbox.clear()
        self._due = 0

    def start(self) -> None:
        """The flight listens: answer the simulator's first tick, and every sync datagram from here on."""
        if not self._started:
            self._started = True
            self._due += 1
            self._schedule()

    def arrive(self, data: bytes, address: Address) -> None:
        """A datagram as it arrives: handled once the app has finished with the ones before it (at once if it
        has: nothing else is runnable and nothing waits before it)."""
        if self._closed:
            return
        if not self._scheduled and not self._inbox and not getattr(asyncio.get_running_loop(), "_ready", True):
            self._handle(data, address)
            if self._due:
                self._schedule()
            return
        self._inbox.append((data, address))
        self._schedule()

    def on_messages(self, messages: list[MAVLink_message], _rx_time: float) -> None:
        """One datagram's messages from the autopilot (on a byte stream, one read's: it may hold several ticks):
        each new ATTITUDE_QUATERNION in it is a tick to answer."""
        for msg in messages:
            if msg.get_type() == _ATTITUDE_QUATERNION:
                ms = msg.time_boot_ms
                if ms not in self._answered:
                    self._answered.add(ms)
                    self._answered_order.append(ms)
                    if len(self._answered_order) > _TICKS_REMEMBERED:
                        self._answered.discard(self._answered_order.popleft())
                    self._due += self._started
                if ms > self._last_ms:
                    self._last_ms = ms
                    if self._timers:
                        self._expire(ms)

    def now(self) -> float:
        """The vehicle clock (s): the newest ATTITUDE_QUATERNION's time (0 before the first)."""
        return max(self._last_ms, 0) * 1e-3

    async def wait_for(self, awaitable: Awaitable[T], timeout: float) -> T:
        """``asyncio.wait_for`` with ``timeout`` in vehicle seconds: TimeoutError once a tick that late has come.
        A simulator that stops ticking still ends the wait, after :data:`WALL_CAP` times the timeout of wall time."""
        expiry: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        timer = (self._last_ms + max(1, round(timeout * 1000.0)), expiry)
        self._timers.append(timer)
        task = asyncio.ensure_future(awaitable)
        try:
            done, _ = await asyncio.wait(
                (task, expiry), timeout=WALL_CAP * timeout + 1.0, return_when=asyncio.FIRST_COMPLETED
            )
            if task in done:
                return task.result()
            raise TimeoutError
        finally:
            self._timers.remove(timer)
            if not task.done():
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task

    def _expire(self, now_ms: int) -> None:
        for deadline, expiry in self._timers:
            if now_ms >= deadline and not expiry.done():
                expiry.set_result(None)

    def hold(self, msg: MAVLink_message) -> bool:
        """Keep the SET_ATTITUDE_TARGET ``msg`` as the next answer (True), or let it go out now (False: no tick is
        waiting for one). A second setpoint for the same tick replaces the first."""
        if not self._due or msg.get_msgId() != mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            return False
        self._held = msg
        return True

    def _schedule(self) -> None:
        if not self._scheduled:
            self._scheduled, self._hops = True, 0
            asyncio.get_running_loop().call_soon(self._when_quiet)

    def _when_quiet(self) -> None:
        """Once nothing else is runnable: answer the ticks due, then take the next datagram (and come back)."""
        if self._closed:
            self._scheduled = False
            return
        loop = asyncio.get_running_loop()
        # CPython's loop keeps its runnable callbacks in ``_ready``: while anything else is runnable, something may
        # still be reacting to what came before. Other loops (no ``_ready``) get a fixed number of rounds.
        ready = getattr(loop, "_ready", None)
        self._hops += 1
        if self._hops < _MAX_HOPS and (ready or (ready is None and self._hops < _ROUNDS_WITHOUT_READY)):
            loop.call_soon(self._when_quiet)
            return
        self._scheduled = False
        if self._due and self._last_ms // 1000 > self._beat_s:
            self._beat_s = self._last_ms // 1000
            self._heartbeat()
        while self._due:
            self._due -= 1
            msg, self._held = self._held, None
            msg = msg if msg is not None else self._noop()
            if msg is not None:
                self._send(msg)
        if self._inbox:
            self._handle(*self._inbox.popleft())
            self._schedule()


__all__ = ["NOOP_TYPE_MASK", "Stepper"]
