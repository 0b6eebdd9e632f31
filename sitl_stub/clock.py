"""How simulated time is paced against the wall clock: ``speed`` times real time, or lockstep with the client.

The simulator runs in control ticks of :data:`TICK_S` (250 Hz). Each tick it sends the telemetry due at that time
(one datagram), runs the physics to the next tick, then asks its clock when the next tick may start.

**Real time** (``--speed 1``, or any factor > 0): tick ``n`` starts at ``n * TICK_S / speed`` wall seconds after
the start. A simulator that falls behind catches up, but never by more than :data:`MAX_LAG_S` of simulated time
(a burst longer than that would starve a client's setpoint stream, e.g. MAVSDK's, into an offboard-loss failsafe).

**Lockstep** (``--speed max``): the client's answers pace the simulation.

* A *sync tick* is one whose telemetry contains the lockstep message (ATTITUDE_QUATERNION by default: the stream a
  controller steps on). The client's *answer* to it is the first SET_ATTITUDE_TARGET addressed to the vehicle that
  arrives after that telemetry, whatever its type_mask (a mask PX4 ignores, e.g. 195, answers without being offboard
  proof of life: a lockstep client that wants to stop controlling keeps stepping with those).
* A client that answers :data:`LOCK_AFTER` sync ticks in a row, each within its tick of real time, is *stepping*.
  From then on the simulator waits for the answer to every sync tick before starting the next tick: however slow
  the client, up to ``grace`` (1 s) of wall time per tick. Ticks between sync ticks run without waiting. Messages
  are read only while waiting for an answer, so everything the client sends after one answer and before the next
  acts from the same tick, however the datagrams were timed. A client that answers each sync tick exactly once
  therefore gets the same trajectory for the same seed, bit for bit, as long as what it sends does not depend on
  the wall clock (for example, it sends its arm and mode commands in reaction to telemetry, while stepping).
* A client that is not stepping (it sends no setpoints, or fewer than one per sync tick, like MAVSDK's 20 Hz stream
  of wall time) gets real time, so sim time advances at least as fast as the wall clock. A stepping client that
  misses its grace, or whose lockstep message stops (no sync tick for a simulated second), falls back to that too.
  ``idle_speed`` makes that pace a multiple of real time: a client that only watches while it is not stepping (an
  app waiting for the pre-arm checks, or for PX4's AUTO.LAND to finish) then waits that many times less. A client
  that streams setpoints on its own wall clock, as MAVSDK does, needs 1: at 5 its 20 Hz is 4 Hz of vehicle time.
  Faster than real time, a client that has answered within the last :data:`TRYING_S` of wall time is given up to
  one real-time tick (4 ms) to answer each sync tick, so a stepping client that lost the lock (a loaded machine)
  locks again within :data:`LOCK_AFTER` sync ticks instead of chasing the faster pace.

**Strict lockstep** (``--speed lockstep``, what ``offboard fly --speed max`` starts): the client steps every sync
tick from the very first one, so the same seed gives the same flight, bit for bit, however loaded the machine is.

* The first tick whose HEARTBEAT leaves the socket (tick 0; with downlink latency the tick that releases it; with
  loss the tick of the first one not lost) counts as a sync tick, the only one before it: nothing more is simulated
  until the client has answered it, so a client that is still setting up cannot miss the start (the client listens
  before the simulator starts, as the app does with its built-in simulator). While it waits, the HEARTBEAT goes
  out again each second of wall time, so a client that lost the first one, or started a moment later, finds it.
* From then on every sync tick waits for its answer, up to ``grace`` (:data:`STRICT_GRACE_S`, 10 s of wall time):
  there is no streak to earn and no real-time pace to fall behind, so a slow client (a loaded machine) gets the
  same ticks as a fast one. Ticks without the lockstep message (the warm-up, before the attitude streams start)
  run without waiting and without reading.
* A client that misses the grace, or whose lockstep stream stops for a simulated second once it has started, gets
  real time (``idle_speed`` times) with a line on stderr, and is stepped again from its next answer.

An answer acts from the next tick (4 ms later), in both modes: the physics of a tick runs while the client computes
its answer, which is how PX4 takes setpoints (it applies what has arrived when its controllers next run; a v1.15
SITL took 7–13 ms from telemetry to setpoint).

With link faults (docs/faults.md) lockstep paces on what the client actually sees and sends: the sync tick is the
tick at which the datagram with the lockstep message leaves the faulty downlink unchanged (later with latency; never
if it was lost or corrupted), and the answer is a SET_ATTITUDE_TARGET for the vehicle reaching the socket, before the
uplink faults, which then decide when (or whether) it acts. So a client stepping on a bad link keeps stepping, and
the latency is the same number of simulated milliseconds as in real time.
"""

from __future__ import annotations

import asyncio
import math
import sys
import time
from collections.abc import Callable

TICK_HZ = 250
TICK_US = 1_000_000 // TICK_HZ
TICK_S = TICK_US * 1e-6
MAX_LAG_S = 0.1
LOCK_AFTER = 5
DEFAULT_GRACE_S = 1.0
STRICT_GRACE_S = 10.0
TRYING_S = 0.5
_SYNC_TIMEOUT_TICKS = TICK_HZ  # a stepping client's lockstep stream may pause for one simulated second
_YIELD_TICKS = 25  # a stepping simulator lets other tasks run at least this often (in sync ticks)
_REMIND_S = 1.0  # strict lockstep's first hold sends the HEARTBEAT again this often (wall time), as PX4 sends it
_POLL_MAX = 64  # datagrams read straight from the socket per wait: a flood then goes through the event loop


class RealTimeClock:
    """``speed`` times real time."""

    def __init__(self, speed: float) -> None:
        if not 0.0 < speed < math.inf:
            raise ValueError(f"speed must be a finite number > 0, got {speed}")
        self.speed = speed
        self._period = TICK_S / speed
        self._max_lag = MAX_LAG_S / speed
        self._anchor: float | None = None
        self._ticks = 0

    def answer(self) -> None:
        """A SET_ATTITUDE_TARGET arrived; real time does not care."""

    def restart(self) -> None:
        """Pace from now on, as if the simulation started now."""
        self._anchor = None

    async def end_tick(self, sync: int) -> None:
        """Wait until the next tick is due."""
        now = time.monotonic()
        if self._anchor is None:
            self._anchor, self._ticks = now, 0
        self._ticks += 1
        delay = self._anchor + self._ticks * self._period - now
        if delay < -self._max_lag:
            self._anchor, self._ticks, delay = now, 0, 0.0
        await asyncio.sleep(delay if delay > 0.0 else 0.0)


class LockstepClock:
    """Lockstep with a stepping client, real time otherwise (see the module docstring)."""

    def __init__(self, grace: float = DEFAULT_GRACE_S, idle_speed: float = 1.0, *, strict: bool = False) -> None:
        if not grace > 0.0:
            raise ValueError(f"grace must be > 0, got {grace}")
        self.grace = grace
        self.strict = strict
        self.stepping = strict
        self._synced = False  # strict: a sync tick has gone out since stepping began (the warm-up has none)
        self._first = strict  # strict: the first tick waits for the client's first answer
        self._real_time = RealTimeClock(idle_speed)
        self._patient = idle_speed > 1.0
        self._answered_at = -math.inf
        self._streak = 0
        self._awaiting = False
        self._answered = False
        self._owed = 0  # strict: sync datagrams sent that the client has not answered yet
        self._since_sync = 0
        self._since_yield = 0
        self._waiter: asyncio.Future[None] | None = None
        self.poll: Callable[[], bool] = _nothing
        """Handles one waiting datagram if there is one (the endpoint's): answers that have already arrived are
        taken without a trip through the event loop."""
        self.sent_any: Callable[[], bool] = _always
        """Whether a HEARTBEAT has left the socket yet (the endpoint's): strict lockstep's first hold is at the
        tick that sends it (a late or lossy downlink may not send the first one)."""
        self.remind: Callable[[], None] = _pass
        """Sends the vehicle's HEARTBEAT again (the simulator's): once a second of wall time while strict lockstep's
        first hold waits, so a client that lost the first one (a serial port flushed when it is opened) or started
        a little later still finds the vehicle."""

    def answer(self) -> None:
        """A SET_ATTITUDE_TARGET addressed to the vehicle arrived."""
        self._answered_at = time.monotonic()
        if self.strict and self.stepping:
            self._owed -= 1
            if self._owed > 0:
                return
        elif not self._awaiting or self._answered:
            return
        self._answered = True
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    async def end_tick(self, sync: int) -> None:
        """Wait until the next tick may start; ``sync``: how many datagrams with the lockstep message this tick sent
        (more than one when a jittery downlink releases several at once; strict lockstep waits for an answer to
        each, other modes for one)."""
        first_hold = False
        if self._first:
            # Until the client can have found the vehicle nothing waits; what went out before it finds it, it does
            # not answer: the one answer it owes is its first (sent once it listens), for the tick that let the
            # first HEARTBEAT out.
            sync, self._first = (1, False) if self.sent_any() else (0, True)
            first_hold = bool(sync)
        self._since_sync = 0 if sync else self._since_sync + 1
        if self.strict and self.stepping:
            self._owed += sync
            self._answered = self._owed <= 0  # answered already (two datagrams out, both answered by now)
        else:
            self._answered = False
        self._awaiting = bool(sync)
        try:
            if self.stepping:
                if sync:
                    self._synced = True
                    if not self._answered:
                        await self._wait_answer(remind=first_hold)
                elif self._since_sync > _SYNC_TIMEOUT_TICKS and (self._synced or not self.strict):
                    self._stop_stepping("its lockstep stream stopped for a simulated second")
                elif self.strict and (self._first or self._since_sync % _YIELD_TICKS == 0):
                    # A long warm-up still lets the parent watch and the GCS link run; until the client has found
                    # the vehicle, every tick does, so that a client in this event loop reads each datagram as it
                    # comes (a burst would overflow its socket and could drop the HEARTBEAT it is waiting for).
                    await asyncio.sleep(0)
            else:
                await self._real_time.end_tick(sync)
                if sync and self._patient and not self._answered and self._trying():
                    await self._wait(TICK_S)
                if sync:
                    self._streak = self._streak + 1 if self._answered else 0
                    if self._streak >= (1 if self.strict else LOCK_AFTER):
                        self.stepping, self._synced, self._owed = True, False, 0
        finally:
            self._awaiting = False

    async def _wait_answer(self, remind: bool = False) -> None:
        """Up to ``grace`` for the answer; ``remind``: the first hold, with the HEARTBEAT sent again each second."""
        # Everything read here, by the event loop or by poll(), is handled at this same simulated time: so whatever
        # the client sent between two answers acts from the same tick, however the datagrams were timed.
        self._since_yield += 1
        if self._since_yield >= _YIELD_TICKS:
            self._since_yield = 0
            await asyncio.sleep(0)
        poll = self.poll
        for _ in range(_POLL_MAX):
            if self._answered or not poll():
                break
        if self._answered:
            return
        self._since_yield = 0
        if remind:
            deadline = time.monotonic() + self.grace
            while not self._answered and (left := deadline - time.monotonic()) > 0:
                await self._wait(min(_REMIND_S, left))
                if not self._answered:
                    self.remind()
        else:
            await self._wait(self.grace)
        if not self._answered:
            self._stop_stepping(f"no answer for {self.grace:g} s")

    def _trying(self) -> bool:
        """The client has answered lately: it means to step."""
        return time.monotonic() - self._answered_at < TRYING_S

    async def _wait(self, timeout: float) -> None:
        """Until the answer arrives or ``timeout`` s of wall time pass."""
        loop = asyncio.get_running_loop()
        waiter = self._waiter = loop.create_future()
        timer = loop.call_later(timeout, _expire, waiter)
        try:
            await waiter
        finally:
            timer.cancel()
            self._waiter = None

    def _stop_stepping(self, why: str) -> None:
        self.stepping = False
        self._streak = self._owed = 0
        self._real_time.restart()
        if self.strict:  # the flight is no longer the same for the same seed: say so
            print(f"sitl-stub: lockstep: {why}: real time until the client answers again", file=sys.stderr)


def _nothing() -> bool:
    return False


def _always() -> bool:
    return True


def _pass() -> None:
    pass


def _expire(waiter: asyncio.Future[None]) -> None:
    if not waiter.done():
        waiter.set_result(None)


Clock = RealTimeClock | LockstepClock


def make_clock(speed: float | str, grace: float = DEFAULT_GRACE_S, idle_speed: float = 1.0) -> Clock:
    """The clock for ``--speed``: ``"max"`` is lockstep (``idle_speed`` times real time while no client steps),
    ``"lockstep"`` strict lockstep (``grace`` at least :data:`STRICT_GRACE_S`), a number > 0 a real-time factor."""
    if isinstance(speed, str):
        word = speed.strip().lower()
        if word == "max":
            return LockstepClock(grace, idle_speed)
        if word == "lockstep":
            return LockstepClock(max(grace, STRICT_GRACE_S), idle_speed, strict=True)
        try:
            speed = float(speed)
        except ValueError:
            raise ValueError(f"speed must be a number > 0, 'max' or 'lockstep', got {speed!r}") from None
    return RealTimeClock(float(speed))
