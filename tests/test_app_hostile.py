"""Hostile and malformed input to the app: whatever arrives, the link and the vehicle never raise, never make a
non-finite control sample, and garbage changes nothing they know.

Property tests drive a live link (a real socket, discovered by a real autopilot heartbeat) through
``MavlinkLink.handle_datagram``, the socket's own entry point, with random bytes, real frames cut short, bit-flipped
or with a wrong CRC, unknown ids, MAVLink 1 frames and oversized datagrams, and the vehicle's handlers with random
field values (NaN and infinities included) in real, correctly checksummed frames. The flood test sends 100,000
fuzzed datagrams over loopback UDP at a live link and vehicle while a fake autopilot flies telemetry through it.
"""

from __future__ import annotations

import asyncio
import math
import random
import socket
import struct

import pytest
from fake_autopilot import FakeAutopilot
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from vehicle_waits import wait_heartbeat

from offboard.link.framing import split_frames, x25_crc
from offboard.link.transport import MavlinkLink
from offboard.vehicle import CommandRefused, Vehicle
from sitl_stub.simulator import Simulator

pytestmark = pytest.mark.timeout(60)

AUTOPILOT = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
ALTCTL = 2 << 16  # PX4 custom mode, main mode ALTCTL
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _pack(msg: mavlink.MAVLink_message, codec: mavlink.MAVLink = AUTOPILOT, v1: bool = False) -> bytes:
    data = msg.pack(codec, force_mavlink1=v1)
    codec.seq = (codec.seq + 1) % 256
    return data


HEARTBEAT = mavlink.MAVLink_heartbeat_message(2, 12, 1, 4 << 16 | 3 << 24, 3, 3)
REAL_MESSAGES = (
    HEARTBEAT,
    mavlink.MAVLink_attitude_quaternion_message(1000, 1, 0, 0, 0, 0.1, 0.2, 0.3, [0.0] * 4),
    mavlink.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
    mavlink.MAVLink_sys_status_message(*([0xFFFFFFFF] * 3), 500, 12000, 100, 90, 0, 0, 0, 0, 0, 0),
    mavlink.MAVLink_extended_sys_state_message(0, 1),
    mavlink.MAVLink_statustext_message(2, b"Arming denied: No offboard signal", 0, 0),
    mavlink.MAVLink_command_ack_message(176, 0, 0, 0, 1, 191),
)
REAL_FRAMES = (*(_pack(m) for m in REAL_MESSAGES), _pack(HEARTBEAT, v1=True))


class Live:
    """A started link that has discovered an autopilot at ``address``, with a vehicle on it."""

    def __init__(self, link: MavlinkLink, vehicle: Vehicle, sink: socket.socket) -> None:
        self.link, self.vehicle, self.sink = link, vehicle, sink
        self.address = sink.getsockname()
        self.samples = vehicle.telemetry.samples(maxsize=1_000_000)

    def feed(self, data: bytes) -> None:
        self.link.handle_datagram(data, self.address)

    def state(self) -> tuple[object, ...]:
        """Everything the link and the vehicle know about the autopilot (receive times included)."""
        v, link = self.vehicle, self.link
        return (
            link.autopilot,
            link.peer_address,
            v.telemetry.heartbeat,
            v.telemetry.attitude,
            v.telemetry.position,
            v.telemetry.sample,
            v.telemetry.sys_status,
            v.telemetry.extended_sys_state,
            v.telemetry.home,
            tuple(v.telemetry.status_log),
        )


async def _live() -> Live:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # where the link's replies go; never read
    sink.bind(("127.0.0.1", 0))
    link = await MavlinkLink("udpin://127.0.0.1:0").start()
    live = Live(link, Vehicle(link), sink)
    live.feed(_pack(HEARTBEAT))
    assert link.autopilot is not None
    return live


async def _close(live: Live) -> None:
    live.vehicle.close()
    await live.link.close()
    live.sink.close()


def _assert_finite_samples(live: Live) -> None:
    while (sample := live.samples.get_nowait()) is not None:
        s = sample.state
        values = (s.t, *s.x, *s.v, *s.Omega, *(x for row in s.R for x in row))
        assert all(math.isfinite(x) for x in values), sample
        for i in range(3):  # R is a rotation: orthonormal rows
            for j in range(3):
                dot = sum(s.R[i][k] * s.R[j][k] for k in range(3))
                assert dot == pytest.approx(1.0 if i == j else 0.0, abs=1e-6), s.R


# -- the checksum and the framing ----------------------------------------------------------------------------------


@given(st.binary(max_size=300))
def test_the_fast_checksum_is_pymavlinks_x25(data):
    assert x25_crc(data) == mavlink.x25crc(data).crc


@given(st.lists(st.tuples(st.sampled_from(REAL_FRAMES), st.binary(max_size=40)), max_size=8))
def test_frames_are_found_whole_between_garbage(parts):
    # Garbage without start markers never swallows a frame, so every real frame comes out exactly.
    cleaned = [(frame, bytes(b for b in junk if b not in (0xFD, 0xFE))) for frame, junk in parts]
    data = b"".join(junk + frame for frame, junk in cleaned)
    frames, bad = split_frames(data)
    assert frames == [frame for frame, _ in cleaned]
    assert bad == sum(1 for _, junk in cleaned if junk)


def _frame_length(frame: bytes) -> int:
    """The length a MAVLink frame's header gives it: MAVLink 2 header 10, MAVLink 1 header 6, payload, CRC 2, and
    a MAVLink 2 signature 13 when the signed flag is set."""
    if frame[0] == 0xFD:
        return 10 + frame[1] + 2 + (13 if frame[2] & 0x01 else 0)
    return 6 + frame[1] + 2


@given(st.one_of(st.binary(max_size=2000), st.lists(st.sampled_from(REAL_FRAMES) | st.binary(max_size=40))))
def test_random_bytes_split_into_whole_frames_and_counted_stretches_of_garbage(data):
    if isinstance(data, list):  # real frames among random bytes, which may cut or swallow them
        data = b"".join(data)
    frames, bad = split_frames(data)
    # The frames are pieces of the datagram, in order and apart, each as long as its own header says, starting at
    # a start marker; the stretches around them (before, between, after) are what ``bad`` counts.
    at, gaps = 0, 0
    for frame in frames:
        start = data.find(frame, at)
        assert start >= 0 and frame[0] in (0xFD, 0xFE) and len(frame) == _frame_length(frame)
        gaps += start > at
        at = start + len(frame)
    gaps += at < len(data)
    assert bad == gaps
    assert (bad == 0) == (sum(len(f) for f in frames) == len(data))


# -- datagrams at a live link ----------------------------------------------------------------------------------------


def _flip(frame: bytes, bits: list[int]) -> bytes:
    out = bytearray(frame)
    for bit in bits:
        out[bit // 8] ^= 1 << bit % 8
    return bytes(out)


@st.composite
def flipped_frames(draw: st.DrawFn) -> bytes:
    """A real frame with 1 to 3 distinct bits flipped (what ``--corrupt`` does to a datagram)."""
    frame = draw(st.sampled_from(REAL_FRAMES))
    return _flip(frame, draw(st.lists(st.integers(0, 8 * len(frame) - 1), min_size=1, max_size=3, unique=True)))


garbled_frames = st.one_of(
    st.builds(lambda f, n: f[: n % len(f)], st.sampled_from(REAL_FRAMES), st.integers(0, 300)),  # truncated
    flipped_frames(),
    st.builds(lambda f: f[:-2] + bytes([f[-2] ^ 0x5A, f[-1]]), st.sampled_from(REAL_FRAMES)),  # wrong CRC
)


@FUZZ
@given(st.lists(garbled_frames, min_size=1, max_size=20))
async def test_garbled_frames_change_nothing(datagrams):
    live = await _live()
    try:
        before = live.state()
        for data in datagrams:
            if data not in REAL_FRAMES:
                live.feed(data)
        assert live.state() == before
        c = live.link.counters
        assert c.datagrams_in == 1 + sum(d not in REAL_FRAMES for d in datagrams)
    finally:
        await _close(live)


anything = st.one_of(
    st.binary(max_size=600),
    st.builds(lambda seed, n: random.Random(seed).randbytes(n), st.integers(), st.integers(1500, 65_000)),  # oversized
    st.builds(lambda a, b: a + b, st.sampled_from(REAL_FRAMES), st.binary(max_size=100)),  # a frame, then junk
    st.builds(  # an id the dialect does not know, well framed
        lambda f, msg_id: f[:7] + msg_id.to_bytes(3, "little") + f[10:],
        st.sampled_from(REAL_FRAMES[:-1]),
        st.integers(0, 0xFFFFFF).filter(lambda i: i not in mavlink.mavlink_map),
    ),
    garbled_frames,
)


@FUZZ
@given(st.lists(anything, min_size=1, max_size=20))
async def test_no_datagram_makes_the_link_or_the_vehicle_raise(datagrams):
    live = await _live()
    try:
        for data in datagrams:
            live.feed(data)
        assert live.link.counters.datagrams_in == 1 + len(datagrams)
        _assert_finite_samples(live)
    finally:
        await _close(live)


# -- random field values in real frames ----------------------------------------------------------------------------

_INTS = {"int8_t": 8, "int16_t": 16, "int32_t": 32, "int64_t": 64, "uint8_t": 8, "uint16_t": 16, "uint32_t": 32}
_INTS["uint64_t"] = 64


def _field(kind: str, length: int) -> st.SearchStrategy[object]:
    if kind == "char":
        return st.binary(max_size=length or 1)
    if kind in ("float", "double"):
        one = st.floats(width=32 if kind == "float" else 64)  # NaN and both infinities included
    else:
        bits = _INTS[kind]
        one = st.integers(-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if kind[0] == "i" else st.integers(0, 2**bits - 1)
    return st.lists(one, min_size=length, max_size=length) if length else one


def _message(cls: type[mavlink.MAVLink_message]) -> st.SearchStrategy[mavlink.MAVLink_message]:
    return st.builds(
        cls,
        *(_field(kind, length) for kind, length in zip(cls.fieldtypes, cls.array_lengths, strict=True)),
    )


HANDLED = (
    mavlink.MAVLink_attitude_quaternion_message,
    mavlink.MAVLink_local_position_ned_message,
    mavlink.MAVLink_heartbeat_message,
    mavlink.MAVLink_command_ack_message,
    mavlink.MAVLink_statustext_message,
    mavlink.MAVLink_sys_status_message,
    mavlink.MAVLink_extended_sys_state_message,
    mavlink.MAVLink_home_position_message,
)
# Attitudes and positions whose values are near what a vehicle sends, so that random ones also pair into samples.
near_attitudes = st.builds(
    lambda t, q, w: mavlink.MAVLink_attitude_quaternion_message(t, *q, *w, [0.0] * 4),
    st.integers(0, 5000),
    st.lists(
        st.floats(-1.5, 1.5, width=32) | st.sampled_from([math.nan, math.inf, 1e-30, 1e30]), min_size=4, max_size=4
    ),
    st.lists(st.floats(-1e3, 1e3, width=32) | st.sampled_from([math.nan, -math.inf]), min_size=3, max_size=3),
)
near_positions = st.builds(
    lambda t, xv: mavlink.MAVLink_local_position_ned_message(t, *xv),
    st.integers(0, 5000),
    st.lists(st.floats(-1e6, 1e6, width=32) | st.sampled_from([math.nan, math.inf]), min_size=6, max_size=6),
)


@FUZZ
@given(st.lists(st.one_of(*(_message(cls) for cls in HANDLED), near_attitudes, near_positions), max_size=30))
@pytest.mark.slow
async def test_random_field_values_never_raise_nor_make_a_non_finite_sample(messages):
    live = await _live()
    try:
        for msg in messages:
            before = live.vehicle.telemetry.attitude
            live.feed(_pack(msg))
            if msg.get_type() == "ATTITUDE_QUATERNION":
                q = (msg.q1, msg.q2, msg.q3, msg.q4)
                unusable = not all(math.isfinite(x) for x in (*q, msg.rollspeed, msg.pitchspeed, msg.yawspeed))
                unusable = unusable or abs(sum(x * x for x in q) - 1.0) > 0.1
                if unusable:
                    assert live.vehicle.telemetry.attitude == before
        _assert_finite_samples(live)
    finally:
        await _close(live)


async def test_an_endless_status_text_is_cut_after_eight_chunks():
    live = await _live()
    try:
        for i in range(20):
            live.feed(_pack(mavlink.MAVLink_statustext_message(6, (b"%02d" % i) * 25, 7, i)))
        texts = [s.text for s in live.vehicle.telemetry.status_log]
        assert texts == ["".join(f"{i:02d}" * 25 for i in range(8)), "".join(f"{i:02d}" * 25 for i in range(8, 16))]
    finally:
        await _close(live)


# -- a flood over UDP ---------------------------------------------------------------------------------------------

FLOOD = 100_000
BATCH = 50  # datagrams in flight at once: few enough that the socket's buffer never overflows


def _fuzzed(rng: random.Random, genuine: list[bytes], foreign: mavlink.MAVLink, discovered: bool) -> bytes:
    kind = rng.random()
    if kind < 0.30:
        return rng.randbytes(rng.randint(0, 280))
    frame = rng.choice(genuine)
    if kind < 0.55:
        bits = rng.sample(range(8 * len(frame)), rng.randint(1, 3))
        return _flip(frame, bits)
    if kind < 0.65:
        return frame[: rng.randrange(len(frame))]
    if kind < 0.72:
        return frame[:-1] + bytes([frame[-1] ^ 0xFF])
    if kind < 0.79:
        return frame[:7] + rng.choice((0x7777, 0xABCDEF, 0x10000)).to_bytes(3, "little") + frame[10:]
    if kind < 0.86:
        return b"\xfe" + rng.randbytes(rng.randint(5, 60))  # MAVLink 1 framing, random content
    if kind < 0.87:
        return rng.randbytes(rng.randint(1500, 9000))
    if kind < 0.97:
        # Valid messages from other systems; no heartbeat before the autopilot's, as the first one heard is the
        # autopilot (discovery takes the first vehicle that speaks).
        foreign.srcSystem = rng.randint(2, 254)
        return _pack(rng.choice(REAL_MESSAGES[0 if discovered else 1 :]), foreign)
    return b""


@pytest.mark.timeout(20)  # 2-4 s measured
@pytest.mark.slow
async def test_a_flood_of_fuzzed_datagrams_loses_no_genuine_telemetry_and_the_app_still_answers():
    received = asyncio.Event()
    target = 0
    errors: list[dict[str, object]] = []
    asyncio.get_running_loop().set_exception_handler(lambda _loop, context: errors.append(context))

    def on_frame(_frame) -> None:
        if link.counters.datagrams_in >= target:
            received.set()

    fake = await FakeAutopilot().start()
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    link = await MavlinkLink("udpin://127.0.0.1:0", on_frame=on_frame).start()
    vehicle = Vehicle(link)
    samples = vehicle.telemetry.samples(maxsize=100_000)
    fake.responder = lambda cmd: mavlink.MAV_RESULT_ACCEPTED
    rng = random.Random(7)
    genuine = [_pack(m) for m in REAL_MESSAGES]
    foreign = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    to = link.local_address
    sent = ticks = 0
    try:
        while sent < FLOOD:
            for _ in range(BATCH):
                attacker.sendto(_fuzzed(rng, genuine, foreign, sent > FLOOD // 2), to)
                sent += 1
            if sent == FLOOD // 2:
                fake.heartbeat(to)  # the autopilot shows up in the middle of the flood
            elif sent > FLOOD // 2:
                ticks += 1
                t = 10_000 + 4 * ticks
                fake.send_raw(
                    fake.pack(mavlink.MAVLink_local_position_ned_message(t, ticks * 1e-3, 0, -1, 0, 0, 0))
                    + fake.pack(mavlink.MAVLink_attitude_quaternion_message(t, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4)),
                    to,
                )
            target = sent + ticks + (sent >= FLOOD // 2)
            received.clear()
            if link.counters.datagrams_in < target:
                await asyncio.wait_for(received.wait(), 5)

        assert errors == []  # nothing raised in the link's datagram callback
        c = link.counters
        assert c.datagrams_in == FLOOD + ticks + 1
        assert c.bad_data > FLOOD // 2 and c.unknown_messages > 0
        assert c.foreign_system > 0 and c.before_discovery > 0
        assert link.autopilot is not None and link.autopilot.system_id == 1
        assert link.peer_address == fake.address
        got = [samples.get_nowait() for _ in range(ticks)]
        assert samples.get_nowait() is None
        assert [s.state.x[0] for s in got if s is not None] == pytest.approx([k * 1e-3 for k in range(1, ticks + 1)])
        assert vehicle.telemetry.mode == "AUTO.LOITER"

        await vehicle.commands.set_mode("OFFBOARD")  # and it still answers
        assert (await fake.expect("COMMAND_LONG")).command == mavlink.MAV_CMD_DO_SET_MODE
    finally:
        vehicle.close()
        await link.close()
        attacker.close()
        fake.close()


def test_the_fake_frames_are_real():
    parser = mavlink.MAVLink(None)
    assert [parser.decode(bytearray(f)).get_type() for f in REAL_FRAMES] == [
        *(m.get_type() for m in REAL_MESSAGES),
        "HEARTBEAT",
    ]
    assert struct.unpack_from("<H", REAL_FRAMES[0], len(REAL_FRAMES[0]) - 2)[0] == x25_crc(
        REAL_FRAMES[0][1:-2] + bytes([mavlink.MAVLink_heartbeat_message.crc_extra])
    )


# -- who may command -----------------------------------------------------------------------------------------------


async def test_a_second_autopilot_on_the_port_is_never_listened_to():
    """sitl_stub is the autopilot; a fake one with system id 2 shouts at the same port: armed in ALTCTL, flying
    100 m away with newer timestamps, acknowledging every arm at once. The app pairs only the stub's telemetry, keeps
    the stub's mode, takes the stub's refusal, and sends the impostor nothing."""
    async with MavlinkLink("udpin://127.0.0.1:0") as link, Simulator(port=link.local_address[1], local_port=0):
        vehicle = Vehicle(link)
        await wait_heartbeat(vehicle, 5)
        await vehicle.commands.request_telemetry()
        impostor = await FakeAutopilot(system_id=2).start()
        to = link.local_address

        async def shout() -> None:
            t = 10_000_000
            while True:
                t += 2
                impostor.heartbeat(to, custom_mode=ALTCTL, armed=True)
                impostor.send(mavlink.MAVLink_local_position_ned_message(t, 100, 100, -50, 9, 9, 9), to)
                impostor.send(mavlink.MAVLink_attitude_quaternion_message(t, 0, 1, 0, 0, 5, 5, 5, [0.0] * 4), to)
                impostor.send(mavlink.MAVLink_command_ack_message(400, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191), to)
                await asyncio.sleep(0.002)  # a traffic generator's pace, not a synchronisation

        shouting = asyncio.create_task(shout())
        try:
            stream = vehicle.telemetry.samples(maxsize=1000)
            got = [await stream.get() for _ in range(100)]
            await vehicle.commands.set_mode("OFFBOARD")
            with pytest.raises(CommandRefused, match=r"^arm: TEMPORARILY_REJECTED"):
                await vehicle.commands.arm()  # the stub refuses; the impostor's ACCEPTED is not taken
        finally:
            shouting.cancel()
            await asyncio.gather(shouting, return_exceptions=True)
        assert all(abs(s.state.x[0]) < 1 and s.state.t < 1000 for s in got)
        assert (
            vehicle.telemetry.mode in ("OFFBOARD", "AUTO.LOITER") and not vehicle.telemetry.armed
        )  # the stub's, never ALTCTL
        assert link.autopilot is not None and link.autopilot.system_id == 1
        assert link.counters.foreign_system > 300
        assert impostor.datagrams == []
        impostor.close()
        vehicle.close()
