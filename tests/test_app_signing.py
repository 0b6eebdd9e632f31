"""MAVLink 2 signing in the app: keys in and bad keys out, signed sending, and a keyed link that lets no one in.

The peers are real UDP sockets on loopback speaking real MAVLink 2 bytes: the fake autopilot with a signing codec,
sitl_stub with the same key (in process) and, end to end, ``offboard fly --signing-key-file`` against the built-in
simulator. Signatures are checked here with plain hashlib, independently of the code under test.
"""

from __future__ import annotations

import datetime
import hashlib
import itertools
import json
import time

import pytest
from fake_autopilot import FakeAutopilot, FrameWaiter
from flight_helpers import PLANS, fly
from pymavlink.dialects.v20 import common as mavlink
from vehicle_waits import wait_heartbeat

from offboard.link.signing import MessageSigning, SigningKeyError, parse_key_hex, read_key_file
from offboard.link.transport import LinkError, MavlinkLink
from offboard.log.reader import open_log
from offboard.log.schema import MAVLINK_IN, MAVLINK_OUT
from offboard.vehicle import TELEMETRY_STREAMS, Vehicle
from sitl_stub.simulator import Simulator

pytestmark = pytest.mark.timeout(60)

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
EPOCH = datetime.datetime(2015, 1, 1, tzinfo=datetime.UTC).timestamp()


def _now_ticks() -> int:
    return int((time.time() - EPOCH) * 100_000)


def _sign(codec: mavlink.MAVLink, key: bytes, *, link_id: int = 7, timestamp: int | None = None) -> None:
    codec.signing.secret_key = key
    codec.signing.sign_outgoing = True
    codec.signing.link_id = link_id
    codec.signing.timestamp = _now_ticks() if timestamp is None else timestamp


def _signature_block(frame: bytes) -> tuple[int, int, bool]:
    """(link id, timestamp, signature valid with KEY), from the frame's bytes alone."""
    link_id, stamp, mac = frame[-13], int.from_bytes(frame[-12:-6], "little"), frame[-6:]
    return link_id, stamp, hashlib.sha256(KEY + frame[:-6]).digest()[:6] == mac


def _frames(datagram: bytes) -> list[bytes]:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return [bytes(m.get_msgbuf()) for m in parser.parse_buffer(datagram) or [] if m.get_type() != "BAD_DATA"]


@pytest.fixture
async def fake():
    peer = await FakeAutopilot().start()
    yield peer
    peer.close()


# -- keys ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text", [KEY.hex(), KEY.hex().upper(), f"  {KEY.hex()}\n", " ".join([KEY.hex()[:32], KEY.hex()[32:]])]
)
def test_a_key_is_64_hex_digits(text):
    assert parse_key_hex(text) == KEY


BAD_KEYS = [
    ("", "--signing-key is empty: expected 64 hex digits (32 bytes)"),
    ("   \n", "--signing-key is empty: expected 64 hex digits (32 bytes)"),
    (KEY.hex()[:-2], "--signing-key has 62 hex digits: expected 64 hex digits (32 bytes)"),
    (KEY.hex() + "ab", "--signing-key has 66 hex digits: expected 64 hex digits (32 bytes)"),
    (KEY.hex()[:-1] + "g", "--signing-key is not hexadecimal: expected 64 hex digits (32 bytes)"),
    ("0x" + KEY.hex()[2:], "--signing-key is not hexadecimal: expected 64 hex digits (32 bytes)"),
    ("00" * 32, "--signing-key is all zeros, which MAVLink takes for signing turned off"),
]


@pytest.mark.parametrize(("text", "message"), BAD_KEYS)
def test_a_bad_key_is_one_line_that_never_shows_it(text, message):
    with pytest.raises(SigningKeyError) as info:
        parse_key_hex(text, "--signing-key")
    assert str(info.value) == message
    assert text.strip() == "" or text.strip() not in str(info.value)


def test_a_key_file_holds_the_hex_digits(tmp_path):
    path = tmp_path / "key.hex"
    path.write_text(KEY.hex() + "\n")
    assert read_key_file(path) == KEY


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "cannot read the signing key file: No such file or directory"),
        (KEY, "32 bytes, not hex digits: write a binary key as hex (xxd -p -c 32)"),
        (b"\xff" * 64, "the signing key is not hexadecimal: expected 64 hex digits (32 bytes)"),
        (b"a" * 5000, "too large for a signing key file: expected 64 hex digits (32 bytes)"),
        (KEY.hex()[:40].encode(), "the signing key has 40 hex digits: expected 64 hex digits (32 bytes)"),
        (b"", "the signing key is empty: expected 64 hex digits (32 bytes)"),
    ],
)
def test_a_bad_key_file_is_one_line_naming_the_file(tmp_path, content, message):
    path = tmp_path / "key.hex"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(SigningKeyError) as info:
        read_key_file(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text
    assert KEY.hex()[:40] not in text


def test_a_directory_is_not_a_key_file(tmp_path):
    with pytest.raises(SigningKeyError, match=r": cannot read the signing key file: Is a directory$"):
        read_key_file(tmp_path)


def test_the_key_is_in_no_repr():
    signing = MessageSigning(KEY)
    assert repr(signing) == "MessageSigning(link_id=0, key=<hidden>)"
    link = MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY)
    for text in (repr(signing), repr(link), repr(link.counters), str(link.counters.as_dict())):
        assert KEY.hex() not in text and str(KEY) not in text and str(list(KEY)) not in text


# -- a keyed link --------------------------------------------------------------------------------------------------


async def test_everything_sent_is_signed_with_link_id_and_a_rising_wall_clock_timestamp(fake):
    _sign(fake.codec(), KEY)
    async with MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY) as link:
        assert link.signed
        before = _now_ticks()
        fake.heartbeat(link.local_address)
        await link.wait_autopilot(2)
        for seq in range(5):
            link.send(link.codec.ping_encode(1, seq, 1, 1))
        for seq in range(5):
            await fake.expect("PING", lambda m, seq=seq: m.seq == seq)
        after = _now_ticks()

    frames = [f for datagram, _ in fake.datagrams for f in _frames(datagram)]
    assert len(frames) >= 6  # the heartbeat answering discovery, then the pings
    blocks = [_signature_block(f) for f in frames]
    assert all(f[0] == 0xFD and f[2] & mavlink.MAVLINK_IFLAG_SIGNED for f in frames)
    assert all(valid for _, _, valid in blocks)
    assert {link_id for link_id, _, _ in blocks} == {0}
    stamps = [stamp for _, stamp, _ in blocks]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert before - 100 <= stamps[0] and stamps[-1] <= after + 100  # within a millisecond of the wall clock


async def test_timestamps_never_fall_behind_the_newest_seen(fake):
    ahead = _now_ticks() + 3600 * 100_000  # a peer whose clock is an hour ahead
    _sign(fake.codec(), KEY, timestamp=ahead)
    async with MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY) as link:
        fake.heartbeat(link.local_address)
        await link.wait_autopilot(2)
        link.send(link.codec.ping_encode(1, 9, 1, 1))
        await fake.expect("PING")
    stamps = [_signature_block(f)[1] for datagram, _ in fake.datagrams for f in _frames(datagram)]
    assert stamps and all(stamp >= ahead for stamp in stamps)
    assert stamps == sorted(set(stamps))


async def test_a_keyed_link_ignores_unsigned_wrongly_signed_and_replayed_messages(fake):
    frames = FrameWaiter()
    async with MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY, on_frame=frames) as link:
        vehicle = Vehicle(link)
        to = link.local_address
        fake.heartbeat(to)  # unsigned
        fake.send_raw(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(fake.codec(), force_mavlink1=True), to)
        impostor = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        _sign(impostor, OTHER_KEY)
        fake.send_raw(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(impostor), to)
        await frames.until(lambda: link.counters.datagrams_in == 3)
        assert link.autopilot is None
        with pytest.raises(LinkError, match=r"none an autopilot HEARTBEAT"):
            await link.wait_autopilot(0.05)
        assert (link.counters.unsigned, link.counters.bad_signature) == (2, 1)

        _sign(fake.codec(), KEY)
        genuine = fake.pack(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
        fake.send_raw(genuine, to)
        await link.wait_autopilot(2)
        fake.send_raw(genuine, to)  # the same datagram again: a replay
        fake.codec().signing.sign_outgoing = False
        fake.position(1000, x=(5.0, 0.0, 0.0))  # unsigned telemetry from the autopilot's own sysid/compid
        fake.attitude(1000)
        await frames.until(lambda: link.counters.datagrams_in == 7)

        assert link.counters.replayed == 1
        assert link.counters.unsigned == 4
        assert (
            vehicle.telemetry.position is None
            and vehicle.telemetry.sample is None
            and vehicle.telemetry.counters.positions == 0
        )
        vehicle.close()


async def test_a_forged_frame_with_a_far_future_timestamp_locks_no_one_out(fake):
    """pymavlink's own check would record the forged timestamp before finding the signature wrong."""
    _sign(fake.codec(), KEY, link_id=3)
    async with MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY) as link:
        vehicle = Vehicle(link)
        fake.heartbeat(link.local_address)
        await wait_heartbeat(vehicle, 2)
        forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        _sign(forger, OTHER_KEY, link_id=3, timestamp=(1 << 48) - 10)
        samples = vehicle.telemetry.samples()
        fake.send_raw(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(forger))
        fake.position(2000, x=(1.0, 2.0, 3.0))
        fake.attitude(2000)
        sample = await samples.get()
        assert sample.state.x == (1.0, 2.0, 3.0)
        assert link.counters.bad_signature == 1 and link.counters.replayed == 0
        vehicle.close()


async def test_the_simulator_with_the_same_key_flies_and_with_another_one_is_never_heard():
    async with (
        MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY) as link,
        Simulator(port=link.local_address[1], local_port=0, signing_key=KEY),
    ):
        vehicle = Vehicle(link)
        await wait_heartbeat(vehicle, 5)
        assert [a.result for a in await vehicle.commands.request_telemetry()] == ["ACCEPTED"] * len(TELEMETRY_STREAMS)
        samples = vehicle.telemetry.samples()
        assert (await samples.get()).state.t > 0
        await vehicle.commands.set_mode("OFFBOARD")
        c = link.counters
        assert (c.unsigned, c.bad_signature, c.bad_data) == (0, 0, 0)
        vehicle.close()

    frames = FrameWaiter()
    async with (
        MavlinkLink("udpin://127.0.0.1:0", signing_key=OTHER_KEY, on_frame=frames) as link,
        Simulator(port=link.local_address[1], local_port=0, signing_key=KEY),
    ):
        await frames.until(lambda: link.counters.bad_signature >= 2, timeout=10)
        assert link.autopilot is None and link.counters.before_discovery == 0


# -- end to end ----------------------------------------------------------------------------------------------------


def test_a_signed_flight_signs_every_frame_and_shows_the_key_nowhere(tmp_path):
    key_file = tmp_path / "flight.key"
    key_file.write_text(KEY.hex() + "\n")
    flown = fly(tmp_path, PLANS / "hover.toml", "--speed", "max", "--signing-key-file", str(key_file))
    assert flown.returncode == 0, flown.stderr[-2000:]
    assert flown.summary is not None and flown.summary["completed"] is True

    log = open_log(flown.log)
    for channel in (MAVLINK_IN, MAVLINK_OUT):
        frames = [f for record in log.records(channel) for f in _frames(record.data)]
        assert len(frames) > 1000
        assert all(_signature_block(f)[2] for f in frames), channel
    shown = flown.stdout + flown.stderr + json.dumps(flown.summary)
    raw_log = flown.log.read_bytes()
    for form in (KEY.hex(), KEY.hex().upper()):
        assert form not in shown and form.encode() not in raw_log
    assert KEY not in raw_log
