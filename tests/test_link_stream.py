"""The link over byte streams: a serial line (a real pseudo-terminal pair) and TCP on loopback.

The reassembly is tested on its own first (frames cut anywhere, garbage and false starts between reads), then the
link against the fake autopilot on the master end of a pty and over TCP connections, with the same rules as UDP:
discovery, heartbeats, counters, link loss and recording; then what only streams have: frames cut between reads,
reconnection, a new tcpin client replacing the old, a backed-up line dropping whole frames, a device that goes away.
End to end, ``offboard fly`` hovers sitl_stub over a pty and over TCP, and relays a ground station (``--forward``)
from the built-in simulator and over the pty with ``--connect`` and ``--sysid``.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import random
import selectors
import socket
import subprocess
import sys
import threading
import tty
from pathlib import Path

import pytest
from fake_autopilot import FrameWaiter, ManualClock
from flight_helpers import FLIGHT_TIMEOUT_S, PLANS, Flown, fly, fly_connected, sent_messages, udp_socket
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from stream_fakes import PtyAutopilot, TcpAutopilot

from offboard.cli import main
from offboard.link.framing import FrameStream, split_frames
from offboard.link.serial_port import check_device
from offboard.link.transport import LinkError, MavlinkLink, NoPeerError
from offboard.log.reader import open_log
from offboard.log.schema import MAVLINK_IN

pytestmark = pytest.mark.timeout(20)

CODEC = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
MAX_FRAME = 280  # MAVLink 2: 10 header + 255 payload + 2 checksum + 13 signature


def _pack(msg: mavlink.MAVLink_message) -> bytes:
    data = msg.pack(CODEC)
    CODEC.seq = (CODEC.seq + 1) % 256
    return data


FRAMES = (
    _pack(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3)),
    _pack(mavlink.MAVLink_attitude_quaternion_message(1000, 1, 0, 0, 0, 0.1, 0.2, 0.3, [0.0] * 4)),
    _pack(mavlink.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)),
    _pack(mavlink.MAVLink_statustext_message(2, b"Arming denied: No offboard signal", 0, 0)),
    mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(CODEC, force_mavlink1=True),
)


def _feed(data: bytes, cuts: list[int]) -> tuple[list[bytes], list[bytes], int, FrameStream]:
    stream = FrameStream()
    pieces: list[bytes] = []
    frames: list[bytes] = []
    bad = 0
    bounds = [0, *sorted(c for c in cuts if 0 < c < len(data)), len(data)]
    for a, b in itertools.pairwise(bounds):
        p, f, n = stream.feed(data[a:b])
        pieces += p
        frames += f
        bad += n
        assert stream.pending < MAX_FRAME
    return pieces, frames, bad, stream


# -- reassembly ------------------------------------------------------------------------------------------------------


def test_frames_cut_at_every_byte_come_out_whole():
    data = b"".join(FRAMES)
    for cut in range(1, len(data)):
        pieces, frames, bad, stream = _feed(data, [cut])
        assert frames == list(FRAMES) and pieces == list(FRAMES) and bad == 0 and stream.pending == 0
    pieces, frames, bad, _ = _feed(data, list(range(len(data))))  # one byte per read
    assert frames == list(FRAMES) and bad == 0


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.sampled_from(FRAMES), st.binary(max_size=40)), max_size=8),
    st.lists(st.integers(min_value=0, max_value=2000), max_size=30),
)
def test_a_stream_cut_anywhere_splits_as_the_whole_buffer_does(parts, cuts):
    # Garbage with start markers in it included: 280 bytes without markers at the end let every false start resolve.
    data = b"".join(junk + frame for frame, junk in parts) + bytes(MAX_FRAME)
    pieces, frames, bad, stream = _feed(data, cuts)
    whole_frames, whole_bad = split_frames(data)
    assert frames == whole_frames
    assert bad == whole_bad
    assert b"".join(pieces) == data and stream.pending == 0


def test_a_frame_cut_off_waits_and_a_false_start_gives_way_to_the_frame_inside_it():
    stream = FrameStream()
    att = FRAMES[1]
    assert stream.feed(att[:-1]) == ([], [], 0)  # nothing yet: the end may still come
    assert stream.pending == len(att) - 1
    assert stream.feed(att[-1:]) == ([att], [att], 0)
    false_start = FRAMES[0][:10]  # a heartbeat's header, and then not the heartbeat
    assert stream.feed(false_start) == ([], [], 0)  # only the bytes after it can tell
    pieces, frames, bad = stream.feed(att + bytes(40))
    assert frames == [att] and bad == 2 and pieces == [false_start, att, bytes(40)]


# -- a serial line: a pseudo-terminal pair ----------------------------------------------------------------------------


@pytest.fixture
async def pty():
    pair = PtyAutopilot()
    yield pair
    pair.close()


def _serial(path: str) -> str:
    return f"serial://{path}:921600"


async def test_a_serial_link_finds_the_autopilot_and_speaks_on_the_line(pty):
    frames = FrameWaiter()
    async with MavlinkLink(_serial(pty.path), clock=ManualClock(), on_frame=frames) as link:
        assert link.peer_address == (pty.path, 921600)  # a serial line has its peer from the start
        pty.fake.heartbeat()
        autopilot = await link.wait_autopilot(2)
        assert (autopilot.system_id, autopilot.component_id) == (1, 1)
        hb = await pty.fake.expect("HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent(), hb.type) == (1, 191, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)

        link.send(link.codec.ping_encode(7, 3, 1, 1))
        assert (await pty.fake.expect("PING")).seq == 3
        pty.fake.attitude(10)
        await frames.until(lambda: link.counters.messages_in == 2)

    rx = [f.data for f in frames.frames if f.direction == "rx"]
    tx = [f.data for f in frames.frames if f.direction == "tx"]
    assert [mavlink.MAVLink(None).decode(bytearray(d)).get_type() for d in rx] == ["HEARTBEAT", "ATTITUDE_QUATERNION"]
    assert b"".join(tx) == b"".join(d for d, _ in pty.fake.datagrams)
    c = link.counters
    assert (c.connections, c.bad_data, c.messages_out, c.bytes_out) == (1, 0, 3, sum(map(len, tx)))  # 2 heartbeats


async def test_a_frame_cut_between_two_reads_is_taken_when_its_end_comes(pty):
    frames = FrameWaiter()
    async with MavlinkLink(_serial(pty.path), clock=ManualClock(), on_frame=frames) as link:
        seen: list[str] = []
        link.subscribe(lambda msgs, t: seen.extend(m.get_type() for m in msgs))
        hb = pty.fake.pack(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
        att = pty.fake.pack(mavlink.MAVLink_attitude_quaternion_message(5, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4))
        pty.write(hb + att[:7])  # one write, one read: the heartbeat and the start of the attitude
        await frames.until(lambda: seen == ["HEARTBEAT"])
        assert link.counters.bytes_in == len(hb) + 7
        pty.write(att[7:])
        await frames.until(lambda: seen == ["HEARTBEAT", "ATTITUDE_QUATERNION"])
        assert link.counters.bad_data == 0
        assert [f.data for f in frames.frames if f.direction == "rx"] == [hb, att]


async def test_line_noise_is_counted_once_per_run_and_the_frames_after_it_are_found(pty):
    frames = FrameWaiter()
    async with MavlinkLink(_serial(pty.path), clock=ManualClock(), on_frame=frames) as link:
        noise = bytes(random.Random(3).randrange(256) for _ in range(500)).replace(b"\xfd", b"").replace(b"\xfe", b"")
        pty.write(noise[:250])
        await frames.until(lambda: link.counters.bytes_in == 250)
        pty.write(noise[250:] + b"\xfd\x10")  # the same run of noise goes on, with a false start at its end
        await frames.until(lambda: link.counters.bytes_in == len(noise) + 2)
        pty.fake.heartbeat()
        await link.wait_autopilot(2)
        assert link.counters.bad_data == 1
        assert b"".join(f.data for f in frames.frames if f.direction == "rx")[: len(noise) + 2] == noise + b"\xfd\x10"


async def test_a_serial_link_is_lost_after_3_s_of_silence_and_recovered(pty):
    clock = ManualClock()
    frames = FrameWaiter()
    async with MavlinkLink(_serial(pty.path), clock=clock, on_frame=frames) as link:
        changes: list[bool] = []
        link.on_connection_change(changes.append)
        pty.fake.heartbeat()
        await link.wait_autopilot(2)
        clock.advance(3.01)
        link.poll()
        assert changes == [True, False] and link.counters.link_losses == 1
        pty.fake.attitude(1)
        await frames.until(lambda: len(changes) == 3)
        assert link.connected and link.counters.link_recoveries == 1


async def test_a_backed_up_line_drops_whole_frames_and_never_cuts_one(pty):
    loop = asyncio.get_running_loop()
    async with MavlinkLink(_serial(pty.path), clock=ManualClock()) as link:
        await pty.fake.expect("HEARTBEAT")  # on opening; on this clock the next one is never due
        loop.remove_reader(pty.master)  # the far end stops reading: the pty's buffer and then the link's fill up
        sent = 0
        while link.counters.send_dropped == 0:
            link.send(link.codec.ping_encode(sent, sent, 1, 1))
            sent += 1
        for _ in range(100):
            link.send(link.codec.ping_encode(sent, sent, 1, 1))
            sent += 1
        c = link.counters
        written = c.messages_out - 1  # the pings the line took (the heartbeat was the first message)
        assert written + c.send_dropped == sent and c.send_dropped > 100
        loop.add_reader(pty.master, pty._readable)
        await pty.fake.expect("PING", lambda m: m.seq == written - 1, timeout=5)
        # Every ping the line took arrived whole and in order, and nothing of a refused one went out.
        assert [m.seq for m in pty.fake.received("PING")] == list(range(written - 1))
        assert pty.fake.received("BAD_DATA") == []


async def test_a_serial_device_that_goes_away_is_opened_again(tmp_path):
    first, second = PtyAutopilot(), PtyAutopilot()
    device = tmp_path / "ttyPX4"  # a stable name, like /dev/serial/by-id/..., that points at the current pty
    device.symlink_to(first.path)
    frames = FrameWaiter()
    try:
        async with MavlinkLink(_serial(str(device)), on_frame=frames) as link:
            first.fake.heartbeat()
            await link.wait_autopilot(2)
            device.unlink()
            device.symlink_to(second.path)
            first.close()  # the line hangs up: the link's read fails and the port closes the device
            await second.fake.expect("HEARTBEAT", timeout=5)  # the link's, on the device opened again
            second.fake.heartbeat()
            await frames.until(lambda: link.counters.messages_in == 2)
            assert link.counters.connections == 2
            link.send(link.codec.ping_encode(1, 9, 1, 1))
            assert (await second.fake.expect("PING")).seq == 9
    finally:
        first.close()
        second.close()


def test_a_missing_or_wrong_serial_device_is_one_line(tmp_path):
    from offboard.link.url import parse_link_url

    with pytest.raises(LinkError) as info:
        check_device(parse_link_url(f"serial://{tmp_path}/ttyNONE:57600"))
    assert str(info.value) == f"cannot open serial://{tmp_path}/ttyNONE:57600: No such file or directory"
    (tmp_path / "file").write_text("")
    with pytest.raises(LinkError, match=r"^cannot open serial://.*/file:57600: not a serial device$"):
        check_device(parse_link_url(f"serial://{tmp_path}/file:57600"))


async def test_opening_a_missing_serial_device_is_one_line(tmp_path):
    url = f"serial://{tmp_path}/ttyNONE:921600"
    with pytest.raises(LinkError) as info:
        await MavlinkLink(url).start()
    assert str(info.value) == f"cannot open {url}: No such file or directory"


async def test_a_serial_device_in_use_by_another_link_is_refused(pty):
    async with MavlinkLink(_serial(pty.path)):
        with pytest.raises(LinkError, match=r"^cannot open serial://.*: in use by another program \(locked\)$"):
            await MavlinkLink(_serial(pty.path)).start()


# -- TCP ---------------------------------------------------------------------------------------------------------------


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
async def tcp():
    peer = TcpAutopilot()
    yield peer
    await peer.close()


async def test_tcpout_keeps_trying_until_the_autopilot_listens(tcp):
    port = _free_tcp_port()
    frames = FrameWaiter()
    async with MavlinkLink(f"tcpout://127.0.0.1:{port}", clock=ManualClock(), on_frame=frames) as link:
        with pytest.raises(LinkError, match=r"\(not connected: Connection refused \(\d+ tries\)\)$"):
            await link.wait_autopilot(0.3)
        with pytest.raises(NoPeerError, match="is not connected"):
            link.send(link.codec.ping_encode(1, 2, 1, 1))
        await tcp.listen(port)
        hb = await tcp.fake.expect("HEARTBEAT", timeout=5)  # the link's first heartbeat, once connected
        assert hb.get_srcComponent() == 191
        tcp.fake.heartbeat()
        assert (await link.wait_autopilot(2)).system_id == 1
        assert link.peer_address is not None and link.peer_address[1] == port
        assert link.local_address[1] != port and link.counters.connections == 1


async def test_tcpout_connects_again_when_the_connection_drops(tcp):
    port = await tcp.listen()
    frames = FrameWaiter()
    async with MavlinkLink(f"tcpout://127.0.0.1:{port}", clock=ManualClock(), on_frame=frames) as link:
        await tcp.fake.expect("HEARTBEAT")
        tcp.write(FRAMES[1][:5])  # half a frame the old connection never finishes
        tcp.hang_up()  # TCP delivers the half frame before the end of the connection
        await tcp.fake.expect("HEARTBEAT", timeout=5)  # sent on the new connection
        assert tcp.connections == 2 and link.counters.connections == 2
        tcp.fake.heartbeat()
        await link.wait_autopilot(2)
        assert link.counters.bad_data == 0  # the half frame was forgotten with its connection


async def test_tcpin_takes_one_client_and_a_new_one_replaces_it():
    frames = FrameWaiter()
    first, second = TcpAutopilot(), TcpAutopilot()
    try:
        async with MavlinkLink("tcpin://127.0.0.1:0", clock=ManualClock(), on_frame=frames) as link:
            port = link.local_address[1]
            with pytest.raises(LinkError, match=r"\(no client has connected\)$"):
                await link.wait_autopilot(0.05)
            await first.connect(port)
            await first.fake.expect("HEARTBEAT")
            first.fake.heartbeat()
            await link.wait_autopilot(2)

            await second.connect(port)
            await second.fake.expect("HEARTBEAT")
            await asyncio.wait_for(first.disconnected.wait(), 2)  # the old client's connection was closed
            second.fake.attitude(5)
            await frames.until(lambda: link.counters.messages_in == 2)
            link.send(link.codec.ping_encode(1, 4, 1, 1))
            assert (await second.fake.expect("PING")).seq == 4
            assert link.counters.connections == 2
    finally:
        await first.close()
        await second.close()


async def test_a_tcp_port_in_use_is_one_clear_line():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(LinkError) as info:
            await MavlinkLink(f"tcpin://127.0.0.1:{port}").start()
    assert str(info.value) == f"cannot open tcpin://127.0.0.1:{port}: Address already in use"


async def test_an_unknown_tcp_host_is_one_clear_line():
    with pytest.raises(LinkError, match=r"^cannot resolve 'no-such-host\.invalid' in tcpout://no-such-host\.invalid:1"):
        await MavlinkLink("tcpout://no-such-host.invalid:1").start()


# -- end to end: offboard fly over a serial line and over TCP to the stub -------------------------------------------


class StreamBridge(threading.Thread):
    """Relays between sitl_stub's UDP (it sends to :attr:`stub_port`) and the app's byte stream at :attr:`url`: a
    pty (``kind`` "pty") whose master end the bridge holds, or a TCP connection the app makes to the bridge ("tcp").

    Up the stream the bytes are cut into whole frames by pymavlink's parser (its own, not the app's), because the
    stub reads each datagram on its own; down, each datagram is written as it came. What the app's end cannot take
    at once is dropped, as a serial line drops what overflows it."""

    def __init__(self, kind: str) -> None:
        super().__init__(daemon=True)
        self.udp = udp_socket()
        self.stop = threading.Event()
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.dropped = 0
        self.connected = threading.Event()  # the app's end is there: its TCP connection, or the pty from the start
        self._stub: tuple[str, int] | None = None
        self._listener: socket.socket | None = None
        self._connection: socket.socket | None = None
        self._master = self._slave = -1
        if kind == "pty":
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)
            os.set_blocking(self._master, False)
            self.url = f"serial://{os.ttyname(self._slave)}:921600"
            self.connected.set()  # what is written before the app opens the line waits in it
        else:
            self._listener = socket.create_server(("127.0.0.1", 0))
            self.url = f"tcpout://127.0.0.1:{self._listener.getsockname()[1]}"

    @property
    def stub_port(self) -> int:
        return self.udp.getsockname()[1]

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.udp, selectors.EVENT_READ)
        sel.register(self._listener if self._listener is not None else self._master, selectors.EVENT_READ)
        while not self.stop.is_set():
            for key, _ in sel.select(0.1):
                if key.fileobj is self.udp:
                    data, self._stub = self.udp.recvfrom(65535)
                    self._down(data)
                elif key.fileobj is self._listener:
                    self._connection, _ = self._listener.accept()
                    # as asyncio does on the app's end: Nagle would hold a datagram until the last one was acked
                    self._connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    sel.register(self._connection, selectors.EVENT_READ)
                    self.connected.set()
                elif not self._up():
                    sel.unregister(key.fileobj)

    def _down(self, data: bytes) -> None:
        try:
            if self._connection is not None:
                self._connection.sendall(data)
            elif self._master >= 0 and os.write(self._master, data) < len(data):
                self.dropped += 1  # never seen: the app reads as fast as the stub sends
        except OSError:  # not opened yet, behind (BlockingIOError), or gone: the datagram is lost
            self.dropped += 1

    def _up(self) -> bool:
        try:
            data = self._connection.recv(65536) if self._connection is not None else os.read(self._master, 65536)
        except OSError:  # the app closed its end
            data = b""
        frames = [bytes(m.get_msgbuf()) for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        if frames and self._stub is not None:
            self.udp.sendto(b"".join(frames), self._stub)
        return bool(data)

    def close(self) -> None:
        self.stop.set()
        self.join(5)
        for s in (self.udp, self._listener, self._connection):
            if s is not None:
                s.close()
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)


class GroundStation(threading.Thread):
    """A ground station on UDP: keeps every datagram it receives, and says hello (a GCS heartbeat) to the first
    sender, as QGroundControl does to a vehicle it hears."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = udp_socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.url = f"udpout://127.0.0.1:{self.sock.getsockname()[1]}"
        self.datagrams: list[bytes] = []
        self.stop = threading.Event()
        codec = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.hello = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(codec)

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.sock, selectors.EVENT_READ)
        while not self.stop.is_set():
            for _ in sel.select(0.1):
                data, sender = self.sock.recvfrom(65535)
                if not self.datagrams:
                    self.sock.sendto(self.hello, sender)
                self.datagrams.append(data)

    def close(self) -> None:
        self.stop.set()
        self.join(5)
        self.sock.close()


class BridgedStub:
    """sitl_stub in strict lockstep behind a :class:`StreamBridge`, started by :meth:`start` once the app's end of
    the bridge is there (the simulator's first HEARTBEAT must reach the app: it holds that tick for its answer)."""

    def __init__(self, bridge: StreamBridge, started, output: Path) -> None:
        self.bridge = bridge
        self.url = bridge.url
        self.output = output
        self._started = started

    def start(self) -> None:
        assert self.bridge.connected.wait(30), "the app never connected to the bridge"
        # reporting the truth, so the hover's error measures the link
        sim = ["--port", str(self.bridge.stub_port), "--local-port", "0", "--speed", "lockstep", "--perfect-state"]
        command = [sys.executable, "-m", "sitl_stub", *sim]
        with self.output.open("w") as out:
            self._started(subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT))

    def stepped_throughout(self) -> bool:
        """The simulator never fell back to real time (it says so on stderr when it does)."""
        return "real time" not in self.output.read_text()


@pytest.fixture
def stub_bridge(request, started, tmp_path):
    """A bridge of the kind the test is parametrised with, and sitl_stub to start behind it (stopped by its PID when
    the test ends, before the bridge closes)."""
    bridge = StreamBridge(request.param)
    bridge.start()
    yield BridgedStub(bridge, started, tmp_path / "sitl_stub.txt")
    bridge.close()


def _received(log) -> list[bytes]:
    """The /mavlink/in records of a log, each checked to be whole frames (as records from UDP are)."""
    received = [r.data for r in open_log(log).records(MAVLINK_IN)]
    assert received and all(b"".join(split_frames(data)[0]) == data for data in received)
    return received


@pytest.mark.timeout(FLIGHT_TIMEOUT_S + 30)
@pytest.mark.parametrize("stub_bridge", ["pty", "tcp"], indirect=True)
def test_offboard_fly_hovers_over_a_serial_line_and_over_tcp(tmp_path, stub_bridge, started):
    hover = PLANS / "hover.toml"
    flown = fly_connected(tmp_path, hover, stub_bridge.url, "--lockstep", started=started, then=stub_bridge.start)
    assert flown.returncode == 0, flown.stderr[-3000:]
    assert stub_bridge.stepped_throughout(), stub_bridge.output.read_text()
    s = flown.summary
    assert s is not None and s["completed"] is True and s["failsafes"] == []
    assert s["rms_position_error_m"] < 0.02
    assert s["forwarded"] == {}
    # The log holds whole frames, as from UDP, and the existing replay reads it.
    _received(flown.log)
    assert main(["replay", str(flown.log)]) == 0


def _relayed(flown: Flown, gcs: GroundStation) -> dict[str, int]:
    """Check that the ground station got every frame the vehicle sent, unchanged and in order, as the summary counts
    them, but the first ``to_gcs_dropped`` (which came before the endpoint was open), and that its heartbeat went the
    other way; the endpoint's counters."""
    assert flown.returncode == 0, flown.stderr[-3000:]
    assert flown.summary is not None and flown.summary["completed"] is True
    forwarded = flown.summary["forwarded"][gcs.url]
    frames = [frame for data in _received(flown.log) for frame in split_frames(data)[0]]
    relayed = [frame for data in gcs.datagrams for frame in split_frames(data)[0]]
    assert relayed == frames[forwarded["to_gcs_dropped"] :]
    assert forwarded["to_gcs_frames"] == len(relayed)
    assert forwarded["to_gcs_bytes"] == sum(map(len, gcs.datagrams))
    assert (forwarded["from_gcs_frames"], forwarded["from_gcs_bytes"]) == (1, len(gcs.hello))
    assert f"forwarded {gcs.url}: {forwarded['to_gcs_frames']} frames" in flown.stdout
    return forwarded


def _fly_forwarded(tmp_path, *extra: str) -> tuple[Flown, GroundStation]:
    gcs = GroundStation()
    gcs.start()
    try:
        return fly(tmp_path, PLANS / "hover.toml", "--forward", gcs.url, *extra), gcs
    finally:
        gcs.close()


@pytest.mark.timeout(FLIGHT_TIMEOUT_S + 30)
def test_a_ground_station_forwarded_during_a_flight_sees_every_frame_and_the_summary_counts_them(tmp_path):
    forwarded = _relayed(*_fly_forwarded(tmp_path, "--speed", "max"))
    # The built-in simulator starts after the link is open: nothing comes before the endpoint can take it.
    assert forwarded["to_gcs_dropped"] == 0


@pytest.mark.timeout(FLIGHT_TIMEOUT_S + 30)
@pytest.mark.parametrize("stub_bridge", ["pty"], indirect=True)
def test_forwarding_and_a_system_id_given_with_connect_reach_the_link(tmp_path, stub_bridge):
    # connect (offboard.flight.sequence) passes --forward and --sysid to the link it opens, as the built-in
    # simulator's link has them. The simulator starts first: its first tick waits in the pty, and for the app.
    stub_bridge.start()
    flown, gcs = _fly_forwarded(tmp_path, "--connect", stub_bridge.url, "--sysid", "1", "--lockstep")
    # What the pty held before the app opened it is read at once; the link opens its forward endpoints before its
    # own port, so even those first frames reach the ground station.
    assert _relayed(flown, gcs)["to_gcs_dropped"] == 0
    assert stub_bridge.stepped_throughout(), stub_bridge.output.read_text()
    sent = sent_messages(flown.log)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in sent} == {(1, 191)}
