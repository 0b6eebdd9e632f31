"""MAVLink 2 signing on the stub: what a keyed vehicle accepts and how it signs, first on the frame level
(``LinkSigning``, explicit clocks), then on the wire with pymavlink's signing as the client, then on the CLI."""

from __future__ import annotations

import asyncio
import contextlib
import subprocess
import sys
import time
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_stub_pymavlink import TIMEOUT, Client, is_type, run_cli

from sitl_stub.faults import DuplexFaults, LinkFaults
from sitl_stub.signing import LINK_ID, MAX_STREAMS, UNITS_PER_S, LinkSigning, Verdict, parse_key, timestamp_at
from sitl_stub.simulator import Simulator

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
NOW = 1_700_000_000.0  # a fixed Unix time for the frame-level tests


def signed_packer(key: bytes = KEY, stamp: int | None = None, link_id: int = 0, source=(255, 190)):
    mav = mavlink.MAVLink(None, srcSystem=source[0], srcComponent=source[1])
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp_at(NOW) if stamp is None else stamp
    return mav


def ping(mav: mavlink.MAVLink, n: int = 1) -> bytes:
    return mavlink.MAVLink_ping_message(n, n, 0, 0).pack(mav)


def verdict(link: LinkSigning, frame: bytes) -> Verdict:
    msg = mavlink.MAVLink(None).parse_char(frame)  # a parser without the key: the frame's fields, unchecked
    return link.check(frame, msg.get_msgId(), msg.get_srcSystem(), msg.get_srcComponent())


# --- frames ---------------------------------------------------------------------------------------------------------


def test_frames_signed_with_the_key_are_accepted_once_each_in_order():
    link = LinkSigning(KEY, wall=lambda: NOW)
    mav = signed_packer()
    first, second = ping(mav, 1), ping(mav, 2)
    assert verdict(link, second) is Verdict.ACCEPTED
    assert verdict(link, second) is Verdict.REPLAYED  # the same frame again
    assert verdict(link, first) is Verdict.REPLAYED  # older than the newest of its stream
    assert verdict(link, ping(mav, 3)) is Verdict.ACCEPTED


def test_unsigned_mavlink1_and_wrongly_signed_frames_are_refused_but_radio_status_is_taken():
    link = LinkSigning(KEY, wall=lambda: NOW)
    plain = mavlink.MAVLink(None, 255, 190)
    assert verdict(link, ping(plain)) is Verdict.UNSIGNED
    assert verdict(link, mavlink.MAVLink_ping_message(1, 1, 0, 0).pack(plain, force_mavlink1=True)) is Verdict.UNSIGNED
    assert verdict(link, ping(signed_packer(OTHER_KEY))) is Verdict.BAD_SIGNATURE
    tampered = bytearray(ping(signed_packer()))
    tampered[-1] ^= 1
    assert verdict(link, bytes(tampered)) is Verdict.BAD_SIGNATURE
    heartbeat = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(plain)
    assert verdict(link, heartbeat) is Verdict.UNSIGNED  # even HEARTBEAT must be signed
    radio = mavlink.MAVLink_radio_status_message(200, 190, 50, 0, 0, 0, 0).pack(plain)
    assert verdict(link, radio) is Verdict.ACCEPTED  # PX4's exception for radios (also ADSB_VEHICLE, COLLISION)


def test_a_forged_frame_from_the_future_does_not_lock_the_real_sender_out():
    link = LinkSigning(KEY, wall=lambda: NOW)
    forged = signed_packer(OTHER_KEY, stamp=timestamp_at(NOW + 365 * 86400))  # same stream: sysid, compid, link
    assert verdict(link, ping(forged)) is Verdict.BAD_SIGNATURE
    assert verdict(link, ping(signed_packer())) is Verdict.ACCEPTED  # pymavlink's own check would call it a replay
    assert link.timestamp < timestamp_at(NOW + 1)


def test_streams_are_per_link_id_a_new_one_may_be_a_minute_behind_and_at_most_sixteen_are_kept():
    link = LinkSigning(KEY, wall=lambda: NOW)
    assert verdict(link, ping(signed_packer(stamp=timestamp_at(NOW)))) is Verdict.ACCEPTED
    behind = timestamp_at(NOW - 50)
    assert verdict(link, ping(signed_packer(stamp=behind, link_id=5))) is Verdict.ACCEPTED  # its own stream
    stale = timestamp_at(NOW - 61)
    assert verdict(link, ping(signed_packer(stamp=stale, link_id=6))) is Verdict.REPLAYED
    for sysid in range(2, MAX_STREAMS):  # streams 3..16
        assert verdict(link, ping(signed_packer(source=(sysid, 1)))) is Verdict.ACCEPTED
    assert verdict(link, ping(signed_packer(source=(99, 1)))) is Verdict.REPLAYED  # a 17th
    assert verdict(link, ping(signed_packer(stamp=timestamp_at(NOW) + 10))) is Verdict.ACCEPTED  # old ones go on


def test_outgoing_timestamps_rise_by_frame_follow_the_wall_clock_and_pass_anything_accepted():
    wall = [NOW]
    link = LinkSigning(KEY, wall=lambda: wall[0])
    packer = mavlink.MAVLink(None, 1, 1)
    link.arm(packer)
    stamps = []
    reader = LinkSigning(KEY, wall=lambda: wall[0])
    for _ in range(3):
        frame = ping(packer)
        assert frame[-13] == LINK_ID and verdict(reader, frame) is Verdict.ACCEPTED
        stamps.append(int.from_bytes(frame[-12:-6], "little"))
    assert stamps == [timestamp_at(NOW) + i for i in range(3)]
    wall[0] = NOW + 10.0
    link.arm(packer)
    assert int.from_bytes(ping(packer)[-12:-6], "little") == timestamp_at(NOW + 10.0)
    ahead = timestamp_at(NOW + 3600)
    assert verdict(link, ping(signed_packer(stamp=ahead))) is Verdict.ACCEPTED
    link.arm(packer)
    assert int.from_bytes(ping(packer)[-12:-6], "little") >= ahead  # never behind what the peer sent


def test_keys_are_64_hex_digits_and_never_shown():
    assert parse_key(" " + KEY.hex().upper() + "\n") == KEY
    for text in (KEY.hex()[:-1], KEY.hex() + "00", "zz" + KEY.hex()[2:], KEY.hex()[:32] + " " + KEY.hex()[33:]):
        with pytest.raises(ValueError) as raised:
            parse_key(text)
        assert text.strip() not in str(raised.value) and "64 hexadecimal digits" in str(raised.value)
    assert KEY.hex() not in repr(LinkSigning(KEY)) and str(list(KEY)) not in repr(LinkSigning(KEY))
    assert (UNITS_PER_S, timestamp_at(1_420_070_400 + 1.5)) == (100_000, 150_000)


# --- on the wire ----------------------------------------------------------------------------------------------------


def sign(client: Client, key: bytes = KEY) -> Client:
    """pymavlink signing on the client: sign what it sends, accept only what is signed with ``key``."""
    for mav in (client.packer, client.parser):
        mav.signing.secret_key = key
        mav.signing.timestamp = timestamp_at(time.time())
    client.packer.signing.sign_outgoing = True
    return client


@contextlib.asynccontextmanager
async def signed_stub(**kwargs) -> AsyncIterator[tuple[Simulator, Client]]:
    client = sign(await Client.open())
    try:
        async with Simulator(port=client.port, local_port=0, speed=10.0, signing_key=KEY, **kwargs) as sim:
            await client.receive(is_type("HEARTBEAT"))
            yield sim, client
    finally:
        client.close()


async def test_a_keyed_stub_signs_all_it_sends_on_link_1_with_rising_timestamps():
    before = timestamp_at(time.time())
    async with signed_stub() as (_, client):
        stamps = []
        for _ in range(40):
            msg = await asyncio.wait_for(client.inbox.get(), TIMEOUT)
            assert msg._signed and msg._link_id == LINK_ID  # pymavlink checked the signature with the key
            stamps.append(int.from_bytes(msg.get_msgbuf()[-12:-6], "little"))
        assert stamps == sorted(set(stamps)) and stamps[0] >= before


async def test_unsigned_wrongly_signed_and_mavlink1_commands_and_setpoints_are_ignored():
    async with signed_stub() as (sim, client):
        arm = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)
        setpoint = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.8)
        plain, forger = mavlink.MAVLink(None, 255, 190), signed_packer(OTHER_KEY, stamp=timestamp_at(time.time()))
        for msg in (arm, setpoint):
            client.send_raw(msg.pack(plain))
            client.send_raw(msg.pack(plain, force_mavlink1=True))
            client.send_raw(msg.pack(forger))
        client.command(31010)  # signed: the one that counts
        ack, before = await client.receive(lambda m: m.get_type() == "COMMAND_ACK")
        assert ack.command == 31010 and ack.result == mavlink.MAV_RESULT_UNSUPPORTED and ack._signed
        assert not any(m.get_type() == "COMMAND_ACK" for m in before)
        counts = sim.link_counters
        assert (counts.unsigned, counts.bad_signature, counts.replayed) == (4, 2, 0)
        assert not sim.commander.armed and sim.counters.setpoints == 0 and sim.counters.commands == 1
        assert not sim.commander.offboard_signal(sim.time_s)


async def test_a_replayed_command_or_setpoint_is_ignored():
    async with signed_stub() as (sim, client):
        command = mavlink.MAVLink_command_long_message(1, 1, 31010, 0, 0, 0, 0, 0, 0, 0, 0).pack(client.packer)
        setpoint = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
        recorded = setpoint.pack(client.packer)
        for frame in (command, recorded, command, recorded):
            client.send_raw(frame)
        client.command(512, 0)
        _, before = await client.receive(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 512)
        assert [m.command for m in before if m.get_type() == "COMMAND_ACK"] == [31010]
        assert sim.link_counters.replayed == 2 and sim.counters.setpoints == 1 and sim.counters.commands == 2


async def test_a_link_that_duplicates_datagrams_delivers_each_signed_message_once():
    async with signed_stub(faults=DuplexFaults(uplink=LinkFaults(duplicate=1.0))) as (sim, client):
        for n in range(10):
            client.send(mavlink.MAVLink_ping_message(1000 + n, n, 0, 0))
        client.command(512, 0)
        _, before = await client.receive(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 512)
        answers = [m.seq for m in before if m.get_type() == "PING" and m.target_system != 0]  # not its own pings
        assert answers == list(range(10))
        assert sim.link_counters.replayed == 11 and sim.fault_stats[0].duplicated == 11


# --- the command line -----------------------------------------------------------------------------------------------


async def test_cli_key_file_signs_the_link_and_the_key_appears_nowhere(tmp_path: Path):
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex() + "\n")
    client = sign(await Client.open())
    args = ["--local-port", "0", "--port", str(client.port), "--speed", "5", "--signing-key-file", str(key_file)]
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sitl_stub", *args, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        hb, _ = await client.receive(is_type("HEARTBEAT"))
        assert hb._signed
        client.command(31010)
        assert (await client.ack(31010))._signed
    finally:
        client.close()
        proc.terminate()
        out, err = await proc.communicate()
    assert proc.returncode == 0
    for text in (out.decode(), err.decode()):
        assert KEY.hex() not in text.lower() and "Traceback" not in text
    assert "unsigned=0 bad_signature=0 replayed=0" in out.decode()


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--signing-key", KEY.hex()[:-2]], "64 hexadecimal digits, got 62 characters"),
        (["--signing-key", "x" + KEY.hex()[1:]], "other characters"),
        (["--signing-key-file", "/no/such/key"], "/no/such/key: cannot read it"),
        (["--signing-key-file", "{bad}"], "{bad}: a signing key is 64 hexadecimal digits"),
        (["--signing-key", KEY.hex(), "--signing-key-file", "{good}"], "not allowed with"),
    ],
)
def test_cli_bad_key_is_one_line_exit_2_and_never_echoed(args, expect, tmp_path: Path):
    (tmp_path / "bad").write_text("secret-but-not-hex-" + KEY.hex()[19:])
    (tmp_path / "good").write_text(KEY.hex())
    files = {"bad": tmp_path / "bad", "good": tmp_path / "good"}
    out = run_cli(*(a.format(**files) for a in args), "--local-port", "0")
    expect = expect.format(**files)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and expect in out.stderr
    assert KEY.hex()[20:] not in out.stderr and "secret" not in out.stderr
