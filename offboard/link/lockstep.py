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
  first answer, so the first samples are never lost to a flight still being set up.

A datagram is answered once however often it arrives (a duplicating link), by the ATTITUDE_QUATERNION's timestamp.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from offboard.link.ports import Address

NOOP_TYPE_MASK = 0xFF
"""SET_ATTITUDE_TARGET ``type_mask`` with every field ignored: PX4 (and the stub) take no setpoint from it."""
_MAX_HOPS = 64  # event-loop rounds a step waits for the loop to go quiet; a busy-looping task cannot stall it
_ROUNDS_WITHOUT_READY = 8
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
    ) -> None:
        self._handle = handle
        self._send = send
        self._noop = noop
        self._started = False
        self._inbox: deque[tuple[bytes, Address]] = deque()
        self._due = 0  # ticks (datagrams with a new ATTITUDE_QUATERNION) not answered yet
        self._held: MAVLink_message | None = None  # the control loop's setpoint, to be the next answer
        self._last_ms = -1
        self._scheduled = False
        self._hops = 0

    def start(self) -> None:
        """The flight listens: answer the simulator's first tick, and every sync datagram from here on."""
        if not self._started:
            self._started = True
            self._due += 1
            self._schedule()

    def arrive(self, data: bytes, address: Address) -> None:
        """A datagram as it arrives: handled once the app has finished with the ones before it."""
        self._inbox.append((data, address))
        self._schedule()

    def on_messages(self, messages: list[MAVLink_message], _rx_time: float) -> None:
        """One datagram's messages from the autopilot: a new ATTITUDE_QUATERNION in it is a tick to answer."""
        for msg in messages:
            if msg.get_type() == _ATTITUDE_QUATERNION:
                if msg.time_boot_ms > self._last_ms:
                    self._last_ms = msg.time_boot_ms
                    self._due += self._started
                return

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
        loop = asyncio.get_running_loop()
        # CPython's loop keeps its runnable callbacks in ``_ready``: while anything else is runnable, something may
        # still be reacting to what came before. Other loops (no ``_ready``) get a fixed number of rounds.
        ready = getattr(loop, "_ready", None)
        self._hops += 1
        if self._hops < _MAX_HOPS and (ready or (ready is None and self._hops < _ROUNDS_WITHOUT_READY)):
            loop.call_soon(self._when_quiet)
            return
        self._scheduled = False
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
