"""sitl_stub against hostile and malformed input: garbage, broken frames, MAVLink 1, oversized datagrams, values
meant to break the handlers, messages for other systems, and a flood over loopback UDP.

The fuzzing runs in-process (``Simulator.inject`` and ``Simulator.step``, no socket, no clock); the flood uses a real
socket. Invariants: nothing raises (``rejected`` stays 0), the plant stays finite, the mode is a PX4 mode, only a
valid ARM_DISARM arms, and input that is not a valid message for this vehicle changes no state at all.
"""

from __future__ import annotations

import asyncio
import math
import random
import socket
import struct
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc
from test_stub_pymavlink import is_type, stub, until

from sitl_stub import params
from sitl_stub.commander import Mode
from sitl_stub.mavlink_io import FloodLimit
from sitl_stub.simulator import Simulator, carries_setpoint

NAN, INF = math.nan, math.inf
GCS = (255, 190)
UDP_MAX = 65507

_packer = mavlink.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])


def pack(msg: mavlink.MAVLink_message, source: tuple[int, int] = GCS, v1: bool = False) -> bytes:
    _packer.srcSystem, _packer.srcComponent = source
    _packer.seq = (_packer.seq + 1) & 0xFF
    return msg.pack(_packer, force_mavlink1=v1)


def frame_v2(msg_id: int, payload: bytes, crc_extra: int, source: tuple[int, int] = GCS) -> bytes:
    """A MAVLink 2 frame built by hand (payload as given, e.g. with an extension the bundled dialect lacks)."""
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, *source, msg_id & 0xFFFF, msg_id >> 16)
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)


def sim() -> Simulator:
    return Simulator(port=14540, local_port=0, speed="max", seed=3)


def finite_state(s: Simulator) -> bool:
    state = s.plant.state
    values = (*state.p, *state.v, *state.q, *state.w)
    return all(math.isfinite(x) for x in values) and abs(math.fsum(x * x for x in state.q) - 1.0) < 1e-6


def is_valid_arm(msg: mavlink.MAVLink_message) -> bool:
    """A COMMAND_LONG/INT that PX4 would take as a request to arm (whether or not the checks then allow it)."""
    if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT") or msg.command != 400:
        return False
    p1 = msg.param1
    return msg.target_system == 1 and msg.target_component in (0, 1) and math.isfinite(p1) and 0.5 <= p1 < 1.5


# --- strategies ---------------------------------------------------------------------------------------------------

floats = st.floats(width=32)  # NaN and infinities included
targets = st.sampled_from([(1, 1), (1, 0), (0, 0), (2, 1), (1, 100), GCS]) | st.tuples(
    st.integers(0, 255), st.integers(0, 255)
)
commands = st.sampled_from([400, 176, 22, 21, 20, 192, 185, 512, 520, 519, 410, 528, 511, 510, 420, 31010]) | (
    st.integers(0, 65535)
)
modes = st.sampled_from([int(m) for m in Mode]) | st.integers(0, 2**32 - 1)
names = st.sampled_from([s.name for s in params.SPECS] + ["_HASH_CHECK", ""]) | st.text(max_size=16)
param_ids = names.map(lambda s: s.encode("utf-8")[:16]) | st.binary(max_size=16)


@st.composite
def command_long(draw: st.DrawFn) -> mavlink.MAVLink_message:
    target = draw(targets)
    p = [draw(floats) for _ in range(7)]
    return mavlink.MAVLink_command_long_message(*target, draw(commands), draw(st.integers(0, 255)), *p)


@st.composite
def command_int(draw: st.DrawFn) -> mavlink.MAVLink_message:
    target = draw(targets)
    frame, cmd = draw(st.integers(0, 255)), draw(commands)
    p = [draw(floats) for _ in range(4)]
    x, y = draw(st.integers(-(2**31), 2**31 - 1)), draw(st.integers(-(2**31), 2**31 - 1))
    return mavlink.MAVLink_command_int_message(*target, frame, cmd, 0, 0, *p, x, y, draw(floats))


@st.composite
def arm(draw: st.DrawFn) -> mavlink.MAVLink_message:
    """ARM_DISARM for the vehicle, valid or nearly so, forced or not, so that the fuzzer does fly."""
    p1 = draw(st.sampled_from([1.0, 0.0, 1.49, 1.5, 0.49, -1.0, NAN, INF]))
    p2 = draw(st.sampled_from([0.0, 21196.0, 21196.4, NAN]))
    return mavlink.MAVLink_command_long_message(1, draw(st.sampled_from([1, 0])), 400, 0, p1, p2, *[NAN] * 5)


@st.composite
def setpoint(draw: st.DrawFn) -> bytes:
    """SET_ATTITUDE_TARGET with any values, with or without the thrust_body extension."""
    target = draw(st.sampled_from([(1, 1), (0, 0), (2, 1)]) | st.tuples(st.integers(0, 255), st.integers(0, 255)))
    q = [draw(floats) for _ in range(4)] if draw(st.booleans()) else [1.0, 0.0, 0.0, 0.0]
    rates = [draw(floats) for _ in range(3)]
    thrust = draw(floats | st.floats(0, 1))
    mask = draw(st.sampled_from([7, 128, 0, 195, 32 | 7, 64 | 7]) | st.integers(0, 255))
    payload = struct.pack("<I4f3ffBBB", draw(st.integers(0, 2**32 - 1)), *q, *rates, thrust, *target, mask)
    if draw(st.booleans()):
        payload += struct.pack("<3f", *(draw(floats) for _ in range(3)))
    return frame_v2(82, payload, mavlink.MAVLink_set_attitude_target_message.crc_extra)


def set_mode() -> st.SearchStrategy[mavlink.MAVLink_message]:
    return st.builds(
        mavlink.MAVLink_set_mode_message, st.sampled_from([1, 0, 2]) | st.integers(0, 255), st.integers(0, 255), modes
    )


def param_set() -> st.SearchStrategy[mavlink.MAVLink_message]:
    return st.builds(
        lambda t, name, value, kind: mavlink.MAVLink_param_set_message(*t, name, value, kind),
        targets,
        param_ids,
        floats,
        st.integers(0, 255),
    )


def param_read() -> st.SearchStrategy[mavlink.MAVLink_message]:
    return st.builds(
        lambda t, name, index: mavlink.MAVLink_param_request_read_message(*t, name, index),
        targets,
        param_ids,
        st.integers(-(2**15), 2**15 - 1),
    )


messages = st.one_of(
    command_long(),
    command_int(),
    arm(),
    arm(),
    set_mode(),
    param_set(),
    param_read(),
    st.builds(mavlink.MAVLink_param_request_list_message, st.integers(0, 255), st.integers(0, 255)),
    st.builds(mavlink.MAVLink_timesync_message, st.integers(-(2**63), 2**63 - 1), st.integers(-(2**63), 2**63 - 1)),
    st.builds(
        mavlink.MAVLink_ping_message,
        st.integers(0, 2**64 - 1),
        st.integers(0, 2**32 - 1),
        st.integers(0, 255),
        st.integers(0, 255),
    ),
)


@st.composite
def datagram(draw: st.DrawFn) -> tuple[bytes, list[mavlink.MAVLink_message]]:
    """A datagram and the valid messages it holds (for the arming invariant)."""
    kind = draw(st.sampled_from(["message", "message", "v1", "setpoint", "several", "broken", "garbage"]))
    if kind == "setpoint":
        return draw(setpoint()), []
    if kind == "garbage":
        return draw(st.binary(max_size=600)), []
    msg = draw(messages)
    if kind == "message":
        return pack(msg), [msg]
    if kind == "v1":
        return pack(msg, v1=True), [msg]
    if kind == "several":
        more = draw(st.lists(messages, max_size=8))
        return b"".join(pack(m) for m in [msg, *more]), [msg, *more]
    return draw(broken(pack(msg))), []


def broken(frame: bytes) -> st.SearchStrategy[bytes]:
    """A frame made invalid: cut short, a bit or two flipped, a wrong checksum."""

    def flip(bits: list[int]) -> bytes:
        out = bytearray(frame)
        for bit in set(bits):
            out[bit >> 3] ^= 1 << (bit & 7)
        return bytes(out) if out != frame else bytes(out[:-1])

    n_bits = len(frame) * 8
    return st.one_of(
        st.integers(1, len(frame) - 1).map(lambda n: frame[:n]),
        st.lists(st.integers(0, n_bits - 1), min_size=1, max_size=3).map(flip),
        st.integers(1, 0xFFFF).map(lambda x: frame[:-2] + bytes([frame[-2] ^ (x & 0xFF), frame[-1] ^ (x >> 8)])),
    )


# --- fuzzing --------------------------------------------------------------------------------------------------------


def flying(how: str) -> Simulator:
    """A simulator on the ground, climbing in OFFBOARD on attitude setpoints, or climbing in AUTO.TAKEOFF."""
    s = sim()
    if how == "offboard":
        climb = pack(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.7))
        s.inject(climb)
        s.inject(pack(mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)))
        s.inject(pack(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
        for _ in range(30):
            s.step(5)
            s.inject(climb)
    elif how == "takeoff":
        s.inject(pack(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)))
        s.inject(pack(mavlink.MAVLink_command_long_message(1, 1, 22, 0, *[NAN] * 7)))
        s.step(200)
    assert how == "ground" or (s.commander.armed and s.plant.state.p[2] < -0.2)
    return s


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(["ground", "offboard", "takeoff"]),
    st.lists(st.tuples(datagram(), st.integers(0, 40)), min_size=1, max_size=25),
)
@pytest.mark.slow
def test_fuzzed_messages_never_raise_and_keep_the_vehicle_sane(start, script):
    s = flying(start)
    for (data, valid), ticks in script:
        was_armed = s.commander.armed
        s.inject(data)
        if s.commander.armed and not was_armed:
            assert any(is_valid_arm(m) for m in valid), "armed without a valid ARM_DISARM"
        s.step(ticks)
        assert isinstance(s.commander.mode, Mode) and s.commander.mode in Mode
        assert finite_state(s)
    assert s.link_counters.rejected == 0


def foreign(draw: st.DrawFn) -> bytes:
    """A valid message that is not for this vehicle, or claims to come from it."""
    other = draw(st.integers(2, 255))
    choice = draw(st.integers(0, 4))
    if choice == 0:
        msg = mavlink.MAVLink_set_attitude_target_message(0, other, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.9)
    elif choice == 1:
        msg = mavlink.MAVLink_set_mode_message(other, 1, int(Mode.OFFBOARD))
    elif choice == 2:
        msg = mavlink.MAVLink_param_set_message(other, 1, b"MIS_TAKEOFF_ALT", 9.0, 9)
    elif choice == 3:
        msg = mavlink.MAVLink_command_long_message(1, draw(st.integers(2, 255)), 400, 0, 1, 21196, *[0.0] * 5)
    else:  # our own ids: PX4 ignores messages from itself
        return pack(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 21196, *[0.0] * 5), source=(1, 1))
    return pack(msg)


@st.composite
def harmless(draw: st.DrawFn) -> bytes:
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return draw(st.binary(min_size=1, max_size=600))
    if kind == 1:
        return foreign(draw)
    unknown = frame_v2(draw(st.integers(20000, 2**24 - 1)), draw(st.binary(max_size=40)), 0)
    if kind == 2:
        return unknown
    return draw(broken(pack(draw(messages))))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(harmless(), st.integers(0, 30)), min_size=1, max_size=30))
@pytest.mark.slow
def test_input_that_is_no_valid_message_for_this_vehicle_changes_nothing(script):
    hit, reference = sim(), sim()
    for data, ticks in script:
        hit.inject(data)
        hit.step(ticks)
        reference.step(ticks)
    assert hit.commander == reference.commander and hit.plant.state == reference.plant.state
    assert hit.counters.setpoints == hit.counters.commands == 0 and hit.link_counters.rejected == 0


def test_each_kind_of_malformed_input_is_counted_where_it_belongs():
    s = sim()
    ping = mavlink.MAVLink_ping_message(1, 2, 0, 0)
    good = pack(ping)
    s.inject(random.Random(1).randbytes(300).replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00"))
    s.inject(good[:-3])  # cut off
    s.inject(good[:-2] + bytes([good[-2] ^ 0x5A, good[-1]]))  # wrong CRC
    s.inject(frame_v2(60000, b"\x01\x02", 0))  # a message id nobody knows
    s.inject(pack(ping, v1=True))  # MAVLink 1 is still MAVLink
    counts = s.link_counters
    assert (counts.bad_data, counts.unknown, counts.messages_in) == (3, 1, 1)
    # one datagram of UDP's largest size, packed with thousands of frames
    many = pack(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), source=(42, 1))
    big = many * (UDP_MAX // len(many))
    s.inject(big + b"\xfd" * (UDP_MAX - len(big)))
    assert counts.messages_in == 1 + UDP_MAX // len(many) and counts.datagrams_in == 6
    assert counts.rejected == 0 and not s.commander.armed


def test_lockstep_pacing_sees_setpoints_for_this_vehicle_in_raw_bytes():
    sp = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
    broadcast = mavlink.MAVLink_set_attitude_target_message(0, 0, 0, 0, [0, 0, 0, 0], 0, 0, 0, 0)  # trailing zeros cut
    other = mavlink.MAVLink_set_attitude_target_message(0, 2, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
    ping = pack(mavlink.MAVLink_ping_message(1, 2, 0, 0))
    assert carries_setpoint(ping + pack(sp)) and carries_setpoint(pack(broadcast))
    assert carries_setpoint(pack(sp, v1=True))
    assert not carries_setpoint(pack(other)) and not carries_setpoint(ping) and not carries_setpoint(b"\xfd\x30")
    assert not carries_setpoint(pack(sp)[:30])  # the target bytes are missing


# --- who may command ------------------------------------------------------------------------------------------------


def test_only_messages_for_this_vehicle_act_from_any_sender_but_itself():
    s = sim()
    before = s.commander
    for target in ((2, 1), (1, 2), (255, 190)):
        s.inject(pack(mavlink.MAVLink_set_attitude_target_message(0, *target, 7, [1, 0, 0, 0], 0, 0, 0, 0.9)))
        s.inject(pack(mavlink.MAVLink_param_set_message(*target, b"MIS_TAKEOFF_ALT", 9.0, 9)))
        s.inject(pack(mavlink.MAVLink_command_long_message(*target, 176, 0, 1, 6, 0, 0, 0, 0, 0)))
    s.inject(pack(mavlink.MAVLink_set_mode_message(2, 1, int(Mode.POSCTL))))
    s.inject(pack(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0), source=(1, 1)))
    assert s.commander == before and s.counters.setpoints == s.counters.commands == 0
    assert s.counters.foreign == 3 * 2 + 1 + 1  # 6 setpoints and params, SET_MODE, and the 176 to a heard target
    # PX4 checks the target, not the sender: any system may command the vehicle (the app is 1/191, QGC 255/190)
    s.inject(pack(mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 3, 0, 0, 0, 0, 0), source=(42, 7)))
    s.inject(pack(mavlink.MAVLink_set_attitude_target_message(0, 0, 0, 7, [1, 0, 0, 0], 0, 0, 0, 0.5), (1, 191)))
    assert s.commander.mode is Mode.POSCTL and s.counters.commands == 1 and s.counters.setpoints == 1
    assert s.commander.offboard_signal(s.time_s)


# --- the flood limit ------------------------------------------------------------------------------------------------


def test_a_flood_is_cut_to_the_limit_per_source_and_the_peer_keeps_its_own_allowance():
    limit = FloodLimit(datagrams_per_s=100.0, bytes_per_s=10_000.0, burst_s=0.5)
    s = Simulator(port=14540, local_port=0, speed="max", flood_limit=limit)
    peer, stranger = ("127.0.0.1", 5000), ("127.0.0.1", 6000)
    ping = pack(mavlink.MAVLink_ping_message(1, 2, 0, 0))
    s.inject(ping, peer)
    for _ in range(200):
        s.inject(ping, stranger)
    counts = s.link_counters
    assert counts.flood_dropped == 150 and counts.messages_in == 1 + 50  # the burst: 0.5 s of 100 datagrams/s
    s.inject(ping, peer)
    assert counts.messages_in == 52  # the peer was not starved
    s.step(24)  # each tick refills for the time since the last: 23 ticks, 0.092 s, 9.2 datagrams: 10 more get in
    for _ in range(20):
        s.inject(ping, stranger)
    assert counts.flood_dropped == 160 and counts.messages_in == 62
    s.inject(bytes(20_000), peer)  # one big datagram overdraws the peer's 5000 bytes: the next waits for the refill
    s.inject(ping, peer)
    assert counts.flood_dropped == 161 and counts.datagrams_in == counts.flood_dropped + 1 + 50 + 1 + 10 + 1
    s.step(250 * 2)
    s.inject(ping, peer)
    assert counts.messages_in == 63


def flood_datagram(rng: random.Random, frames: list[bytes]) -> bytes:
    """One fuzzed datagram: garbage, a broken, foreign or unknown frame, MAVLink 1, or several such frames."""
    kind = rng.randrange(8)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 300))
    frame = frames[rng.randrange(len(frames))]
    if kind == 1:
        return frame[: rng.randrange(1, len(frame))]
    if kind in (2, 3):
        out = bytearray(frame)
        for _ in range(rng.randint(1, 3)):
            out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
        return bytes(out)
    if kind == 4:
        return frame[:-2] + rng.randbytes(2)
    if kind == 5:
        return frame_v2(rng.randrange(20000, 2**24), rng.randbytes(rng.randrange(40)), 0)
    if kind == 6:
        return b"".join(frames[rng.randrange(len(frames))] for _ in range(rng.randint(2, 20)))
    return rng.randbytes(rng.randrange(300, 1400))


def flood_frames() -> list[bytes]:
    """Frames the flood is made of: valid only for other systems (or from the vehicle itself), v2 and v1."""
    msgs = [
        mavlink.MAVLink_command_long_message(7, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0),
        mavlink.MAVLink_set_attitude_target_message(0, 7, 1, 7, [1, 0, 0, 0], 0, 0, 0, 1.0),
        mavlink.MAVLink_set_mode_message(7, 1, int(Mode.OFFBOARD)),
        mavlink.MAVLink_param_set_message(7, 1, b"SIH_MASS", 0.1, 9),
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
        mavlink.MAVLink_param_request_list_message(7, 1),
    ]
    frames = [pack(m) for m in msgs] + [pack(m, v1=True) for m in msgs]
    frames.append(pack(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0), source=(1, 1)))
    return frames


FLOOD = 100_000
BURST = 100
FLOOD_RATE = 40_000  # datagrams/s offered


def kernel_drops(port: int) -> int:
    """Datagrams the kernel dropped for the UDP socket bound to ``port`` on 127.0.0.1 (its receive buffer was full)."""
    local = f"0100007F:{port:04X}"
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[1] == local:
            return int(fields[-1])
    raise LookupError(f"no UDP socket on 127.0.0.1:{port}")


def blast(port: int, seed: int, count: int) -> None:
    """The attacker: ``count`` fuzzed datagrams to 127.0.0.1:``port``, the last two of UDP's largest size, in bursts
    of :data:`BURST` at about :data:`FLOOD_RATE` a second (several times what the stub can read: a flood, but one that
    the kernel does not mostly drop before the stub sees it). Run in a process of its own (``python
    tests/test_stub_hostile.py PORT SEED COUNT``), so that the stub keeps its interpreter to itself."""
    rng = random.Random(seed)
    frames = flood_frames()
    flood = [flood_datagram(rng, frames) for _ in range(count - 2)]
    flood += [rng.randbytes(UDP_MAX), b"".join(frames) * (UDP_MAX // len(b"".join(frames)))]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
        start = time.monotonic()
        for i in range(0, count, BURST):
            for data in flood[i : i + BURST]:
                attacker.sendto(data, ("127.0.0.1", port))
            ahead = start + (i + BURST) / FLOOD_RATE - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)  # traffic shaping, not synchronisation


@pytest.mark.skipif(not Path("/proc/net/udp").exists(), reason="counts the kernel's drops from /proc/net/udp")
@pytest.mark.slow
async def test_a_flood_of_100k_fuzzed_datagrams_leaves_the_vehicle_answering_and_unchanged():
    async with stub(speed=1.0) as (s, client):
        client.command(512, 0)  # be the peer, as a client is
        await client.ack(512)
        before, commands_before = s.commander, s.counters.commands
        counts = s.link_counters
        read_before, dropped_before = counts.datagrams_in, kernel_drops(s.local_port)
        attacker = await asyncio.create_subprocess_exec(sys.executable, __file__, str(s.local_port), "2024", str(FLOOD))
        assert await attacker.wait() == 0

        def accounted() -> int:
            return counts.datagrams_in - read_before + kernel_drops(s.local_port) - dropped_before

        await until(lambda: accounted() >= FLOOD, client)
        assert accounted() == FLOOD  # every datagram was read by the stub or dropped by the kernel
        parsed = counts.datagrams_in - read_before - counts.flood_dropped
        assert counts.flood_dropped > 0 and parsed > 0 and counts.rejected == 0
        assert s.commander == before and s.counters.commands == commands_before
        client.command(512, 0)
        assert (await client.ack(512)).result == mavlink.MAV_RESULT_ACCEPTED
        first, _ = await client.receive(is_type("HEARTBEAT"))
        await client.receive(is_type("HEARTBEAT"))
        assert not first.base_mode & 128 and first.custom_mode == int(Mode.AUTO_LOITER)


@pytest.mark.parametrize("field", ["datagrams_per_s", "bytes_per_s", "burst_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, INF, NAN])
def test_a_flood_limit_must_be_positive_and_finite(field, value):
    with pytest.raises(ValueError, match=f"flood limit {field} must be a finite number > 0"):
        FloodLimit(**{field: value})


if __name__ == "__main__":
    blast(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]))
