"""sitl_stub.faults: the link-fault model, driven with explicit times (no sockets, no clock), then wired into the
stub's UDP endpoint on simulated time (real time and lockstep) and its command line."""

from __future__ import annotations

import asyncio
import math
import random
import re
import signal
import socket
import subprocess
import sys
from collections import Counter
from itertools import pairwise

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from test_stub_pymavlink import TIMEOUT, Client, Pilot, run_cli, stamp_ms, stub, until

from sitl_stub.commander import Mode
from sitl_stub.faults import (
    REORDER_MAX_HOLD_S,
    ChannelStats,
    DuplexFaults,
    FaultyChannel,
    LinkFaults,
    faults_from_cli,
)
from sitl_stub.simulator import Simulator

N = 20_000
GAP = 0.02  # 50 Hz, a typical setpoint or attitude stream


def _channel(seed: int = 7, **faults: float) -> FaultyChannel:
    return FaultyChannel(LinkFaults(**faults), random.Random(seed))


def _ids(n: int) -> list[bytes]:
    return [i.to_bytes(4, "big") for i in range(n)]


def _stream(channel: FaultyChannel, datagrams: list[bytes], gap: float = GAP) -> list[tuple[float, bytes]]:
    """Submit one datagram every ``gap`` s and drain the channel at its own pace; (delivery time, datagram)."""
    out: list[tuple[float, bytes]] = []

    def drain(until: float) -> None:
        while (t := channel.next_due()) is not None and t <= until:
            out.extend((t, d) for d in channel.due(t))

    for i, datagram in enumerate(datagrams):
        now = i * gap
        drain(now)
        channel.submit(now, datagram)
    drain(math.inf)
    return out


def _within_binomial(count: int, n: int, p: float, sigmas: float = 5.0) -> bool:
    return abs(count - n * p) <= sigmas * math.sqrt(n * p * (1.0 - p))


def _heartbeat(seq: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq % 256
    return mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)


# --- configuration -----------------------------------------------------------------------------------------------


def test_no_faults_is_an_inactive_pass_through_that_never_draws():
    assert not LinkFaults.none().active and LinkFaults.none() == LinkFaults()
    assert not DuplexFaults().active
    for field in ("loss", "latency_s", "jitter_s", "duplicate", "reorder", "corrupt"):
        assert LinkFaults(**{field: 0.01}).active
    assert DuplexFaults(downlink=LinkFaults(loss=0.1)).active
    rng = random.Random(3)
    state = rng.getstate()
    channel = FaultyChannel(LinkFaults.none(), rng)
    for i, datagram in enumerate(_ids(100)):
        channel.submit(i * 0.01, datagram)
        assert channel.next_due() == i * 0.01
        assert channel.due(i * 0.01) == [datagram]
    assert rng.getstate() == state
    assert channel.stats == ChannelStats(submitted=100, delivered=100)
    assert channel.next_due() is None and channel.pending == 0


@pytest.mark.parametrize(
    ("faults", "message"),
    [
        ({"loss": 1.5}, "--loss must be a probability in [0, 1], got 1.5"),
        ({"duplicate": -0.1}, "--duplicate must be a probability in [0, 1], got -0.1"),
        ({"reorder": math.nan}, "--reorder must be a probability in [0, 1], got nan"),
        ({"corrupt": 2}, "--corrupt must be a probability in [0, 1], got 2"),
        ({"latency_s": -0.005}, "--latency must be a finite time >= 0 ms, got -5"),
        ({"jitter_s": math.inf}, "--jitter must be a finite time >= 0 ms, got inf"),
    ],
)
def test_invalid_faults_name_the_option(faults, message):
    with pytest.raises(ValueError) as raised:
        LinkFaults(**faults)
    assert str(raised.value) == message


def test_cli_values_are_one_for_both_directions_or_uplink_comma_downlink():
    faults = faults_from_cli(loss="0.2,0.1", latency_ms="50", jitter_ms=" 5 , 20 ", corrupt=0.01)
    assert faults.uplink == LinkFaults(loss=0.2, latency_s=0.05, jitter_s=0.005, corrupt=0.01)
    assert faults.downlink == LinkFaults(loss=0.1, latency_s=0.05, jitter_s=0.02, corrupt=0.01)
    assert faults_from_cli() == DuplexFaults() and not faults_from_cli(reorder="0").active
    assert faults_from_cli(duplicate="0,1").downlink.duplicate == 1.0


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"loss": "0.2,1.5"}, "--loss must be a probability in [0, 1], got 1.5"),
        ({"latency_ms": "-5"}, "--latency must be a finite time >= 0 ms, got -5"),
        ({"loss": "lots"}, "--loss expects V or UP,DOWN (e.g. 0.2,0.1), got 'lots'"),
        ({"reorder": "0.1,0.1,0.1"}, "--reorder expects V or UP,DOWN (e.g. 0.2,0.1), got '0.1,0.1,0.1'"),
        ({"jitter_ms": ""}, "--jitter expects V or UP,DOWN (e.g. 0.2,0.1), got ''"),
    ],
)
def test_invalid_cli_values_are_one_line_naming_the_option(options, message):
    with pytest.raises(ValueError) as raised:
        faults_from_cli(**options)
    assert str(raised.value) == message


# --- each fault --------------------------------------------------------------------------------------------------


def test_loss_rate_is_binomial_and_survivors_keep_their_order_and_bytes():
    channel = _channel(loss=0.2)
    sent = _ids(N)
    delivered = [d for _, d in _stream(channel, sent)]
    stats = channel.stats
    assert _within_binomial(stats.dropped, N, 0.2)
    assert stats.delivered == len(delivered) == N - stats.dropped
    assert delivered == sorted(delivered) and set(delivered) <= set(sent)
    assert [d for _, d in _stream(_channel(loss=1.0), sent[:100])] == []


def test_latency_is_exact_without_jitter():
    channel = _channel(latency_s=0.05)
    channel.submit(10.0, b"a")
    channel.submit(10.004, b"b")
    assert channel.next_due() == 10.0 + 0.05
    assert channel.due(10.0 + 0.049) == []
    assert channel.due(10.0 + 0.05) == [b"a"]
    assert channel.next_due() == 10.004 + 0.05
    assert channel.due(11.0) == [b"b"]


def test_jitter_stays_within_bounds_is_uniform_on_a_sparse_link_and_never_reorders():
    latency, jitter = 0.02, 0.03
    sent = _ids(4000)
    for gap in (0.1, 0.005):  # sparser than the jitter, then dense enough to queue behind a late datagram
        channel = _channel(latency_s=latency, jitter_s=jitter)
        out = _stream(channel, sent, gap)
        assert [d for _, d in out] == sent
        delays = [t - int.from_bytes(d, "big") * gap for t, d in out]
        assert all(latency - 1e-12 <= delay <= latency + jitter + 1e-12 for delay in delays)
        assert min(delays) < latency + 0.001 and max(delays) > latency + jitter - 0.001
        if gap > jitter:  # each delay is its own uniform sample: mean L + J/2, sd of the mean J/sqrt(12 n)
            tolerance = 5 * jitter / math.sqrt(12 * len(sent))
            assert sum(delays) / len(delays) == pytest.approx(latency + jitter / 2, abs=tolerance)


def test_duplicates_are_counted_and_delivered_twice_back_to_back():
    channel = _channel(duplicate=0.3)
    sent = _ids(N)
    delivered = [d for _, d in _stream(channel, sent)]
    stats = channel.stats
    assert _within_binomial(stats.duplicated, N, 0.3)
    assert stats.delivered == len(delivered) == N + stats.duplicated
    assert list(dict.fromkeys(delivered)) == sent  # order kept, nothing lost
    twice = [a for a, b in pairwise(delivered) if a == b]
    assert len(twice) == len(set(twice)) == stats.duplicated


def test_corruption_flips_one_to_three_bits_in_a_copy_of_the_same_length():
    channel = _channel(corrupt=1.0)
    delivered = [d for _, d in _stream(channel, [bytes(32)] * 3000)]
    assert all(len(d) == 32 for d in delivered) and channel.stats.corrupted == 3000
    distances = Counter(sum(bin(byte).count("1") for byte in d) for d in delivered)
    assert set(distances) == {1, 2, 3}
    assert all(abs(distances[k] - 1000) < 150 for k in (1, 2, 3))


def test_corruption_rate_is_binomial():
    channel = _channel(corrupt=0.1)
    sent = _ids(N)
    delivered = [d for _, d in _stream(channel, sent)]
    changed = sum(a != b for a, b in zip(sent, delivered, strict=True))
    assert changed == channel.stats.corrupted and _within_binomial(changed, N, 0.1)


def test_a_corrupted_mavlink2_frame_is_never_accepted_and_fails_the_crc_when_the_header_survives():
    frames = [_heartbeat(i) for i in range(2000)]
    channel = _channel(corrupt=1.0)
    crc_failures = 0
    for frame, (_, corrupted) in zip(frames, _stream(channel, frames), strict=True):
        assert corrupted != frame and len(corrupted) == len(frame)
        parser = mavlink.MAVLink(None)  # fresh: a corrupted length byte would otherwise swallow the next frame
        parser.robust_parsing = True
        messages = parser.parse_buffer(corrupted) or []
        assert not [m for m in messages if m.get_type() == "HEARTBEAT"]
        changed = {i for i, (a, b) in enumerate(zip(frame, corrupted, strict=True)) if a != b}
        # magic (0), length (1), incompat flags (2) and message id (7-9) steer the framing itself; a flip anywhere
        # else leaves the frame intact and only the CRC can catch it
        if not changed & {0, 1, 2, 7, 8, 9}:
            assert len(messages) == 1 and messages[0].get_type() == "BAD_DATA"
            assert messages[0].reason.startswith("invalid MAVLink CRC")
            crc_failures += 1
    assert crc_failures > len(frames) // 2
    reference = mavlink.MAVLink(None)
    assert [m.get_type() for m in reference.parse_buffer(frames[0])] == ["HEARTBEAT"]


def test_reorder_swaps_a_datagram_with_the_next_one_at_the_expected_rate():
    p = 0.1
    channel = _channel(reorder=p)
    sent = _ids(N)
    delivered = [d for _, d in _stream(channel, sent)]
    assert sorted(delivered) == sent
    swaps = [i for i in range(N - 1) if delivered[i] > delivered[i + 1]]
    # every reorder is one adjacent swap: positions move by exactly one
    assert all(abs(int.from_bytes(d, "big") - i) <= 1 for i, d in enumerate(delivered))
    assert len(swaps) == channel.stats.reordered
    # a datagram that overtakes cannot itself be held, so p per eligible datagram is p / (1 + p) of all datagrams
    assert _within_binomial(len(swaps), N, p / (1 + p))


def test_reorder_with_latency_and_jitter_keeps_delivery_times_ordered():
    channel = _channel(reorder=0.2, latency_s=0.05, jitter_s=0.04)
    out = _stream(channel, _ids(5000), 0.005)
    times = [t for t, _ in out]
    assert times == sorted(times)
    assert channel.stats.reordered > 0 and len(out) == 5000


def test_a_held_datagram_on_a_quiet_link_is_released_alone_after_the_hold_limit():
    channel = _channel(seed=0, reorder=1.0, latency_s=0.01)
    channel.submit(5.0, b"only")
    assert channel.pending == 1 and channel.next_due() == 5.01 + REORDER_MAX_HOLD_S
    assert channel.due(5.01 + REORDER_MAX_HOLD_S - 0.001) == []
    assert channel.due(5.01 + REORDER_MAX_HOLD_S) == [b"only"]
    assert channel.stats.reordered == 0 and channel.next_due() is None
    # a later datagram after the limit queues behind the released one
    channel.submit(7.0, b"first")
    channel.submit(7.0 + 2 * REORDER_MAX_HOLD_S, b"second")
    assert channel.due(math.inf) == [b"first", b"second"]


# --- the whole model ---------------------------------------------------------------------------------------------

ALL = {"loss": 0.1, "latency_s": 0.03, "jitter_s": 0.02, "duplicate": 0.05, "reorder": 0.05, "corrupt": 0.05}


def test_equal_seeds_give_equal_links_and_different_seeds_differ():
    sent = _ids(2000)
    first, again, other = (_channel(seed, **ALL) for seed in (11, 11, 12))
    assert _stream(first, sent) == _stream(again, sent) and first.stats == again.stats
    assert _stream(other, sent) != _stream(_channel(11, **ALL), sent)


def test_each_direction_has_its_own_random_stream():
    faults = DuplexFaults(uplink=LinkFaults(**ALL), downlink=LinkFaults(**ALL))
    sent = _ids(1000)
    up, down = faults.channels(seed=5)
    _stream(up, sent * 3)  # heavy uplink traffic must not change the downlink's faults
    _, down_quiet = faults.channels(seed=5)
    assert _stream(down, sent) == _stream(down_quiet, sent)
    up_again, down_again = faults.channels(seed=5)
    assert _stream(up_again, sent) != _stream(down_again, sent)


@settings(max_examples=60, deadline=None)
@given(
    faults=st.builds(
        LinkFaults,
        loss=st.floats(0, 1),
        latency_s=st.floats(0, 0.2),
        jitter_s=st.floats(0, 0.2),
        duplicate=st.floats(0, 1),
        reorder=st.floats(0, 1),
        corrupt=st.floats(0, 1),
    ),
    gaps=st.lists(st.floats(0, 1.5), min_size=1, max_size=60),
    drain_every=st.integers(1, 5),
    seed=st.integers(0, 2**32),
)
def test_counters_balance_and_deliveries_are_time_ordered(faults, gaps, drain_every, seed):
    channel = FaultyChannel(faults, random.Random(seed))
    now, times, out = 0.0, [], []
    for i, gap in enumerate(gaps):
        now += gap
        channel.submit(now, i.to_bytes(2, "big") + b"\x00\xff")
        if i % drain_every == 0:
            while (t := channel.next_due()) is not None and t <= now:
                times.append(t)
                out.extend(channel.due(t))
        s = channel.stats
        assert s.delivered + channel.pending == s.submitted - s.dropped + s.duplicated
    while (t := channel.next_due()) is not None:
        times.append(t)
        out.extend(channel.due(t))
    s = channel.stats
    assert s.delivered == len(out) == s.submitted - s.dropped + s.duplicated and channel.pending == 0
    assert times == sorted(times)
    assert all(len(d) == 4 for d in out)


# --- on the stub's link ------------------------------------------------------------------------------------------


def test_a_link_without_faults_has_no_fault_channels():
    assert Simulator(local_port=0).fault_stats is None
    assert Simulator(local_port=0, faults=DuplexFaults()).fault_stats is None
    assert Simulator(local_port=0, faults=DuplexFaults(uplink=LinkFaults(loss=0.1))).fault_stats == (
        ChannelStats(),
        ChannelStats(),
    )


async def test_uplink_loss_drops_what_the_client_sends_and_nothing_the_vehicle_sends():
    async with stub(faults=DuplexFaults(uplink=LinkFaults(loss=0.5)), seed=4, ground_station=False) as (sim, client):
        echoes: set[int] = set()
        client.on_datagram = lambda messages: echoes.update(m.seq for m in messages if m.get_type() == "PING")
        for n in range(400):
            client.send(mavlink.MAVLink_ping_message(n, n, 0, 0))
            if n % 50 == 49:  # a socket buffer's worth at a time: loss must be the model's, not the kernel's
                await until(lambda n=n: sim.fault_stats[0].submitted == n + 1, client)
        up, down = sim.fault_stats
        assert _within_binomial(up.dropped, 400, 0.5) and up.delivered == 400 - up.dropped
        assert down == ChannelStats()  # no downlink faults: telemetry bypasses the model
        await until(lambda: len(echoes) == up.delivered, client)
        assert sim.link_counters.messages_in == up.delivered and sim.counters.foreign == 0


async def test_downlink_loss_and_corruption_reach_the_client_and_spare_the_uplink():
    faults = DuplexFaults(downlink=LinkFaults(loss=0.3, corrupt=0.2))
    received = {"datagrams": 0, "bad": 0}
    expected = [math.inf]
    arrived = asyncio.Event()

    def count(messages: list[mavlink.MAVLink_message]) -> None:
        received["datagrams"] += 1
        received["bad"] += sum(m.get_type() == "BAD_DATA" for m in messages)
        if received["datagrams"] >= expected[0]:
            arrived.set()

    client = await Client.open()
    client.on_datagram = count
    try:
        async with Simulator(port=client.port, local_port=0, speed=10.0, faults=faults, seed=5) as sim:
            await client.receive(lambda m: stamp_ms(m) >= 2000)
        expected[0] = sim.link_counters.datagrams_out
        count_now = received["datagrams"] >= expected[0]
        if not count_now:
            async with asyncio.timeout(TIMEOUT):
                await arrived.wait()  # the last datagrams are still on their way through the socket
    finally:
        client.close()
    up, down = sim.fault_stats
    assert up == ChannelStats() and down.delivered == sim.link_counters.datagrams_out == received["datagrams"]
    assert _within_binomial(down.dropped, down.submitted, 0.3) and down.corrupted > 0 and received["bad"] > 0


class _Sync(Pilot):
    """A lockstep pilot that also asks for TIMESYNC with every answer, stamped with the ATTITUDE_QUATERNION's time."""

    def step(self, messages: list[mavlink.MAVLink_message]) -> None:
        for m in messages:
            if m.get_msgId() == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
                self.client.send(mavlink.MAVLink_timesync_message(0, m.time_boot_ms))
        super().step(messages)


@pytest.mark.parametrize("speed", [2.0, "max"])
async def test_latency_is_simulated_time_in_real_time_and_in_lockstep(speed):
    faults = DuplexFaults(uplink=LinkFaults(latency_s=0.04), downlink=LinkFaults(latency_s=0.06))
    async with stub(speed, faults=faults) as (sim, client):
        _Sync(client)
        if speed == "max":
            await until(lambda: sim.stepping, client)  # before, lockstep paces in real time
        delays: list[float] = []
        while len(delays) < 60:
            reply, _ = await client.receive(lambda m: m.get_type() == "TIMESYNC" and m.tc1 != 0)
            delays.append(reply.tc1 / 1e6 - reply.ts1)  # handled at (ms) - sampled at (ms)
        # telemetry sampled at T leaves at T + 60, the answer reaches the socket by the next tick (T + 64) and acts
        # 40 ms later: T + 104, in simulated time whatever the pace
        assert min(delays) == pytest.approx(104.0)
        if speed == "max":
            assert sim.stepping and delays == pytest.approx([104.0] * len(delays))


class _PersistentPilot(Pilot):
    """Keeps asking to arm in OFFBOARD until a HEARTBEAT shows it: on a lossy link one request is not enough."""

    def __init__(self, client, **kwargs) -> None:
        super().__init__(client, **kwargs)
        self.flying = False

    def step(self, messages: list[mavlink.MAVLink_message]) -> None:
        for m in messages:
            if m.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                self.flying = bool(m.base_mode & 128) and m.custom_mode == int(Mode.OFFBOARD)
        self.armed = self.armed and self.flying
        super().step(messages)


BAD_LINK = LinkFaults(loss=0.05, latency_s=0.01, jitter_s=0.008, duplicate=0.02, reorder=0.02, corrupt=0.01)


async def fly_on_a_bad_link(seed: int) -> list[tuple[int, tuple[float, ...]]]:
    async with stub("max", seed=seed, faults=DuplexFaults(BAD_LINK, BAD_LINK)) as (sim, client):
        pilot = _PersistentPilot(client, roll=0.05)
        await until(lambda: pilot.t_ms >= 3000, client)
        assert sim.stepping and pilot.flying and pilot.positions[-1][1][2] < -0.5
        up, down = sim.fault_stats
        assert min(up.dropped, up.duplicated, up.reordered, down.dropped, down.corrupted, down.reordered) > 0
        return pilot.positions


@pytest.mark.slow
async def test_lockstep_on_a_bad_link_flies_the_same_for_the_same_seed():
    first = await fly_on_a_bad_link(7)
    assert await fly_on_a_bad_link(7) == first
    assert await fly_on_a_bad_link(8) != first


@pytest.mark.slow
def test_cli_fault_options_reach_the_link_and_the_exit_report(started):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        args = ["--local-port", "0", "--port", str(port), "--speed", "10", "--loss", "0,1", "--latency", "30"]
        proc = started(
            subprocess.Popen(
                [sys.executable, "-m", "sitl_stub", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
        )
        try:
            assert proc.stdout.readline().startswith("sitl-stub: udp ")
            sock.settimeout(1.0)
            with pytest.raises(TimeoutError):
                sock.recvfrom(65536)  # the downlink loses everything
        finally:
            proc.send_signal(signal.SIGTERM)  # the exit report is what the test reads; `started` kills it if stuck
            out, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 0 and "Traceback" not in err
    report = dict(re.findall(r"^sitl-stub: (\w+) (.*)$", out, re.M))
    downlink = dict(item.split("=") for item in report["downlink"].split())
    link = dict(item.split("=") for item in report["link"].split())
    assert int(downlink["submitted"]) > 0 and downlink["dropped"] == downlink["submitted"]
    assert link["datagrams_out"] == "0" and "uplink" in report and "sim" in report


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--loss", "1.5"), "--loss must be a probability in [0, 1], got 1.5"),
        (("--latency", "-5"), "--latency must be a finite time >= 0 ms, got -5"),
        (("--reorder", "lots"), "--reorder expects V or UP,DOWN (e.g. 0.2,0.1), got 'lots'"),
        (("--jitter", "1,2,3"), "--jitter expects V or UP,DOWN (e.g. 0.2,0.1), got '1,2,3'"),
        (("--corrupt", "nan"), "--corrupt must be a probability in [0, 1], got nan"),
    ],
)
def test_cli_bad_fault_values_are_one_line_and_exit_2(args, message):
    out = run_cli(*args, "--local-port", "0")
    assert out.returncode == 2 and out.stderr == f"sitl-stub: error: {message}\n"
