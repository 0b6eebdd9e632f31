"""sitl_stub's start-up as PX4 v1.15 SIH goes through it, on the wire: UNINIT and no PREARM_CHECK until the
warm-up ends, arming refused meanwhile in PX4's words, and SYS_STATUS bits as a real SITL sends them.

Times are the vehicle's (time_boot_ms); waits are on messages, bounded by timeouts.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink
from test_stub_pymavlink import Client, is_type, stub

from sitl_stub import cli
from sitl_stub.commander import NOT_READY_TEXT, UNSTABLE_TEXT

# Measured on a PX4 v1.15 SIH SITL (this machine): during warm-up and once ready.
WARMING = (0x220000D, 0x221000D, 0x2220803F)
READY = (0x220002D, 0x221002D, 0x3220803F)
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
WARMUP_S = 3.0
STALE_S = 0.012  # ATTITUDE is 100 Hz on the 250 Hz tick: 8 or 12 ms apart


def bits(msg: mavlink.MAVLink_message) -> tuple[int, int, int]:
    m = msg
    return m.onboard_control_sensors_present, m.onboard_control_sensors_enabled, m.onboard_control_sensors_health


class Clocked:
    """A client's messages, each logged with the vehicle time (s) of the newest ATTITUDE received before it: at most
    :data:`STALE_S` older than the message (a tick sends its ATTITUDE after the rest)."""

    def __init__(self, client: Client) -> None:
        self.client = client
        self.t = 0.0
        self.log: list[tuple[float, mavlink.MAVLink_message]] = []

    async def next(self, match, timeout: float = 10.0) -> tuple[float, mavlink.MAVLink_message]:
        def seen(m: mavlink.MAVLink_message) -> bool:
            if m.get_type() == "ATTITUDE":
                self.t = m.time_boot_ms / 1000
            self.log.append((self.t, m))
            return match(m)

        msg, _ = await self.client.receive(seen, timeout)
        return self.t, msg


async def test_warm_up_then_ready_as_px4_says_it():
    async with stub(10.0, warmup=WARMUP_S) as (sim, client):
        clocked = Clocked(client)
        _, hb = await clocked.next(is_type("HEARTBEAT"))
        assert hb.system_status == mavlink.MAV_STATE_UNINIT
        _, status = await clocked.next(is_type("SYS_STATUS"))
        assert bits(status) == WARMING
        assert not status.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL

        client.command(ARM, 1)
        _, ack = await clocked.next(lambda m: m.get_type() == "COMMAND_ACK")
        assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and not sim.commander.armed

        t_ready, hb = await clocked.next(lambda m: m.get_type() == "HEARTBEAT" and m.system_status != 0)
        assert hb.system_status == mavlink.MAV_STATE_STANDBY and WARMUP_S - STALE_S <= t_ready <= WARMUP_S + 1.0
        _, status = await clocked.next(is_type("SYS_STATUS"))
        assert bits(status) == READY
        early = [bits(m) for t, m in clocked.log if m.get_type() == "SYS_STATUS" and t < WARMUP_S - STALE_S]
        assert early and all(b == WARMING for b in early)

        # PX4's one warning, 2 s before its checks pass
        warnings = [(t, m) for t, m in clocked.log if m.get_type() == "STATUSTEXT" and m.text == UNSTABLE_TEXT]
        assert len(warnings) == 1 and warnings[0][1].severity == mavlink.MAV_SEVERITY_CRITICAL
        assert WARMUP_S - 2.0 - STALE_S <= warnings[0][0] <= WARMUP_S - 2.0

        client.command(ARM, 1)
        assert (await client.ack(ARM)).result == mavlink.MAV_RESULT_ACCEPTED and sim.commander.armed


async def test_arming_during_warm_up_is_refused_in_px4s_chunked_words_but_forcing_works():
    async with stub(10.0, warmup=30.0) as (sim, client):
        client.command(ARM, 1)
        ack, before = await client.receive(lambda m: m.get_type() == "COMMAND_ACK" and m.command == ARM)
        first, last = [m for m in before if m.get_type() == "STATUSTEXT" and m.text != UNSTABLE_TEXT]
        assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        # 50 characters, then the rest with PX4's tab, one id (as PX4 v1.15 sent it, measured)
        assert first.text + last.text == NOT_READY_TEXT and len(first.text) == 50
        assert first.severity == last.severity == mavlink.MAV_SEVERITY_CRITICAL
        assert (first.id, first.chunk_seq, last.chunk_seq) == (last.id, 0, 1) and first.id != 0
        client.command(ARM, 1, 21196)  # forced: PX4 skips its checks
        assert (await client.ack(ARM)).result == mavlink.MAV_RESULT_ACCEPTED and sim.commander.armed


async def test_no_warm_up_is_ready_at_once_without_warnings():
    async with stub(10.0) as (_, client):
        status, before = await client.receive(is_type("SYS_STATUS"))
        assert bits(status) == READY
        assert not any(m.get_type() == "STATUSTEXT" for m in before)


def test_cli_warm_up_defaults_short_and_px4_is_measured():
    parse = cli.build_parser().parse_args
    assert parse([]).warmup == cli.DEFAULT_WARMUP_S == 2.0
    assert parse(["--warmup", "px4"]).warmup == cli.PX4_WARMUP_S == 36.0
    assert parse(["--warmup", "0.5"]).warmup == 0.5
