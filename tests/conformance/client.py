"""A MAVLink client for the conformance suite: what an offboard app sees on an autopilot's onboard link.

Synchronous and single-threaded on purpose: every figure a test asserts is read from the vehicle's own timestamps
(``time_boot_ms``, ``time_usec``), so a loaded machine changes how long a test takes, not what it measures. Wall-clock
timeouts only bound how long a test waits for something that should come.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

CLIENT_SYSTEM = 255
CLIENT_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
Message = mavlink.MAVLink_message


class NotSeen(AssertionError):
    """What a test waited for did not come within its wall-clock bound."""


@dataclass
class Received:
    """A message and the vehicle time it carries (s since boot), or that of the newest stamped message before it."""

    msg: Message
    t: float


_STAMPED_IN_USEC = frozenset({"HIGHRES_IMU", "ODOMETRY", "ALTITUDE", "ESTIMATOR_STATUS"})
"""Telemetry stamped with the boot time in µs (SYSTEM_TIME's time_usec is UNIX time; it has time_boot_ms)."""


def vehicle_time(msg: Message) -> float | None:
    """The vehicle's boot time a message carries (s), if it carries one."""
    boot_ms = getattr(msg, "time_boot_ms", None)
    if boot_ms is not None:
        return boot_ms * 1e-3
    if msg.get_type() in _STAMPED_IN_USEC:
        return msg.time_usec * 1e-6 if msg.time_usec else None
    return None


@dataclass
class Client:
    """The client side of an autopilot's onboard link: binds ``port`` (where the autopilot sends), answers from
    there, sends a heartbeat of ``heartbeat_type`` every wall second while it reads, and keeps the vehicle time of
    the newest stamped message."""

    port: int
    target_system: int
    heartbeat_type: int = mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    system: int = CLIENT_SYSTEM
    component: int = CLIENT_COMPONENT
    t: float = 0.0
    peer: tuple[str, int] | None = None
    sock: socket.socket = field(init=False)
    codec: mavlink.MAVLink = field(init=False)
    parser: mavlink.MAVLink = field(init=False)
    _beat: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("0.0.0.0", self.port))
        self.sock.settimeout(0.1)
        self.codec = mavlink.MAVLink(None, srcSystem=self.system, srcComponent=self.component)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def close(self) -> None:
        self.sock.close()

    # -- sending ---------------------------------------------------------------------------------------------------

    def send(self, msg: Message) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.codec), self.peer)

    def heartbeat(self) -> None:
        self.send(self.codec.heartbeat_encode(self.heartbeat_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def command(self, command: int, *params: float) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.send(self.codec.command_long_encode(self.target_system, 1, command, 0, *p))

    # -- receiving -------------------------------------------------------------------------------------------------

    def read(self, wall_s: float = 0.1) -> list[Received]:
        """What arrived within ``wall_s`` (at most one datagram's worth)."""
        now = time.monotonic()
        if self.peer is not None and now - self._beat >= 1.0:
            self._beat = now
            self.heartbeat()
        self.sock.settimeout(wall_s)
        try:
            data, sender = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        self.peer = sender
        out = []
        for msg in self.parser.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA" or msg.get_srcSystem() != self.target_system:
                continue
            stamp = vehicle_time(msg)
            if stamp is not None and msg.get_srcComponent() == 1:
                self.t = max(self.t, stamp)
            out.append(Received(msg, self.t))
        return out

    def until(self, done: Callable[[Received], bool], wall_s: float, what: str) -> tuple[Received, list[Received]]:
        """Read until a message satisfies ``done``; that message and everything before it."""
        seen: list[Received] = []
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            for r in self.read():
                seen.append(r)
                if done(r):
                    return r, seen
        raise NotSeen(f"{what}: not seen within {wall_s:g} s of wall time (vehicle time now {self.t:.2f} s)")

    def wait(self, kind: str, wall_s: float = 30.0, where: Callable[[Message], bool] = lambda m: True) -> Received:
        return self.until(lambda r: r.msg.get_type() == kind and where(r.msg), wall_s, kind)[0]

    def connect(self, wall_s: float = 30.0) -> Received:
        """The autopilot's first heartbeat; answered at once, so it knows its partner."""
        first = self.wait("HEARTBEAT", wall_s, lambda m: m.autopilot == mavlink.MAV_AUTOPILOT_PX4)
        self.heartbeat()
        return first

    def collect(self, vehicle_s: float, wall_s: float = 60.0) -> list[Received]:
        """Everything that arrives while the vehicle's clock advances by ``vehicle_s``."""
        end = self.t + vehicle_s
        return self.until(lambda r: r.t >= end, wall_s, f"{vehicle_s:g} s of vehicle time")[1]

    def ack(self, command: int, wall_s: float = 10.0) -> tuple[Message, list[Received]]:
        """The COMMAND_ACK for ``command`` and what came before it."""
        r, seen = self.until(
            lambda r: r.msg.get_type() == "COMMAND_ACK" and r.msg.command == command, wall_s, f"ack of {command}"
        )
        return r.msg, seen

    def ask(self, command: int, *params: float) -> Message:
        """Send a command and return its ack."""
        self.command(command, *params)
        return self.ack(command)[0]


def rates(received: Iterable[Received]) -> dict[str, float]:
    """Messages per second of vehicle time, per type, over the span the stamps cover."""
    items = list(received)
    if len(items) < 2 or items[-1].t <= items[0].t:
        return {}
    span = items[-1].t - items[0].t
    counts: dict[str, int] = {}
    for r in items:
        counts[r.msg.get_type()] = counts.get(r.msg.get_type(), 0) + 1
    return {kind: n / span for kind, n in counts.items()}
